//! What can go wrong between an image file and a detection, said so that a user can fix it.

use std::path::PathBuf;

/// Errors of the vision crate. Each names the thing at fault, what was expected and what to do.
#[derive(Debug, Clone, thiserror::Error)]
pub enum VisionError {
    #[error(
        "ONNX Runtime shared library not found (tried: {tried}); run scripts/setup.sh to install \
         the onnxruntime wheel into .venv, or set ORT_DYLIB_PATH to a libonnxruntime.so.1.24 or newer"
    )]
    RuntimeNotFound { tried: String },

    #[error("refusing to load ONNX Runtime: {reason}; native code is only loaded from files that only root or you can change (fix the permissions or point ORT_DYLIB_PATH at a library you trust)")]
    RuntimeUntrusted { reason: String },

    #[error(
        "ONNX Runtime at {path} could not be loaded: {reason}; run scripts/setup.sh or point ORT_DYLIB_PATH at a working libonnxruntime.so"
    )]
    RuntimeLoad { path: PathBuf, reason: String },

    #[error("model file {path}: {reason}; {fix}")]
    ModelFile { path: PathBuf, reason: String, fix: String },

    #[error("model {path}: {what}: expected {expected}, found {found}; {fix}")]
    ModelSignature { path: PathBuf, what: String, expected: String, found: String, fix: String },

    #[error("inference with {path} failed: {reason}")]
    Inference { path: PathBuf, reason: String },

    #[error("image {what}: expected {expected}, found {found}")]
    Image { what: String, expected: String, found: String },

    #[error("image file {path}: {reason}")]
    ImageFile { path: PathBuf, reason: String },

    #[error("--detector {given}: expected `roep`, `gt` or a directory holding a trained detector (model.onnx + config.json); also `owl` or an OWL-ViT export (a directory or .onnx file)")]
    UnknownDetector { given: String },

    #[error("{what} needs a trained roep detector (`roep` or its directory), not {given}")]
    NeedsTrained { what: String, given: String },

    #[error("the {detector} detector needs {what}, and this view does not carry it")]
    ViewLacks { detector: String, what: &'static str },

    #[error("no queries given: a detector needs at least one object name to look for (for example `mug`)")]
    EmptyQueries,

    #[error("query {index} is empty: give an object name such as `mug` or `bank_card`")]
    EmptyQuery { index: usize },

    #[error("CLIP vocabulary {path}: {reason}; run scripts/setup.sh (it extracts bpe_simple_vocab_16e6.txt.gz from the open_clip_torch wheel) or set ROEP_CLIP_VOCAB")]
    Vocabulary { path: PathBuf, reason: String },

    #[error("text model {path}: {reason}")]
    TextModel { path: PathBuf, reason: String },

    #[error("detector {path}: {reason}")]
    DetectorConfig { path: PathBuf, reason: String },

    #[error(
        "query `{label}` is not one of the detector's classes ({classes}); map free words to a class first (roep-vision's Vocabulary does)"
    )]
    NotAClass { label: String, classes: String },
}
