//! What every end-to-end module needs: the binary, a scratch directory, a success check.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs `roep` from the repository root (scenarios/, prompts/ and .venv are found there).
pub fn roep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_roep"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("roep runs")
}

/// `name` inside this test process's scratch directory for `module`.
pub fn tmp(module: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roep-cli-test-{}", std::process::id())).join(module);
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Standard output of a run that must have succeeded (both streams shown when it did not).
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "stdout:\n{}\nstderr:\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}
