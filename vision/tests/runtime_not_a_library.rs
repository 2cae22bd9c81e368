//! A file that is not a shared library is reported as such, with its path.
//! One test per file: the runtime is initialised once per process.

use roep_vision::VisionError;

#[test]
fn a_file_that_is_not_a_library_is_a_load_error() {
    let path = std::env::temp_dir().join(format!("roep-not-ort-{}.so", std::process::id()));
    std::fs::write(&path, b"not an ELF file").unwrap();
    std::env::set_var("ORT_DYLIB_PATH", &path);
    let err = roep_vision::runtime::init().expect_err("must fail");
    std::fs::remove_file(&path).ok();
    let msg = err.to_string();
    assert!(matches!(err, VisionError::RuntimeLoad { .. }), "{msg}");
    assert!(msg.contains(&path.display().to_string()), "{msg}");
}
