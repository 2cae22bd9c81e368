//! End-to-end: `roep render` and `roep dataset` store what an image shows, and
//! `roep detect --detector gt` turns a saved image back into ground-truth detections.

use std::path::PathBuf;

use super::support::{ok, roep};

fn tmp(name: &str) -> PathBuf {
    super::support::tmp("vision", name)
}

/// Labels of the detection table `roep detect` prints.
fn labels(stdout: &str) -> Vec<String> {
    stdout.lines().skip(1).take_while(|l| !l.trim().is_empty()).map(|l| l.split_whitespace().next().unwrap().to_string()).collect()
}

#[test]
fn ground_truth_on_a_rendered_view_finds_the_hidden_eraser_only_after_the_move() {
    let start = tmp("a1_2_pose0.png");
    let moved = tmp("a1_2_pose1.png");
    for (pose, path) in [("0", &start), ("1", &moved)] {
        ok(&roep(&["render", "--scenario", "scenarios/table_a1_2.toml", "--pose", pose, "--out", path.to_str().unwrap()]));
    }
    let boxes = tmp("boxes.png");
    let s = ok(&roep(&["detect", start.to_str().unwrap(), "--detector", "gt", "--queries", "all", "--out", boxes.to_str().unwrap()]));
    assert_eq!(labels(&s), ["pencil", "laptop", "mug"], "{s}");
    assert!(s.contains("I see a pencil, a laptop and a mug."), "{s}");
    assert!(boxes.exists());
    let s = ok(&roep(&["detect", moved.to_str().unwrap(), "--detector", "gt", "--queries", "eraser,laptop"]));
    assert_eq!(labels(&s), ["laptop", "eraser"], "{s}");
    // Deliberate misses: with rate 1 nothing is reported, and the description says so.
    let s = ok(&roep(&["detect", moved.to_str().unwrap(), "--detector", "gt", "--queries", "all", "--miss-rate", "1"]));
    assert!(labels(&s).is_empty(), "{s}");
}

#[test]
fn ground_truth_on_dataset_images_agrees_with_their_annotations() {
    let dir = tmp("dataset");
    ok(&roep(&["dataset", "--n", "6", "--seed", "2", "--randomize", "--out", dir.to_str().unwrap()]));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("annotations.json")).unwrap()).unwrap();
    let names: Vec<&str> = doc["categories"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    for image in doc["images"].as_array().unwrap() {
        let id = image["id"].as_u64().unwrap();
        let path = dir.join(image["file_name"].as_str().unwrap());
        let mut want: Vec<&str> = doc["annotations"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a["image_id"].as_u64() == Some(id) && a["visible_fraction"].as_f64().unwrap() >= 0.5)
            .map(|a| names[a["category_id"].as_u64().unwrap() as usize - 1])
            .collect();
        let mut got = labels(&ok(&roep(&["detect", path.to_str().unwrap(), "--detector", "gt", "--queries", "all"])));
        want.sort();
        got.sort();
        assert_eq!(got, want, "image {id}");
    }
}

#[test]
fn detect_explains_bad_input() {
    let plain = tmp("plain.png");
    // A PNG without a view record: the annotated copy `detect --out` writes is one.
    let view = tmp("view.png");
    ok(&roep(&["render", "--seed", "1", "--level", "L2", "--out", view.to_str().unwrap()]));
    ok(&roep(&["detect", view.to_str().unwrap(), "--detector", "gt", "--queries", "all", "--out", plain.to_str().unwrap()]));
    let cases: [(&[&str], &str); 4] = [
        (&["detect", plain.to_str().unwrap(), "--detector", "gt", "--queries", "mug"], "carries no roep view record"),
        (&["detect", view.to_str().unwrap(), "--detector", "gt", "--queries", "unicorn"], "`unicorn` is not a catalog object"),
        (&["detect", view.to_str().unwrap(), "--detector", "gt", "--queries", " , "], "--queries is empty"),
        (&["detect", "no/such/file.png", "--detector", "gt", "--queries", "mug"], "no/such/file.png"),
    ];
    for (args, want) in cases {
        let out = roep(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// Labels of the detection table after its header line (resolution lines may come first).
fn table_labels(stdout: &str) -> Vec<String> {
    stdout
        .lines()
        .skip_while(|l| !l.starts_with("label"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().next().unwrap().to_string())
        .collect()
}

#[test]
fn the_trained_detector_reads_free_words_and_says_which_it_does_not_know() {
    let view = tmp("trained_pose0.png");
    ok(&roep(&["render", "--scenario", "scenarios/table_a1_2.toml", "--pose", "0", "--out", view.to_str().unwrap()]));
    let boxes = tmp("trained_boxes.png");
    let s = ok(&roep(&[
        "detect",
        view.to_str().unwrap(),
        "--queries",
        "laptop computer,coffee mug,toy bear,giraffe",
        "--out",
        boxes.to_str().unwrap(),
    ]));
    assert!(s.contains("\"laptop computer\" -> laptop (a catalog word)"), "{s}");
    assert!(s.contains("\"toy bear\" -> teddy_bear (like"), "{s}");
    assert!(s.contains("\"giraffe\": unknown"), "{s}");
    let mut got = table_labels(&s);
    got.sort();
    assert_eq!(got, ["laptop", "mug"], "{s}");
    assert!(boxes.is_file());
    // Everything in view, as the default pipeline sees it: no eraser yet.
    let s = ok(&roep(&["detect", view.to_str().unwrap(), "--queries", "all"]));
    let mut got = table_labels(&s);
    got.sort();
    assert_eq!(got, ["laptop", "mug", "pencil"], "{s}");
}

#[test]
fn detect_eval_reports_the_documented_json() {
    let json = tmp("detect_eval.json");
    let s = ok(&roep(&["detect-eval", "--n", "60", "--seed", "7", "--episodes", "20", "--quiet", "--json", json.to_str().unwrap()]));
    assert!(s.contains("mAP@0.5") && s.contains("ROEP with the ideal policy"), "{s}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for k in ["Large", "Medium", "Small"] {
        for m in ["precision", "recall"] {
            let x = v["per_category"][k][m].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{k} {m} {x}");
        }
    }
    // A real check of the shipped model on 60 unseen renders: large objects are easy.
    assert!(v["per_category"]["Large"]["recall"].as_f64().unwrap() >= 0.85, "{v}");
    assert!(v["map50"].as_f64().unwrap() > 0.5);
    let ideal = &v["ideal_accuracy"];
    assert!(ideal["detector"].as_f64().unwrap() >= 0.8 && ideal["ground_truth"].as_f64().unwrap() >= 0.9, "{ideal}");
    assert_eq!(v["levels"].as_array().unwrap().len(), 4);
}

#[test]
fn eval_runs_the_trained_detector_by_default() {
    let json = tmp("eval_trained.json");
    let s = ok(&roep(&["eval", "--policy", "ideal", "--level", "L2", "--episodes", "40", "--quiet", "--json", json.to_str().unwrap()]));
    assert!(s.contains("trained detector"), "{s}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert!(v["levels"][0]["accuracy"].as_f64().unwrap() >= 0.9, "{v}");
    let bad = roep(&["eval", "--policy", "ideal", "--detector", "no/such/dir", "--level", "L1", "--episodes", "1"]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("expected `roep`, `gt` or a directory"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}
