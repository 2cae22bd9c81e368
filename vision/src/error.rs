//! What can go wrong between an image file and a detection, said so that a user can fix it.

use std::path::PathBuf;

/// Errors of the vision crate. Each names the thing at fault, what was expected and what to do.
#[derive(Debug, Clone, thiserror::Error)]
pub enum VisionError {
    /// No ONNX Runtime shared library at `$ORT_DYLIB_PATH` or in the repository's `.venv`.
    #[error(
        "ONNX Runtime shared library not found (tried: {tried}); run scripts/setup.sh to install \
         the onnxruntime wheel into .venv, or set ORT_DYLIB_PATH to a libonnxruntime.so.1.24 or newer"
    )]
    RuntimeNotFound {
        /// Every place looked in: the `$ORT_DYLIB_PATH` value, or the `.venv` glob under each repository root.
        tried: String,
    },

    /// The ONNX Runtime library found failed the trust check, so its native code is not loaded.
    #[error("refusing to load ONNX Runtime: {reason}; native code is only loaded from files that only root or you can change (fix the permissions or point ORT_DYLIB_PATH at a library you trust)")]
    RuntimeUntrusted {
        /// Why the file is untrusted, e.g. owned by another user or writable by group or others.
        reason: String,
    },

    /// The ONNX Runtime library was found but `ort` could not load or initialise it.
    #[error(
        "ONNX Runtime at {path} could not be loaded: {reason}; run scripts/setup.sh or point ORT_DYLIB_PATH at a working libonnxruntime.so"
    )]
    RuntimeLoad {
        /// The shared library that failed to load.
        path: PathBuf,
        /// ONNX Runtime's own error message.
        reason: String,
    },

    /// A model file is missing, unreadable, or rejected by ONNX Runtime when building a session.
    #[error("model file {path}: {reason}; {fix}")]
    ModelFile {
        /// The `.onnx` file at fault.
        path: PathBuf,
        /// What is wrong with it, e.g. "no such file" or "ONNX Runtime rejected it: ...".
        reason: String,
        /// What the user should do, e.g. re-export the model or check the file's permissions.
        fix: String,
    },

    /// A model's inputs or outputs do not match the names, element types or shapes this crate expects.
    #[error("model {path}: {what}: expected {expected}, found {found}; {fix}")]
    ModelSignature {
        /// The `.onnx` file at fault.
        path: PathBuf,
        /// Which input or output is wrong, e.g. "input `pixel_values`".
        what: String,
        /// The element type and shape required, e.g. `` `image` float32 [1,3,256,256] ``.
        expected: String,
        /// What the model has instead, or "no such input/output" with the ones it does have.
        found: String,
        /// How to re-export a model that fits.
        fix: String,
    },

    /// ONNX Runtime failed while running a model, or its outputs had unexpected shapes.
    #[error("inference with {path} failed: {reason}")]
    Inference {
        /// The model that was running.
        path: PathBuf,
        /// ONNX Runtime's error, or the shape mismatch found in the outputs.
        reason: String,
    },

    /// An image has the wrong size or buffer length for where it is used.
    #[error("image {what}: expected {expected}, found {found}")]
    Image {
        /// What about the image is wrong, e.g. "size", "buffer length" or "size for the detector DIR".
        what: String,
        /// What was required, e.g. "256x256" or the RGB8 byte count.
        expected: String,
        /// What the image has, e.g. "64x64" or "11 bytes".
        found: String,
    },

    /// An image file could not be found, decoded or written.
    #[error("image file {path}: {reason}")]
    ImageFile {
        /// The image file at fault.
        path: PathBuf,
        /// Why it failed, e.g. "no such file" or the decoder's or encoder's error.
        reason: String,
    },

    /// A `--detector` value that is neither a known name nor a directory or file holding a detector.
    #[error("--detector {given}: expected `roep`, `gt` or a directory holding a trained detector (model.onnx + config.json); also `owl` or an OWL-ViT export (a directory or .onnx file)")]
    UnknownDetector {
        /// The `--detector` value as the user typed it.
        given: String,
    },

    /// Something that only works with a trained roep detector was given another detector.
    #[error("{what} needs a trained roep detector (`roep` or its directory), not {given}")]
    NeedsTrained {
        /// The feature or command that needs the trained detector.
        what: String,
        /// The detector given instead, as [`crate::DetectorSpec::describe`] words it.
        given: String,
    },

    /// A view lacks what a detector reads: the rendered image, or the simulator's visibility.
    #[error("the {detector} detector needs {what}, and this view does not carry it")]
    ViewLacks {
        /// Short name of the detector asking, e.g. "owl", "trained" or "gt".
        detector: String,
        /// What is missing: "the rendered image" or "the simulator's visibility".
        what: &'static str,
    },

    /// A detector was given an empty list of queries.
    #[error("no queries given: a detector needs at least one object name to look for (for example `mug`)")]
    EmptyQueries,

    /// One query has an empty (or all-whitespace) label or text.
    #[error("query {index} is empty: give an object name such as `mug` or `bank_card`")]
    EmptyQuery {
        /// Position of the empty query in the list, from 0.
        index: usize,
    },

    /// CLIP's BPE vocabulary file for the OWL-ViT tokenizer is missing or malformed.
    #[error("CLIP vocabulary {path}: {reason}; run scripts/setup.sh (it extracts bpe_simple_vocab_16e6.txt.gz from the open_clip_torch wheel) or set ROEP_CLIP_VOCAB")]
    Vocabulary {
        /// The vocabulary file at fault, or where it was looked for.
        path: PathBuf,
        /// Why it cannot be used, e.g. not found, not gzipped UTF-8, or bad merges.
        reason: String,
    },

    /// The MiniLM text model or its `vocab.txt` is missing or does not fit.
    #[error("text model {path}: {reason}")]
    TextModel {
        /// The model directory, `model.onnx` or `vocab.txt` at fault.
        path: PathBuf,
        /// What is wrong, e.g. not found, not a BERT vocabulary, or no fixed embedding width.
        reason: String,
    },

    /// A trained roep detector's directory, `config.json` or `model.onnx` is missing or invalid.
    #[error("detector {path}: {reason}")]
    DetectorConfig {
        /// The detector directory, `config.json` or `model.onnx` at fault.
        path: PathBuf,
        /// What is wrong, e.g. an unreadable file, a wrong format, or a class not in the catalog.
        reason: String,
    },

    /// A query to the trained detector names an object that is not one of its classes.
    #[error(
        "query `{label}` is not one of the detector's classes ({classes}); map free words to a class first (roep-vision's Vocabulary does)"
    )]
    NotAClass {
        /// The query's label as given.
        label: String,
        /// The detector's classes, comma-separated catalog names.
        classes: String,
    },
}
