//! End-to-end: `roep ask`, `roep replay`, `roep prompt show` and `roep eval` with the LLM
//! policy and rendered perception, through the real binary, renderer and embedded model.

use std::path::PathBuf;
use std::process::Command;

use super::support::{ok, roep};

fn tmp(name: &str) -> PathBuf {
    super::support::tmp("agent", name)
}

#[test]
fn ask_finds_the_hidden_eraser_through_rendered_views() {
    let views = tmp("views-ask");
    let out = roep(&[
        "ask",
        "--scenario",
        "scenarios/table_a1_2.toml",
        "--chain",
        "structured",
        "--sizes",
        "catalog",
        "--json",
        "--views",
        views.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_str(&ok(&out)).unwrap();
    assert_eq!(v["answer"], "yes");
    assert_eq!(v["correct"], true);
    let actions: Vec<&str> = v["actions"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert!(actions[0].starts_with("rotate_"), "{actions:?}");
    assert_eq!(*actions.last().unwrap(), "stop_and_predict");
    assert_eq!(v["moves"].as_u64().unwrap() as usize, actions.len() - 1);
    assert!(v["reasoning"].as_str().unwrap().contains("eraser"));
    // One rendered PNG per view.
    let files = v["views"].as_array().unwrap();
    assert_eq!(files.len(), actions.len());
    for f in files {
        let bytes = std::fs::read(f.as_str().unwrap()).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
    }
}

#[test]
fn ask_drives_by_default_and_finds_the_hidden_eraser_after_one_driven_move() {
    let ask = |extra: &[&str], views: &str| {
        let views = tmp(views);
        let args = [
            &["ask", "--scenario", "scenarios/table_a1_2.toml", "--policy", "ideal", "--json", "--views", views.to_str().unwrap()][..],
            extra,
        ]
        .concat();
        serde_json::from_str::<serde_json::Value>(&ok(&roep(&args))).unwrap()
    };
    // The trained detector on views rendered from wherever the base really ended up.
    let v = ask(&[], "drive-views");
    assert_eq!(v["answer"], "yes", "{v}");
    assert_eq!(v["moves"], 1, "{v}");
    let m = &v["moves_driven"][0];
    assert!(m["accuracy"]["arc_error_deg"].as_f64().unwrap().abs() < 2.0, "{v}");
    assert!(m["accuracy"]["radius_error_m"].as_f64().unwrap().abs() < 0.03, "{v}");
    assert!(m["seconds"].as_f64().unwrap() > 0.5, "a driven move takes simulated time: {v}");
    // Teleporting has no drive to report.
    let v = ask(&["--motion", "teleport"], "tele-views");
    assert_eq!(v["moves"], 1);
    assert!(v["moves_driven"][0].get("accuracy").is_none(), "{v}");
    // The move's reasoning names the occluder as a noun phrase, with its article.
    let first = v["reasoning"].as_str().unwrap();
    assert!(first.contains("An eraser is smaller than the laptop and could be hidden behind it"), "{first}");
}

#[test]
fn an_asked_episode_saved_with_traces_replays_and_opens_as_a_scenario_record() {
    let traces = tmp("ask-traces.jsonl");
    let views = tmp("ask-traces-views");
    let args = ["ask", "--scenario", "scenarios/table_a1_2.toml", "--policy", "ideal", "--motion", "teleport", "--json"];
    let extra = ["--views", views.to_str().unwrap(), "--traces", traces.to_str().unwrap()];
    let v: serde_json::Value = serde_json::from_str(&ok(&roep(&[&args[..], &extra[..]].concat()))).unwrap();
    let text = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    let r: serde_json::Value = serde_json::from_str(text.trim_end()).unwrap();
    // The scenario record `roep eval --traces` writes, with the answer the command printed.
    assert_eq!(r["file"], "scenarios/table_a1_2.toml");
    assert_eq!((r["truth"].as_bool(), r["correct"].as_bool()), (Some(true), Some(true)));
    assert_eq!(r["trace"]["answer"].as_bool().map(|a| if a { "yes" } else { "no" }), v["answer"].as_str());
    assert_eq!(r["moves"], v["moves"]);
    let replay = ok(&roep(&["replay", traces.to_str().unwrap()]));
    assert!(replay.contains("1 episodes replayed") && replay.contains("1 the same, 0 different"), "{replay}");
    // A question of one's own has no known truth: the bare trace is written.
    let own =
        ["ask", "Is there a mug on the table?", "--scenario", "scenarios/table_a1_2.toml", "--policy", "ideal", "--motion", "teleport"];
    ok(&roep(&[&own[..], &extra[..]].concat()));
    let r: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&traces).unwrap().trim_end()).unwrap();
    assert!(r.get("truth").is_none() && r["steps"].is_array(), "{r}");
}

/// `roep ask` on scenarios/counting/coins.toml with ground-truth perception and teleport motion,
/// `extra` flags (the policy and its settings) before `--json`.
fn ask_coins(extra: &[&str]) -> std::process::Output {
    let mut args = vec!["ask", "--scenario", "scenarios/counting/coins.toml", "--detector", "gt", "--motion", "teleport"];
    args.extend_from_slice(extra);
    roep(&args)
}

/// A counting question end to end: the ideal walk looks behind the laptop, locates the coin it
/// finds there, and does not count the two it sees again; plain `rl` counts with its count head;
/// a yes/no RL checkpoint refuses instead of passing off the runner's tally.
#[test]
fn ask_counts_the_coins_including_the_one_behind_the_laptop() {
    let v: serde_json::Value = serde_json::from_str(&ok(&ask_coins(&["--policy", "ideal", "--json"]))).unwrap();
    assert_eq!((v["answer"].as_str(), v["truth"].as_str(), v["correct"].as_bool()), (Some("3"), Some("3"), Some(true)), "{v}");
    assert!(v["moves"].as_u64().unwrap() >= 1, "{v}");
    assert!(v["reasoning"].as_str().unwrap().contains("I count 3 coins"), "{v}");
    // The same scene asked whether: yes at once, as before.
    let out = roep(&[
        "ask",
        "Is there a coin?",
        "--scenario",
        "scenarios/counting/coins.toml",
        "--policy",
        "ideal",
        "--detector",
        "gt",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&ok(&out)).unwrap();
    assert_eq!((v["answer"].as_str(), v["moves"].as_u64()), (Some("yes"), Some(0)), "{v}");
    // Plain `rl` counts with the shipped count head (agent/models/rl-count): its answer is a
    // number and its reasoning the head's distribution over the counts.
    let v: serde_json::Value = serde_json::from_str(&ok(&ask_coins(&["--policy", "rl", "--json"]))).unwrap();
    assert!(v["answer"].as_str().unwrap().parse::<u8>().is_ok(), "{v}");
    assert!(v["reasoning"].as_str().unwrap().contains("p(count)=[0:"), "{v}");
    // A yes/no checkpoint given alone refuses to count rather than answer from a tally.
    let out = ask_coins(&["--policy", "rl", "--checkpoint", "agent/models/rl-detections"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("answers only yes-or-no questions"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `roep eval` on the counting levels scores exact counts and reports the mean absolute
/// error; every traced answer is a number.
#[test]
fn eval_scores_counting_levels_by_exact_count_and_absolute_error() {
    let json = tmp("count-eval.json");
    let traces = tmp("count-traces.jsonl");
    let out = roep(&[
        "eval",
        "--policy",
        "ideal,passive",
        "--level",
        "count",
        "--episodes",
        "40",
        "--detector",
        "gt",
        "--json",
        json.to_str().unwrap(),
        "--traces",
        traces.to_str().unwrap(),
    ]);
    let text = ok(&out);
    assert!(text.contains("C1-count") && text.contains("mean absolute error of the count"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let policies = v.as_array().unwrap();
    let level = |p: usize, l: usize| &policies[p]["levels"][l];
    for l in 0..2 {
        let (ideal, passive) = (level(0, l), level(1, l));
        assert!(ideal["accuracy"].as_f64().unwrap() > passive["accuracy"].as_f64().unwrap(), "{ideal} {passive}");
        assert!(ideal["count_mae"].as_f64().unwrap() < passive["count_mae"].as_f64().unwrap(), "{ideal} {passive}");
    }
    let lines = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(lines.lines().count(), 160);
    for line in lines.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(r["truth"].is_u64() && r["trace"]["answer"].is_u64(), "{r}");
        assert_eq!(r["correct"].as_bool().unwrap(), r["truth"] == r["trace"]["answer"]);
    }
    let replay = ok(&roep(&["replay", traces.to_str().unwrap()]));
    assert!(replay.contains("160 the same, 0 different"), "{replay}");
}

#[test]
fn ask_states_what_it_can_answer_instead_of_guessing() {
    // The refusal is said on stdout, and the exit status (2) tells scripts it is no answer.
    let out = roep(&["ask", "What colour is the mug?", "--scenario", "scenarios/table_a1_1.toml", "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["answer"].is_null());
    assert!(v["error"].as_str().unwrap().contains("whether an object is on the table or how many"));
    let out = roep(&["ask", "Is there a giraffe on the table?", "--scenario", "scenarios/table_a1_1.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stdout).contains("I do not know that object"));
    assert!(out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn model_traces_replay_to_the_same_actions_and_a_changed_record_is_caught() {
    let traces = tmp("llm-traces.jsonl");
    let cache = tmp("llm-cache");
    // The real embedded model asks the size questions (scored choices).
    let out = roep(&[
        "eval",
        "--policy",
        "llm",
        "--chain",
        "structured",
        "--sizes",
        "ask",
        "--level",
        "none",
        "--scenarios",
        "scenarios",
        "--detector",
        "gt",
        "--traces",
        traces.to_str().unwrap(),
        "--cache",
        cache.to_str().unwrap(),
        "--quiet",
    ]);
    let text = ok(&out);
    assert!(text.contains("LLM calls, policy llm-structured-ask"), "{text}");
    let lines: Vec<String> = std::fs::read_to_string(&traces).unwrap().lines().map(String::from).collect();
    assert_eq!(lines.len(), 3);
    let replay = ok(&roep(&["replay", traces.to_str().unwrap()]));
    assert!(replay.contains("3 episodes replayed"), "{replay}");
    assert!(replay.contains("3 the same, 0 different"), "{replay}");

    // Change one recorded scoring's choices: the replay must refuse it, naming the call.
    let mut tampered = Vec::new();
    let mut changed = false;
    for l in &lines {
        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
        if !changed {
            for step in v["trace"]["steps"].as_array_mut().unwrap() {
                // `get_mut`, not indexing: indexing a missing key would insert a null.
                let calls = step.get_mut("output").and_then(|o| o.get_mut("calls")).and_then(|c| c.as_array_mut());
                if let Some(call) = calls.and_then(|c| c.first_mut()) {
                    if call["kind"] == "score" {
                        call["choices"][0] = serde_json::json!("Bigger");
                        changed = true;
                        break;
                    }
                }
            }
        }
        tampered.push(serde_json::to_string(&v).unwrap());
    }
    assert!(changed, "scenario 2 asks the model about sizes");
    let bad = tmp("tampered.jsonl");
    std::fs::write(&bad, tampered.join("\n")).unwrap();
    let out = roep(&["replay", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("DIFFERS") && text.contains("differs from the trace"), "{text}");
}

#[test]
fn rl_traces_replay_from_their_spec_for_both_observations() {
    // The detections agent on ray-cast ground truth, and the pixels agent, whose detector
    // features the trace keeps, on the trained detector's rendered views.
    for (name, flags) in [
        ("rl-detections", &["--detector", "gt", "--level", "L3", "--episodes", "30"][..]),
        ("rl-pixels", &["--checkpoint", "agent/models/rl-pixels", "--level", "L3", "--episodes", "6"][..]),
    ] {
        let traces = tmp(&format!("{name}.jsonl"));
        let mut args = vec!["eval", "--policy", "rl", "--quiet", "--traces", traces.to_str().unwrap()];
        args.extend_from_slice(flags);
        ok(&roep(&args));
        let first: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&traces).unwrap().lines().next().unwrap()).unwrap();
        assert_eq!(first["trace"]["spec"]["kind"], "rl", "{first}");
        let replay = ok(&roep(&["replay", traces.to_str().unwrap()]));
        let n = if name == "rl-pixels" { 6 } else { 30 };
        assert!(
            replay.contains(&format!("{n} episodes replayed")) && replay.contains(&format!("{n} the same, 0 different")),
            "{name}: {replay}"
        );
        // A trace whose features were dropped cannot feed the pixels agent: the replay says so.
        if name == "rl-pixels" {
            let stripped: Vec<String> =
                std::fs::read_to_string(&traces).unwrap().lines().map(|l| l.replace("\"features\":[", "\"dropped\":[")).collect();
            let bad = tmp("rl-pixels-stripped.jsonl");
            std::fs::write(&bad, stripped.join("\n")).unwrap();
            let out = roep(&["replay", bad.to_str().unwrap()]);
            assert!(
                !out.status.success() && String::from_utf8_lossy(&out.stdout).contains("no detector features"),
                "{}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
    }
}

#[test]
fn eval_with_rendered_masks_and_a_corrupted_detector() {
    let clean = roep(&[
        "eval",
        "--policy",
        "ideal",
        "--detector",
        "gt",
        "--perception",
        "mask",
        "--level",
        "L3",
        "--episodes",
        "30",
        "--quiet",
        "--json",
        tmp("mask.json").to_str().unwrap(),
    ]);
    let text = ok(&clean);
    assert!(text.contains("ground truth (rendered masks)"), "{text}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(tmp("mask.json")).unwrap()).unwrap();
    let acc = v["levels"][0]["accuracy"].as_f64().unwrap();
    assert!(acc >= 0.9, "ideal on rendered masks: {acc}");

    // Missing every object: the robot never sees the target and always answers no.
    let blind = roep(&[
        "eval",
        "--policy",
        "passive",
        "--detector",
        "gt",
        "--miss-rate",
        "1",
        "--level",
        "L1",
        "--episodes",
        "200",
        "--quiet",
        "--json",
        tmp("blind.json").to_str().unwrap(),
    ]);
    ok(&blind);
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(tmp("blind.json")).unwrap()).unwrap();
    let acc = v["levels"][0]["accuracy"].as_f64().unwrap();
    assert!((0.3..0.7).contains(&acc), "a blind robot is right only on the no-questions: {acc}");
    let bad = roep(&["eval", "--policy", "ideal", "--detector", "gt", "--miss-rate", "1.5", "--level", "L1", "--episodes", "1"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("miss rate 1.5 is not a probability"));
    // Deliberate errors and visibility sources belong to ground truth, not the trained detector.
    for flags in [&["--miss-rate", "0.1"][..], &["--perception", "mask"][..]] {
        let mut a = vec!["eval", "--policy", "ideal", "--level", "L1", "--episodes", "1"];
        a.extend_from_slice(flags);
        let out = roep(&a);
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("add --detector gt"), "{flags:?}");
    }
}

#[test]
fn prompt_show_prints_the_assembled_initial_prompt() {
    let out = ok(&roep(&["prompt", "show", "--scenario", "scenarios/table_a1_2.toml"]));
    assert!(out.contains("=== system ==="), "{out}");
    assert!(out.contains("rotate_left") && out.contains("stop_and_predict"));
    assert!(out.contains("Question: Is there an eraser on the table?"));
    assert!(out.contains("Observation: I see a pencil, a laptop and a mug."), "{out}");
}

#[test]
fn chat_answers_questions_and_its_commands() {
    use std::io::Write;
    let views = tmp("views-chat");
    let traces = tmp("chat-traces.jsonl");
    let mut child = Command::new(env!("CARGO_BIN_EXE_roep"))
        // Ground truth, so that the one move the eraser needs is exact; the trained detector's
        // own run of this scene is in ask_finds_the_hidden_eraser_through_rendered_views.
        .args([
            "chat",
            "--scenario",
            "scenarios/table_a1_2.toml",
            "--sizes",
            "catalog",
            "--no-preview",
            "--detector",
            "gt",
            "--views",
            views.to_str().unwrap(),
            "--traces",
            traces.to_str().unwrap(),
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"/help\n/scene\nWhat colour is the laptop?\nIs there an eraser on the table?\nHow many coins are there?\n/bogus\n/view\n/new 5\n/quit\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let text = ok(&out);
    assert!(text.contains("/new [SEED]"), "{text}");
    assert!(text.contains("On the table (the robot does not get this): a laptop, an eraser"), "{text}");
    assert!(text.contains("robot> I can only answer whether an object is on the table"), "{text}");
    let counted = text
        .lines()
        .any(|l| l.strip_prefix("robot> ").is_some_and(|a| a.starts_with(|c: char| c.is_ascii_digit()) && a.contains(". (after ")));
    assert!(counted, "the counting question gets a number: {text}");
    assert!(text.contains("Action: rotate_"), "{text}");
    assert!(text.contains("robot> Yes. (after 1 move(s))"), "{text}");
    assert!(text.contains("unknown command /bogus"), "{text}");
    assert!(text.contains("Start view:") && views.join("chat-start.png").is_file(), "{text}");
    assert!(text.contains("New scene: L4-overall seed 5 index 0"), "{text}");
    // The one answered question, as the scenario record `roep eval --traces` writes; it replays.
    let lines = std::fs::read_to_string(&traces).unwrap();
    assert_eq!(lines.lines().count(), 2, "{lines}");
    let r: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    assert_eq!(
        (r["file"].as_str(), r["truth"].as_bool(), r["correct"].as_bool()),
        (Some("scenarios/table_a1_2.toml"), Some(true), Some(true))
    );
    let replay = ok(&roep(&["replay", traces.to_str().unwrap()]));
    assert!(replay.contains("2 episodes replayed") && replay.contains("2 the same, 0 different"), "{replay}");
}

#[test]
fn dialogues_mark_each_replys_decision_and_change_nothing_else() {
    let plain = tmp("dialogues-plain.jsonl");
    let marked = tmp("dialogues-marked.jsonl");
    let base = ["dialogues", "--episodes", "12", "--seed", "3", "--detector", "gt", "--quiet", "--out"];
    ok(&roep(&[&base[..], &[plain.to_str().unwrap()]].concat()));
    let said = ok(&roep(&[&base[..], &[marked.to_str().unwrap(), "--mark-decisions", "4"]].concat()));
    assert!(said.contains("without a clean split") && said.contains("(0 without"), "{said}");
    let lines = |p: &std::path::Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    };
    let actions = tmp("dialogues-actions.jsonl");
    let said = ok(&roep(&[&base[..], &[actions.to_str().unwrap(), "--mark-actions"]].concat()));
    assert!(said.contains("marked the action line in") && said.contains("(0 without"), "{said}");
    for line in std::fs::read_to_string(&actions).unwrap().lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let m: Vec<u64> = v["train"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
        // Each reply ends in its marked action line: every 2 is followed by a 2 or by the
        // turn's end (0), and each learnt run (a reply) holds some 2s unless it is a size answer.
        assert!(m.windows(2).all(|w| w[0] != 2 || w[1] != 1), "{m:?}");
        let replies: Vec<&[u64]> = m.split(|&x| x == 0).filter(|r| !r.is_empty()).collect();
        if v["source"] != "size" {
            assert!(replies.iter().all(|r| r.contains(&2) && r[0] == 1), "{m:?}");
        }
    }
    let (plain, marked) = (lines(&plain), lines(&marked));
    assert_eq!(plain.len(), marked.len());
    let mask = |v: &serde_json::Value| -> Vec<u64> { v["train"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect() };
    for (p, m) in plain.iter().zip(&marked) {
        assert_eq!(p["ids"], m["ids"], "the same tokens");
        let (p, m_mask) = (mask(p), mask(m));
        // The same tokens are learnt; only their weight class differs.
        assert_eq!(p, m_mask.iter().map(|&x| x.min(1)).collect::<Vec<_>>());
        let twos = m_mask.iter().filter(|&&x| x == 2).count();
        if m["source"] == "size" {
            assert_eq!(twos, 0, "size answers are not marked");
        } else {
            // Each reply's opening (1s), then at most 4 decision tokens (2s), then 1s again.
            let runs: Vec<usize> = m_mask.split(|&x| x != 2).map(|r| r.len()).filter(|&l| l > 0).collect();
            assert!(!runs.is_empty() && runs.iter().all(|&l| l == 4), "{runs:?}");
            assert!(twos < m_mask.iter().filter(|&&x| x > 0).count(), "{twos}");
        }
    }
}
