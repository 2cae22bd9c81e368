//! End-to-end: `roep train` for both observations, and `roep eval --policy rl` on what it wrote.

use std::path::PathBuf;

use super::support::{ok, roep};

fn tmp(name: &str) -> PathBuf {
    super::support::tmp("rl", name)
}

/// A few hundred episodes on a handful of cached scenes: the pipeline, not the policy.
fn train(obs: &str, out: &std::path::Path) -> String {
    ok(&roep(&[
        "train",
        "--obs",
        obs,
        "--curriculum",
        "none",
        "--episodes",
        "256",
        "--batch",
        "64",
        "--pool",
        "6",
        "--val-episodes",
        "4",
        "--eval-every",
        "128",
        "--eval-episodes",
        "3",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]))
}

#[test]
fn a_pixels_agent_trains_on_detector_features_and_evaluates_only_with_that_detector() {
    let out = tmp("pixels");
    let table = train("pixels", &out);
    assert!(table.contains("L4"), "{table}");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["obs"], "pixels");
    assert_eq!(cfg["model"]["encoding"], serde_json::json!({"channels": 27, "grid": 4}), "{cfg}");
    assert_eq!(cfg["detector"]["sha256"].as_str().unwrap().len(), 64, "{cfg}");
    let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["levels"].as_array().unwrap().len(), 4);
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "header + rows at 0, 128 and the end: {csv}");

    // Ground truth has no features to give it.
    let ck = out.to_str().unwrap();
    let e = roep(&["eval", "--policy", "rl", "--checkpoint", ck, "--detector", "gt", "--level", "L4", "--episodes", "2", "--quiet"]);
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("cannot run with --detector gt"), "{}", String::from_utf8_lossy(&e.stderr));
    let s = ok(&roep(&["eval", "--policy", "rl", "--checkpoint", ck, "--level", "L4", "--episodes", "3", "--quiet"]));
    assert!(s.contains("rl"), "{s}");
}

#[test]
fn a_detections_agent_trains_and_pixels_flags_are_refused_for_it() {
    let out = tmp("detections");
    let table = train("detections", &out);
    assert!(table.contains("L1") && table.contains("L4"), "{table}");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["obs"], "detections");
    assert!(cfg.get("detector").is_none(), "{cfg}");
    let e = roep(&["train", "--obs", "detections", "--detector", "some/dir", "--out", tmp("x").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("--detector applies to --obs pixels"), "{}", String::from_utf8_lossy(&e.stderr));
}

#[test]
fn the_shipped_pixels_checkpoint_reads_the_shipped_detector_and_answers() {
    let json = tmp("shipped-pixels.json");
    ok(&roep(&[
        "eval",
        "--policy",
        "rl",
        "--checkpoint",
        "agent/models/rl-pixels",
        "--level",
        "L4",
        "--episodes",
        "40",
        "--seed",
        "3",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let text = doc.to_string();
    let acc = doc.pointer("/levels/0/accuracy").and_then(|v| v.as_f64()).unwrap_or_else(|| panic!("no accuracy in {text}"));
    // 99.4% over 1000 episodes when measured; 40 episodes are a smoke test of the pair, not a score.
    assert!(acc >= 0.85, "{text}");
}
