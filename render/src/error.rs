//! Errors of the renderer, each saying what went wrong and what to do about it.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no graphics adapter found (tried {tried}). roep renders offscreen on the CPU with Mesa: \
         install `mesa-vulkan-drivers libvulkan1` (lavapipe) or, for the GL fallback, \
         `libegl1 libgl1-mesa-dri`, e.g. by running scripts/setup.sh"
    )]
    NoAdapter { tried: String },
    #[error("could not create a device on {adapter}: {reason}")]
    Device { adapter: String, reason: String },
    #[error("catalog object `{object}` asks for procedural model `{model}`, which the renderer does not know; known models: {known}")]
    UnknownModel { object: String, model: String, known: String },
    #[error("scene object {index} has catalog id {id}, but the renderer's catalog has {catalog_len} objects; render with the catalog the scene was made from")]
    UnknownObject { index: usize, id: usize, catalog_len: usize },
    #[error("image size {width}x{height} is invalid: each side must be between 1 and {max} pixels")]
    BadSize { width: u32, height: u32, max: u32 },
    #[error("invalid scene: {0}")]
    BadScene(String),
    #[error("invalid option: {0}")]
    BadOption(String),
    #[error("reading the frame back from the device failed: {0}")]
    Readback(String),
    #[error("could not write {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("could not encode or decode PNG {path}: {reason}")]
    Png { path: PathBuf, reason: String },
}
