//! End-to-end: `roep train` for each observation, and `roep eval --policy rl` on what it wrote.

use std::path::PathBuf;

use super::support::{ok, roep};

fn tmp(name: &str) -> PathBuf {
    super::support::tmp("rl", name)
}

/// A few hundred episodes on a handful of cached scenes: the pipeline, not the policy.
fn train(obs: &str, out: &std::path::Path) -> String {
    train_with(obs, out, &["--episodes", "256"])
}

/// [`train`] with more flags.
fn train_with(obs: &str, out: &std::path::Path, extra: &[&str]) -> String {
    let mut args = vec![
        "train",
        "--obs",
        obs,
        "--curriculum",
        "none",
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
    ];
    args.push(out.to_str().unwrap());
    args.extend_from_slice(extra);
    ok(&roep(&args))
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
    assert!(cfg["model"].get("readout").is_none(), "argmax, the default, is not written: {cfg}");
    let e = roep(&["train", "--readout", "greedy", "--out", tmp("z").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("expected argmax or look-or-stop"), "{}", String::from_utf8_lossy(&e.stderr));
    let e = roep(&["train", "--obs", "detections", "--detector", "some/dir", "--out", tmp("x").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("--detector applies to --obs pixels"), "{}", String::from_utf8_lossy(&e.stderr));
    let e = roep(&["train", "--alpha-last", "2", "--out", tmp("y").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("not a loss weight"), "{}", String::from_utf8_lossy(&e.stderr));
}

#[test]
fn a_sizes_agent_trains_on_ray_casts_and_evaluates_on_the_trained_detectors_boxes() {
    let out = tmp("sizes");
    let table = train_with("sizes", &out, &["--episodes", "256", "--readout", "look-or-stop"]);
    assert!(table.contains("L4"), "{table}");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["obs"], "sizes");
    assert_eq!(cfg["model"]["encoding"], serde_json::json!({"classes": 27, "slots": 4, "sizes": true}), "{cfg}");
    assert_eq!(cfg["model"]["readout"], "look-or-stop", "{cfg}");
    // Any detector with boxes will do: here the trained one on rendered views (the default).
    let s = ok(&roep(&["eval", "--policy", "rl", "--checkpoint", out.to_str().unwrap(), "--level", "L4", "--episodes", "3", "--quiet"]));
    assert!(s.contains("rl"), "{s}");
}

/// `--holdout-class` keeps classes out of training altogether (recorded in the checkpoint) and
/// evaluates each on tables that ask about it and tables where it stands beside the object
/// asked about; `roep eval` draws the same tables, and refuses names it does not know.
#[test]
fn classes_held_out_of_training_are_evaluated_by_their_role() {
    let out = tmp("class-holdout");
    let table = train_with("sizes", &out, &["--episodes", "128", "--holdout-class", "pitcher,dice", "--query", "catalog-size"]);
    assert!(table.contains("L3-asked") && table.contains("L4-beside") && table.contains("held-out class dice"), "{table}");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["train"]["holdout_classes"], serde_json::json!(["pitcher", "dice"]), "{cfg}");
    // The model reads the class asked about by its catalog size, and loads as such.
    assert_eq!(cfg["model"]["query"], "catalog_size", "{cfg}");
    let s = ok(&roep(&[
        "eval",
        "--policy",
        "rl",
        "--checkpoint",
        out.to_str().unwrap(),
        "--detector",
        "gt",
        "--level",
        "L3",
        "--episodes",
        "4",
        "--holdout-class",
        "dice",
        "--holdout-split",
        "asked",
        "--quiet",
    ]));
    assert!(s.contains("| L3-2-occ"), "{s}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let held = m["class_holdout"].as_array().unwrap();
    // In catalog order, whatever order they were given in.
    assert_eq!(held.iter().map(|c| c["class"].as_str().unwrap()).collect::<Vec<_>>(), ["pitcher", "dice"]);
    for c in held {
        for role in ["asked", "beside"] {
            let levels: Vec<&str> = c[role].as_array().unwrap().iter().map(|l| l["level"].as_str().unwrap()).collect();
            assert_eq!(levels, ["L3-2-occ", "L4-overall"], "{c}");
        }
    }
    let traces = tmp("class-holdout-traces.jsonl");
    let t = traces.to_str().unwrap();
    let s = ok(&roep(&[
        "eval",
        "--policy",
        "ideal",
        "--detector",
        "gt",
        "--level",
        "L3,L4",
        "--episodes",
        "6",
        "--holdout-class",
        "dice",
        "--holdout-split",
        "asked",
        "--traces",
        t,
        "--quiet",
    ]));
    assert!(s.contains("held-out classes dice (asked split)"), "{s}");
    let text = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(text.lines().count(), 12);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["query"], "dice", "{line}");
    }
    let e = roep(&["eval", "--policy", "ideal", "--level", "L3", "--episodes", "2", "--holdout-class", "unicorn"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("`unicorn` is not a catalog object"), "{}", String::from_utf8_lossy(&e.stderr));
    let e =
        roep(&["eval", "--policy", "ideal", "--level", "C1", "--episodes", "2", "--holdout-class", "laptop", "--holdout-split", "asked"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("laptop cannot be hidden"), "{}", String::from_utf8_lossy(&e.stderr));
    let e = roep(&["eval", "--policy", "ideal", "--level", "L3", "--episodes", "2", "--holdout-split", "beside"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("needs --holdout-class"), "{}", String::from_utf8_lossy(&e.stderr));
}

/// `--curriculum count` gives the model a count head (0..3) and trains it on C1 then C2;
/// `roep train` evaluates it on the counting levels with their count error, `roep eval` answers
/// counting questions with it (each answer a number) and refuses yes/no levels.
#[test]
fn a_count_agent_trains_with_ppo_and_answers_only_counting_questions() {
    let out = tmp("count");
    let o = out.to_str().unwrap();
    let table = ok(&roep(&[
        "train",
        "--curriculum",
        "count",
        "--obs",
        "sizes",
        "--algo",
        "ppo",
        "--reward",
        "clipped-linear",
        "--episodes",
        "128",
        "--batch",
        "32",
        "--pool",
        "8",
        "--val-episodes",
        "4",
        "--eval-every",
        "64",
        "--eval-episodes",
        "3",
        "--quiet",
        "--out",
        o,
    ]));
    assert!(table.contains("C1-count") && table.contains("C2-count") && table.contains("count MAE"), "{table}");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["model"]["head"], serde_json::json!({"count": 3}), "{cfg}");
    assert_eq!(cfg["model"]["encoding"], serde_json::json!({"classes": 27, "slots": 6, "sizes": true}), "{cfg}");
    let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let levels: Vec<&str> = metrics["levels"].as_array().unwrap().iter().map(|l| l["level"].as_str().unwrap()).collect();
    assert_eq!(levels, ["C1-count", "C2-count"], "{metrics}");
    assert!(std::fs::read_to_string(out.join("metrics.csv")).unwrap().lines().next().unwrap().ends_with(",val_count_mae"));

    let traces = tmp("count-traces.jsonl");
    ok(&roep(&[
        "eval",
        "--policy",
        "rl",
        "--checkpoint",
        o,
        "--detector",
        "gt",
        "--level",
        "C2",
        "--episodes",
        "3",
        "--quiet",
        "--traces",
        traces.to_str().unwrap(),
    ]));
    let text = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(text.lines().count(), 3, "{text}");
    for line in text.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(r["trace"]["answer"].as_u64().is_some_and(|n| n <= 3) && r["truth"].is_u64(), "{r}");
        assert_eq!(r["trace"]["policy"], "rl", "{r}");
    }
    let e = roep(&["eval", "--policy", "rl", "--checkpoint", o, "--detector", "gt", "--level", "L4", "--episodes", "2", "--quiet"]);
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("answers only \"how many\" questions"), "{}", String::from_utf8_lossy(&e.stderr));
    let e = roep(&["train", "--curriculum", "count", "--one-pool", "--out", tmp("count-one-pool").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("holds no counting tables"), "{}", String::from_utf8_lossy(&e.stderr));
}

/// Accuracy of a shipped checkpoint over 40 episodes (eval seed 3) of `level`, seen through
/// roep's trained detector on rendered views; `extra` flags go to `roep eval` as they are.
fn shipped_accuracy(checkpoint: &str, level: &str, extra: &[&str]) -> f64 {
    let json = tmp(&format!("{}-{level}.json", checkpoint.rsplit('/').next().unwrap()));
    let mut args = vec!["eval", "--policy", "rl", "--checkpoint", checkpoint, "--level", level, "--episodes", "40", "--seed", "3"];
    args.extend_from_slice(extra);
    args.extend(["--quiet", "--json", json.to_str().unwrap()]);
    ok(&roep(&args));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    doc.pointer("/levels/0/accuracy").and_then(|v| v.as_f64()).unwrap_or_else(|| panic!("no accuracy in {doc}"))
}

/// The shipped `sizes` agent never trained on table 5.5's 21 held-out pairs; on those pairs,
/// seen through roep's trained detector on rendered views (it trained on ray casts), it still
/// finds what hides behind what.
#[test]
fn the_shipped_sizes_checkpoint_judges_held_out_pairs_through_the_trained_detector() {
    let acc = shipped_accuracy("agent/models/rl-sizes-holdout21", "L3", &["--holdout", "21"]);
    // 98.15% over 2000 episodes when measured (docs/rl.md); 40 are a smoke test, not a score.
    assert!(acc >= 0.85, "{acc}");
}

/// The shipped clutter agent with measured sizes, on cluttered tables through the trained
/// detector.
#[test]
fn the_shipped_clutter_sizes_checkpoint_looks_on_cluttered_tables() {
    let acc = shipped_accuracy("agent/models/rl-clutter-sizes", "L5", &[]);
    // 97.45% over 2000 episodes when measured (its README); 40 are a smoke test, not a score.
    assert!(acc >= 0.85, "{acc}");
}

#[test]
fn the_shipped_pixels_checkpoint_reads_the_shipped_detector_and_answers() {
    let acc = shipped_accuracy("agent/models/rl-pixels", "L4", &[]);
    // 99.4% over 1000 episodes when measured; 40 episodes are a smoke test of the pair, not a score.
    assert!(acc >= 0.85, "{acc}");
}

/// Accuracy, mean moves and the traces of `checkpoint` on `episodes` L5 tables through the
/// trained detector.
fn l5_score(checkpoint: &std::path::Path, episodes: &str) -> (f64, f64, String) {
    let name = checkpoint.file_name().unwrap().to_string_lossy().to_string();
    let (json, traces) = (tmp(&format!("{name}-l5.json")), tmp(&format!("{name}-l5.jsonl")));
    let (ck, j, t) = (checkpoint.to_str().unwrap(), json.to_str().unwrap(), traces.to_str().unwrap());
    let args = ["eval", "--policy", "rl", "--checkpoint", ck, "--level", "L5", "--episodes", episodes, "--seed", "3"];
    ok(&roep(&[&args[..], &["--quiet", "--json", j, "--traces", t]].concat()));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let level = &doc["levels"][0];
    (level["accuracy"].as_f64().unwrap(), level["mean_moves"].as_f64().unwrap(), std::fs::read_to_string(&traces).unwrap())
}

/// The shipped pixels agent fine-tuned on clutter looks on cluttered tables, and its config's
/// look-or-stop readout is what `roep eval` uses: the same weights read by argmax (the field
/// removed) look less on the same episodes.
#[test]
fn the_shipped_pixels_clutter_checkpoint_reads_its_policy_look_or_stop() {
    let shipped = std::path::Path::new("agent/models/rl-pixels-clutter");
    let cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(shipped.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["model"]["readout"], "look-or-stop", "{cfg}");
    let argmax = tmp("pixels-clutter-argmax");
    std::fs::create_dir_all(&argmax).unwrap();
    for f in ["model.safetensors", "config.json"] {
        std::fs::copy(shipped.join(f), argmax.join(f)).unwrap();
    }
    let mut plain = cfg.clone();
    plain["model"].as_object_mut().unwrap().remove("readout");
    std::fs::write(argmax.join("config.json"), serde_json::to_string_pretty(&plain).unwrap()).unwrap();
    let (acc, moves, traces) = l5_score(shipped, "40");
    let (_, argmax_moves, argmax_traces) = l5_score(&argmax, "40");
    // Each step's reasoning says which readout chose its action.
    assert!(traces.contains("policy (look-or-stop): p(rotate_left)="), "{}", &traces[..traces.len().min(2000)]);
    assert!(argmax_traces.contains("policy: p(rotate_left)=") && !argmax_traces.contains("look-or-stop"));
    // 96.00% at 0.58 moves over 1000 episodes (its README), argmax 0.42; 40 are a smoke test.
    assert!(acc >= 0.85 && moves > 0.2, "{acc} at {moves} moves");
    assert!(moves > argmax_moves, "look-or-stop {moves} moves, argmax {argmax_moves}");
}
