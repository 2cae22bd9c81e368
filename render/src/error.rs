//! Errors of the renderer, each saying what went wrong and what to do about it.

use std::path::PathBuf;

/// Why the renderer could not be set up, draw a scene, or write or read an image.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No backend in the tried order (Vulkan, then GL) offered a graphics adapter.
    #[error(
        "no graphics adapter found (tried {tried}). roep renders offscreen on the CPU with Mesa: \
         install `mesa-vulkan-drivers libvulkan1` (lavapipe) or, for the GL fallback, \
         `libegl1 libgl1-mesa-dri`, e.g. by running scripts/setup.sh"
    )]
    NoAdapter {
        /// Each backend tried and why it failed, separated by `; `.
        tried: String,
    },
    /// The adapter was found but refused a device or the render pipeline.
    #[error("could not create a device on {adapter}: {reason}")]
    Device {
        /// The adapter in words, as [`crate::Renderer::adapter`] gives it.
        adapter: String,
        /// The wgpu error in words.
        reason: String,
    },
    /// A catalog object names a procedural model that [`crate::models::MODELS`] lacks.
    #[error("catalog object `{object}` asks for procedural model `{model}`, which the renderer does not know; known models: {known}")]
    UnknownModel {
        /// Catalog name of the object.
        object: String,
        /// The model name it asks for.
        model: String,
        /// The known model names, comma-separated.
        known: String,
    },
    /// A scene object's catalog id is beyond the catalog the renderer was built with.
    #[error("scene object {index} has catalog id {id}, but the renderer's catalog has {catalog_len} objects; render with the catalog the scene was made from")]
    UnknownObject {
        /// Position of the object in the scene.
        index: usize,
        /// Its catalog id index.
        id: usize,
        /// Number of objects in the renderer's catalog.
        catalog_len: usize,
    },
    /// A scene has more objects than the per-object atlas holds at this image size.
    #[error("the scene has {objects} objects; at {width}x{height} pixels the renderer can render at most {max} objects alone (needed for mask visibility)")]
    TooManyObjects {
        /// Objects in the scene.
        objects: usize,
        /// The most objects the atlas holds at this size.
        max: usize,
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
    },
    /// An image is empty or larger than the device's texture limit.
    #[error("image size {width}x{height} is invalid: each side must be between 1 and {max} pixels")]
    BadSize {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
        /// The device's largest 2D texture side in pixels.
        max: u32,
    },
    /// The scene cannot be drawn, e.g. a non-finite pose or an object index out of range.
    #[error("invalid scene: {0}")]
    BadScene(String),
    /// A setting is invalid (backend name, camera field of view, dataset option) or a worker thread panicked.
    #[error("invalid option: {0}")]
    BadOption(String),
    /// Mapping or reading a readback buffer failed, or the device did not finish in time.
    #[error("reading the frame back from the device failed: {0}")]
    Readback(String),
    /// Creating a directory or reading or writing a file failed.
    #[error("could not write {path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// PNG encoding or decoding failed, or the PNG is not 8-bit RGB where that is required.
    #[error("could not encode or decode PNG {path}: {reason}")]
    Png {
        /// The PNG file.
        path: PathBuf,
        /// The encoder or decoder error in words.
        reason: String,
    },
}
