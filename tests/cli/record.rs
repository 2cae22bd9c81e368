//! `--record FILE.mcap`: recordings read back by independent programs (the Python `mcap` and
//! `mcap-ros2-support` packages, pypng for the saved views) and replayed by `roep replay`.

use super::support::{ok, python, read_mcap, roep, tmp};

fn count(summary: &serde_json::Value, topic: &str) -> u64 {
    summary["counts"][topic].as_u64().unwrap_or(0)
}

#[test]
fn an_asked_question_is_recorded_with_its_views_drive_and_decisions_and_replays() {
    let Some(py) = python() else { return };
    let (views, file) = (tmp("record", "ask-views"), tmp("record", "ask.mcap"));
    let out = ok(&roep(&[
        "ask",
        "--scenario",
        "scenarios/table_a1_2.toml",
        "--policy",
        "ideal",
        "--detector",
        "gt",
        "--views",
        views.to_str().unwrap(),
        "--record",
        file.to_str().unwrap(),
        "--json",
    ]));
    let asked: serde_json::Value = serde_json::from_str(&out).unwrap();
    let steps = asked["actions"].as_array().unwrap().len() as u64;
    let moves = asked["moves"].as_u64().unwrap();
    assert!(moves >= 1, "the eraser is hidden from the start: {asked}");
    let first_view = asked["views"][0].as_str().unwrap();
    let focal_px = roep_sim::world::CameraModel::default().focal_px();
    // Table A.1 scenario 2: a laptop, the eraser behind it, a pencil and a mug.
    let s = read_mcap(&py, &file, serde_json::json!({ "png": first_view, "focal_px": focal_px, "scene_objects": 4 }));
    for check in ["image equals the PNG", "depth decodes", "camera info fits the image", "scene drawn"] {
        assert!(s["checks"].as_array().unwrap().iter().any(|c| c == check), "{check}: {s}");
    }
    for (topic, n) in [
        ("/camera/image", steps),
        ("/camera/depth", steps),
        ("/camera/camera_info", steps),
        ("/camera/detections", steps),
        ("/roep/decision", steps),
    ] {
        assert_eq!(count(&s, topic), n, "{topic}: {s}");
    }
    assert_eq!(
        (count(&s, "/roep/episode"), count(&s, "/roep/question"), count(&s, "/roep/answer"), count(&s, "/scene")),
        (2, 1, 1, 1),
        "{s}"
    );
    // Driven moves: every control tick's command, pose and TF, and the scans taken.
    assert!(count(&s, "/cmd_vel") > 10 * moves, "{s}");
    assert!(count(&s, "/odom") > count(&s, "/cmd_vel") && count(&s, "/tf") == count(&s, "/odom"), "{s}");
    assert!(count(&s, "/scan") > moves, "{s}");
    assert_eq!(s["answers"], serde_json::json!([asked["answer"]]), "{s}");
    assert_eq!(s["decisions"], asked["actions"], "{s}");

    let replayed = ok(&roep(&["replay", file.to_str().unwrap()]));
    assert!(replayed.contains("1 episodes replayed") && replayed.contains("1 the same"), "{replayed}");
}

#[test]
fn an_evaluation_records_its_episodes_in_sequence_and_replays_them() {
    let Some(py) = python() else { return };
    let file = tmp("record", "eval.mcap");
    ok(&roep(&[
        "eval",
        "--policy",
        "ideal",
        "--level",
        "L3",
        "--episodes",
        "6",
        "--detector",
        "gt",
        "--perception",
        "mask",
        "--threads",
        "2",
        "--quiet",
        "--record",
        file.to_str().unwrap(),
    ]));
    // L3's scenes hold two objects, the smaller behind the larger.
    let s = read_mcap(&py, &file, serde_json::json!({ "scene_objects": 2 }));
    assert_eq!(count(&s, "/scene"), 6, "each episode's table drawn: {s}");
    let episodes = s["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 12, "a start and an end per episode: {s}");
    // On the recording's clock episodes follow one another: start, end, start, end, ...
    for (k, e) in episodes.iter().enumerate() {
        assert_eq!(e["event"], if k % 2 == 0 { "start" } else { "end" }, "{s}");
        assert_eq!(e["episode"], (k / 2) as u64, "{s}");
    }
    // Each episode once, in index order: two workers finish them in any order, and none starts
    // so far ahead of the oldest unfinished one that the recorder's window would overflow.
    let labels: Vec<&str> = episodes.iter().step_by(2).map(|e| e["label"].as_str().unwrap()).collect();
    assert_eq!(labels, ["L3-2-occ #0", "L3-2-occ #1", "L3-2-occ #2", "L3-2-occ #3", "L3-2-occ #4", "L3-2-occ #5"], "{s}");
    assert_eq!(count(&s, "/roep/answer"), 6);
    assert_eq!(count(&s, "/camera/image"), count(&s, "/roep/decision"), "a rendered view per decision: {s}");
    let replayed = ok(&roep(&["replay", file.to_str().unwrap()]));
    assert!(replayed.contains("6 episodes replayed") && replayed.contains("6 the same"), "{replayed}");

    // Cut as a command killed while recording leaves it: the episodes before the cut replay.
    let bytes = std::fs::read(&file).unwrap();
    let cut = tmp("record", "eval-cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = roep(&["replay", cut.to_str().unwrap()]);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("eval-cut.mcap ends early"), "{stderr}");
    let kept: usize =
        stdout.split(" episodes replayed").next().and_then(|s| s.trim().rsplit(' ').next()).and_then(|n| n.parse().ok()).unwrap();
    assert!((1..6).contains(&kept) && stdout.contains(&format!("{kept} the same")), "{stdout}");
}

#[test]
fn a_file_that_is_not_a_recording_is_refused_by_name() {
    let bad = tmp("record", "bad.mcap");
    std::fs::write(&bad, b"not an mcap file at all").unwrap();
    let out = roep(&["replay", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.mcap"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
