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

/// The repository's .venv Python, or `None` (the caller skips, saying so) when setup has not
/// made one.
pub fn python() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if !p.exists() {
        eprintln!("SKIPPED: {} is missing; run scripts/setup.sh to create it", p.display());
        return None;
    }
    Some(p)
}

/// Reads a recording with the independent Python MCAP readers (record/tests/read_mcap.py) and
/// returns their summary: message counts per topic, episodes, answers, decisions, checks made.
/// `expect` is handed to the script (see its docstring); a failed check fails the test. The
/// file is then read a second time with the npm packages Foxglove opens recordings with
/// (record/tests/foxglove/read_mcap.mjs), which must decode everything and agree on the summary.
pub fn read_mcap(python: &std::path::Path, mcap: &std::path::Path, expect: serde_json::Value) -> serde_json::Value {
    let expect_path = mcap.with_extension("expect.json");
    std::fs::write(&expect_path, expect.to_string()).unwrap();
    let out = Command::new(python)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("record/tests/read_mcap.py"))
        .arg(mcap)
        .arg(&expect_path)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "read_mcap.py {}:\n{stdout}\n{}", mcap.display(), String::from_utf8_lossy(&out.stderr));
    let py: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("read_mcap.py printed {stdout}: {e}"));
    let fox = read_mcap_foxglove(mcap, &expect_path);
    for key in ["counts", "episodes", "answers", "decisions"] {
        assert_eq!(py[key], fox[key], "{key}: the Python readers and Foxglove's disagree on {}", mcap.display());
    }
    // The checks both readers make must have been made by both.
    let made = |v: &serde_json::Value, c: &str| v["checks"].as_array().is_some_and(|a| a.iter().any(|x| x == c));
    for c in ["depth decodes", "camera info fits the image", "scene drawn"] {
        assert_eq!(made(&py, c), made(&fox, c), "{c}: made by one reader only ({py} / {fox})");
    }
    py
}

/// The summary of record/tests/foxglove/read_mcap.mjs (Foxglove's @mcap/core, @foxglove/rosmsg
/// and @foxglove/rosmsg2-serialization, installed by scripts/setup.sh).
pub fn read_mcap_foxglove(mcap: &std::path::Path, expect: &std::path::Path) -> serde_json::Value {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("record/tests/foxglove");
    assert!(dir.join("node_modules/@mcap/core").is_dir(), "{}/node_modules is missing: run scripts/setup.sh", dir.display());
    let out = Command::new("node")
        .arg(dir.join("read_mcap.mjs"))
        .arg(mcap)
        .arg(expect)
        .current_dir(&dir)
        .output()
        .expect("node runs (scripts/setup.sh checks for it)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "read_mcap.mjs {}:\n{stdout}\n{}", mcap.display(), String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("read_mcap.mjs printed {stdout}: {e}"));
    assert!(v["checks"].as_array().is_some_and(|c| c.iter().any(|c| c == "indexed and decoded as Foxglove does")), "{v}");
    v
}
