//! Without a loadable ONNX Runtime, every entry point returns an error that names the path
//! tried and says to run scripts/setup.sh, instead of `ort` panicking at its first call.
//! One test per file: the runtime is initialised once per process.

use roep_vision::owl::{OwlConfig, OwlDetector};
use roep_vision::VisionError;

#[test]
fn a_missing_library_is_an_error_naming_the_path_and_the_fix() {
    std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so.1.32.0");
    let err = roep_vision::runtime::init().expect_err("must fail");
    let msg = err.to_string();
    assert!(matches!(err, VisionError::RuntimeNotFound { .. }), "{msg}");
    assert!(msg.contains("/nonexistent/libonnxruntime.so.1.32.0") && msg.contains("scripts/setup.sh"), "{msg}");
    // The detector reports the same instead of panicking.
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/owl_tiny.onnx");
    let err = OwlDetector::new(OwlConfig::new(model)).err().expect("must fail");
    assert!(err.to_string().contains("scripts/setup.sh"), "{err}");
}
