//! End-to-end: the `roep` binary's eval and scene commands, and its errors on bad input.

use super::support::roep;

fn tmp(name: &str) -> std::path::PathBuf {
    super::support::tmp("eval", name)
}

#[test]
fn eval_writes_the_documented_json_and_solves_table_a1() {
    let json = tmp("eval.json");
    let traces = tmp("traces.jsonl");
    let out = roep(&[
        "eval",
        "--policy",
        "ideal",
        "--level",
        "all",
        "--episodes",
        "300",
        "--seed",
        "5",
        "--scenarios",
        "scenarios",
        "--detector",
        "gt",
        "--json",
        json.to_str().unwrap(),
        "--traces",
        traces.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["policy"], "ideal");
    let levels = v["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 4);
    assert_eq!(levels[3]["level"], "L4-overall");
    for l in levels {
        assert_eq!(l["episodes"], 300);
        assert!(l["accuracy"].as_f64().unwrap() >= 0.98, "{l}");
        assert!(l["mean_moves"].as_f64().unwrap() <= 1.0);
    }
    let scen = v["scenarios"].as_array().unwrap();
    assert_eq!(scen.len(), 3);
    assert!(scen.iter().all(|s| s["correct"] == true), "{scen:?}");
    // Scenario 2: the eraser is found after one rotation.
    assert_eq!(scen[1]["moves"], 1);
    let lines = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(lines.lines().count(), 4 * 300 + 3);
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    assert!(first["trace"]["steps"].as_array().is_some_and(|s| !s.is_empty()));
    assert!(first.get("truth").is_some() && first["trace"].get("truth").is_none(), "truth stays outside the policy's trace");
}

#[test]
fn the_same_seed_gives_the_same_episodes() {
    let run = |seed: &str| {
        let t = tmp(&format!("t{seed}.jsonl"));
        let out = roep(&[
            "eval",
            "--policy",
            "random",
            "--level",
            "L4",
            "--episodes",
            "50",
            "--seed",
            seed,
            "--traces",
            t.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(out.status.success());
        // Lines are written as episodes finish, so their order follows the worker threads.
        let mut lines: Vec<String> = std::fs::read_to_string(t).unwrap().lines().map(str::to_string).collect();
        lines.sort();
        lines
    };
    assert_eq!(run("9"), run("9"));
    assert_ne!(run("9"), run("10"));
}

#[test]
fn bad_input_gets_clear_errors_not_panics() {
    let cases: &[(&[&str], &str)] = &[
        (&["eval", "--policy", "clever"], "passive, random, exhaustive, ideal"),
        (&["eval", "--level", "L7"], "L1-1-vis"),
        (&["eval", "--episodes", "0"], "at least 1"),
        (&["eval", "--seed", "-3"], "non-negative"),
        (&["scene", "--scenario", "no/such/file.toml"], "no/such/file.toml"),
        (&["eval", "--visible", "0.2", "--occluded", "0.4"], "occluded <= visible"),
    ];
    for (args, needle) in cases {
        let out = roep(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn a_malformed_scenario_names_file_and_line() {
    let bad = tmp("bad.toml");
    std::fs::write(&bad, "question = \"Is there a mug on the table?\"\n[[object]]\nname = \"mugg\"\nx = 0.0\ny = 0.0\n").unwrap();
    let out = roep(&["scene", "--scenario", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("bad.toml:3") && err.contains("mugg"), "{err}");
}

#[test]
fn scene_json_lists_objects_and_twelve_poses() {
    let svg = tmp("scene.svg");
    let out = roep(&["scene", "--seed", "3", "--level", "L3", "--json", "--svg", svg.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["objects"].as_array().unwrap().len(), 2);
    assert_eq!(v["poses"].as_array().unwrap().len(), 12);
    // The second object is the occluded one: not visible from the start pose.
    let hidden = v["objects"][1]["name"].as_str().unwrap();
    assert!(!v["poses"][0]["visible"].as_array().unwrap().iter().any(|n| n == hidden));
    assert!(std::fs::read_to_string(svg).unwrap().starts_with("<svg"));
}

#[test]
fn a_failing_policy_stops_the_run_but_what_finished_is_written() {
    // Nothing listens on port 9 of loopback: the LLM's first request fails (after the HTTP
    // retries), and the ideal policy's finished level must still reach the table and JSON.
    let json = tmp("partial.json");
    let out = roep(&[
        "eval",
        "--policy",
        "ideal,llm",
        "--backend",
        "http",
        "--base-url",
        "http://127.0.0.1:9",
        "--level",
        "L1",
        "--episodes",
        "20",
        "--json",
        json.to_str().unwrap(),
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("stopped early") && err.contains("policy llm on L1-1-vis"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v[0]["policy"], "ideal");
    assert_eq!(v[0]["levels"][0]["episodes"], 20);
    assert!(String::from_utf8_lossy(&out.stdout).contains("ideal"));
}

#[test]
fn three_shards_merge_into_the_document_and_table_of_one_run() {
    use super::support::ok;
    let common = ["eval", "--policy", "ideal,random", "--detector", "gt", "--level", "all", "--episodes", "50", "--seed", "4", "--quiet"];
    fn with<'a>(common: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [common, &["--scenarios", "scenarios"], extra].concat()
    }
    let whole = tmp("whole.json");
    let whole_table = ok(&roep(&with(&common, &["--json", whole.to_str().unwrap()])));
    let shards: Vec<std::path::PathBuf> = (0..3).map(|k| tmp(&format!("shard{k}.json"))).collect();
    for (k, path) in shards.iter().enumerate() {
        let part = format!("{k}/3");
        let table = ok(&roep(&with(&common, &["--shard", &part, "--json", path.to_str().unwrap()])));
        assert!(table.contains(&format!("shard {part} of 50 episodes per level")), "{table}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        // Shard k holds episodes k, k+3, ...: 17, 17 and 16 of each level's 50.
        assert_eq!(v[0]["levels"][0]["episodes"], [17, 17, 16][k], "{}", v[0]["levels"]);
    }
    let merged = tmp("merged.json");
    let paths: Vec<&str> = shards.iter().rev().map(|p| p.to_str().unwrap()).collect();
    let out = roep(&[&["eval", "merge"][..], &paths, &["--json", merged.to_str().unwrap()]].concat());
    let merged_table = ok(&out);
    // Episode for episode, interval for interval: the same bytes as the unsharded run.
    assert_eq!(std::fs::read_to_string(&merged).unwrap(), std::fs::read_to_string(&whole).unwrap());
    assert_eq!(merged_table, whole_table);

    let refused = |args: &[&str], needle: &str| {
        let out = roep(&[&["eval", "merge"][..], args].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains(needle), "expected `{needle}` in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    };
    let [s0, s1, s2] = [0, 1, 2].map(|k| shards[k].to_str().unwrap());
    refused(&[s0, s1], "shards 2 of 3 are missing");
    refused(&[s0, s1, s1, s2], "both hold shard 1/3");
    refused(&[s0, whole.to_str().unwrap()], "is a whole run, not a shard");
    let other_seed = tmp("other_seed.json");
    let mut seeded = with(&common, &["--shard", "2/3", "--json", other_seed.to_str().unwrap()]);
    seeded[10] = "5";
    ok(&roep(&seeded));
    refused(&[s0, s1, other_seed.to_str().unwrap()], "the seed (4 vs 5)");
    let bad = tmp("not_json.json");
    std::fs::write(&bad, "{\"policy\": 3").unwrap();
    refused(&[s0, bad.to_str().unwrap()], "not a `roep eval --json` document");
    let bad_shard = roep(&[&common[..], &["--shard", "3/3"]].concat());
    assert!(String::from_utf8_lossy(&bad_shard.stderr).contains("expected K/N with 0 <= K < N"));
}
