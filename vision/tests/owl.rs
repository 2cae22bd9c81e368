//! The OWL-ViT path end to end on tiny random-weight models with OWL-ViT's graph signature
//! (vision/tests/fixtures/make_owl_fixture.py). What the models compute is meaningless; the
//! tests check the contract: names and shapes, tokens in, outputs out, decoding.

use std::path::{Path, PathBuf};

use roep_vision::owl::{OwlConfig, OwlDetector};
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{Query, RgbImage, VisionError};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn config(name: &str) -> OwlConfig {
    let mut c = OwlConfig::new(fixture(name));
    c.runtime = RuntimeOptions { threads: 2 };
    c
}

/// The 768x768 pattern make_owl_fixture.py's `test_image` draws.
fn test_image() -> RgbImage {
    RgbImage::from_fn(768, 768, |x, y| [((7 * x + 3 * y) % 256) as u8, ((5 * x + 11 * y) % 256) as u8, ((x * y) % 256) as u8]).unwrap()
}

struct Expected {
    queries: Vec<String>,
    input_ids: Vec<Vec<i64>>,
    logits: Vec<Vec<f32>>,
    pred_boxes: Vec<Vec<f32>>,
}

fn expected() -> Expected {
    let text = std::fs::read_to_string(fixture("owl_tiny_expected.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mat_f = |k: &str| -> Vec<Vec<f32>> {
        v[k].as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()).collect()
    };
    Expected {
        queries: v["queries"].as_array().unwrap().iter().map(|q| q.as_str().unwrap().to_string()).collect(),
        input_ids: v["input_ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect())
            .collect(),
        logits: mat_f("logits"),
        pred_boxes: mat_f("pred_boxes"),
    }
}

#[test]
fn loads_the_fixture_and_reads_its_image_size() {
    let det = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    assert_eq!(det.image_size(), 768);
}

#[test]
fn outputs_match_onnxruntime_in_python_for_the_same_image_and_queries() {
    let exp = expected();
    let mut det = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    let queries: Vec<Query> = exp.queries.iter().map(Query::new).collect();
    for (q, want) in queries.iter().zip(&exp.input_ids) {
        assert_eq!(&det.tokens(q).0, want, "tokens of {:?}", q.text);
    }
    let raw = det.raw(&test_image(), &queries).unwrap();
    assert_eq!(raw.num_boxes, 16);
    for i in 0..16 {
        for j in 0..2 {
            let (got, want) = (raw.logits[i * 2 + j], exp.logits[i][j]);
            assert!((got - want).abs() < 1e-4, "logit [{i},{j}]: {got} vs {want}");
        }
        for k in 0..4 {
            let (got, want) = (raw.pred_boxes[i * 4 + k], exp.pred_boxes[i][k]);
            assert!((got - want).abs() < 1e-4, "box [{i},{k}]: {got} vs {want}");
        }
    }
}

#[test]
fn detect_returns_labelled_boxes_inside_the_image_above_the_threshold() {
    let mut c = config("owl_tiny.onnx");
    c.score_threshold = 0.0;
    c.nms_iou = 1.0; // keep everything: 16 boxes, one label each
    let mut det = OwlDetector::new(c).unwrap();
    let img = RgbImage::from_fn(320, 200, |x, y| [(x % 256) as u8, (y % 256) as u8, 90]).unwrap();
    let queries = [Query::new("mug"), Query::new("bank_card")];
    let all = det.detect_image(&img, &queries).unwrap();
    assert_eq!(all.len(), 16);
    for d in &all {
        assert!(d.label == "mug" || d.label == "bank_card", "{}", d.label);
        assert!(d.score > 0.0 && d.score < 1.0);
        let b = d.bbox.unwrap();
        assert!(b.x0 >= 0.0 && b.x1 <= 320.0 && b.y0 >= 0.0 && b.y1 <= 200.0 && b.x0 <= b.x1, "{b:?}");
    }
    assert!(all.windows(2).all(|w| w[0].score >= w[1].score), "best first");
    // A threshold between the scores keeps exactly the ones above it.
    let mid = all[all.len() / 2].score;
    let mut c = config("owl_tiny.onnx");
    c.score_threshold = mid;
    c.nms_iou = 1.0;
    let mut det = OwlDetector::new(c).unwrap();
    let kept = det.detect_image(&img, &queries).unwrap();
    assert_eq!(kept.len(), all.iter().filter(|d| d.score >= mid).count());
    // Default NMS removes overlapping boxes of the same label.
    let mut det = OwlDetector::new({
        let mut c = config("owl_tiny.onnx");
        c.score_threshold = 0.0;
        c
    })
    .unwrap();
    let suppressed = det.detect_image(&img, &queries).unwrap();
    assert!(suppressed.len() < all.len());
    for (i, a) in suppressed.iter().enumerate() {
        for b in &suppressed[i + 1..] {
            if a.label == b.label {
                assert!(a.bbox.unwrap().iou(&b.bbox.unwrap()) <= 0.3);
            }
        }
    }
}

#[test]
fn a_model_with_a_fixed_query_count_runs_any_number_of_queries() {
    let exp = expected();
    let mut fixed = OwlDetector::new(config("owl_tiny_q2.onnx")).unwrap();
    let mut free = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    let img = test_image();
    let queries: Vec<Query> = ["mug", "bank_card", "laptop"].iter().map(|q| Query::new(*q)).collect();
    // Three queries through a graph fixed to two: two runs, stitched.
    let a = fixed.raw(&img, &queries).unwrap();
    let b = free.raw(&img, &queries).unwrap();
    for (x, y) in a.logits.iter().zip(&b.logits) {
        assert!((x - y).abs() < 1e-4);
    }
    // One query: padded with an empty prompt, the padding's column dropped.
    let one = fixed.raw(&img, &queries[..1]).unwrap();
    assert_eq!(one.logits.len(), 16);
    assert!((one.logits[0] - exp.logits[0][0]).abs() < 1e-4);
}

#[test]
fn wrong_input_names_are_rejected_at_load_naming_what_the_model_has() {
    let err = OwlDetector::new(config("owl_wrong_names.onnx")).err().expect("must fail");
    let msg = err.to_string();
    assert!(matches!(err, VisionError::ModelSignature { .. }), "{msg}");
    assert!(msg.contains("`pixel_values`") && msg.contains("`image` float32 [1,3,768,768]"), "{msg}");
    assert!(msg.contains("optimum-cli export onnx"), "{msg}");
}

#[test]
fn wrong_output_shapes_are_rejected_at_load() {
    let err = OwlDetector::new(config("owl_wrong_shape.onnx")).err().expect("must fail");
    let msg = err.to_string();
    assert!(msg.contains("`pred_boxes`") && msg.contains("[1,16,5]") && msg.contains("[1,?,4]"), "{msg}");
}

#[test]
fn a_missing_model_and_an_empty_query_list_are_errors() {
    let err = OwlDetector::new(config("does_not_exist.onnx")).err().expect("must fail");
    assert!(err.to_string().contains("does_not_exist.onnx"), "{err}");
    let mut det = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    let img = RgbImage::filled(32, 32, [0, 0, 0]).unwrap();
    assert!(matches!(det.detect_image(&img, &[]), Err(VisionError::EmptyQueries)));
    assert!(matches!(det.detect_image(&img, &[Query::new("")]), Err(VisionError::EmptyQuery { index: 0 })));
}

fn split(text: &str) -> OwlConfig {
    let mut c = OwlConfig::split(fixture(text), fixture("owl_tiny_image.onnx"));
    c.runtime = RuntimeOptions { threads: 2 };
    c
}

#[test]
fn the_split_graphs_give_the_joint_graphs_numbers() {
    let exp = expected();
    let mut det = OwlDetector::new(split("owl_tiny_text.onnx")).unwrap();
    let queries: Vec<Query> = exp.queries.iter().map(Query::new).collect();
    let raw = det.raw(&test_image(), &queries).unwrap();
    assert_eq!(raw.num_boxes, 16);
    for i in 0..16 {
        for j in 0..2 {
            let (got, want) = (raw.logits[i * 2 + j], exp.logits[i][j]);
            assert!((got - want).abs() < 1e-4, "logit [{i},{j}]: {got} vs {want}");
        }
        for k in 0..4 {
            assert!((raw.pred_boxes[i * 4 + k] - exp.pred_boxes[i][k]).abs() < 1e-4, "box [{i},{k}]");
        }
    }
}

#[test]
fn each_query_is_encoded_once_and_cached_embeddings_change_nothing() {
    let image = RgbImage::from_fn(256, 256, |x, y| [x as u8, y as u8, (x ^ y) as u8]).unwrap();
    let mut joint = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    assert_eq!(joint.text_encodings(), None);
    let mut det = OwlDetector::new(split("owl_tiny_text.onnx")).unwrap();
    assert_eq!(det.text_encodings(), Some((0, 0)));
    let first: Vec<Query> = ["mug", "bank_card"].map(Query::new).to_vec();
    let second: Vec<Query> = ["mug", "laptop", "mug"].map(Query::new).to_vec();
    let a = det.raw(&image, &first).unwrap();
    assert_eq!(det.text_encodings(), Some((2, 1)));
    let b = det.raw(&image, &second).unwrap();
    // Only "laptop" was new; the repeated "mug" is one embedding.
    assert_eq!(det.text_encodings(), Some((3, 2)));
    let again = det.raw(&image, &first).unwrap();
    assert_eq!(det.text_encodings(), Some((3, 2)));
    assert_eq!(again, a, "cached embeddings give bit-identical outputs");
    for (q, raw) in [(&first, &a), (&second, &b)] {
        let j = joint.raw(&image, q).unwrap();
        assert_eq!(j.num_boxes, raw.num_boxes);
        for (x, y) in j.logits.iter().zip(&raw.logits) {
            assert!((x - y).abs() < 1e-4, "{x} vs {y}");
        }
    }
    assert_eq!(det.detect_image(&image, &second).unwrap(), joint.detect_image(&image, &second).unwrap());
}

#[test]
fn a_text_graph_with_a_fixed_query_count_encodes_in_chunks() {
    let image = RgbImage::from_fn(64, 48, |x, y| [(3 * x) as u8, (2 * y) as u8, 7]).unwrap();
    let mut det = OwlDetector::new(split("owl_tiny_text_q2.onnx")).unwrap();
    let mut joint = OwlDetector::new(config("owl_tiny.onnx")).unwrap();
    let queries: Vec<Query> = ["mug", "laptop", "eraser", "pencil", "apple"].map(Query::new).to_vec();
    let raw = det.raw(&image, &queries).unwrap();
    assert_eq!(det.text_encodings(), Some((5, 3)), "5 queries in chunks of 2");
    let j = joint.raw(&image, &queries).unwrap();
    for (x, y) in j.logits.iter().zip(&raw.logits) {
        assert!((x - y).abs() < 1e-4);
    }
}

#[test]
fn an_export_directory_with_both_graphs_loads_as_split() {
    let dir = std::env::temp_dir().join(format!("roep-owl-split-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(fixture("owl_tiny_text.onnx"), dir.join("text_model.onnx")).unwrap();
    std::fs::copy(fixture("owl_tiny_image.onnx"), dir.join("image_model.onnx")).unwrap();
    let c = OwlConfig::from_dir(&dir);
    assert_eq!(c.text_model.as_deref(), Some(dir.join("text_model.onnx").as_path()));
    let det = OwlDetector::new(c).unwrap();
    assert_eq!(det.text_encodings(), Some((0, 0)));
    std::fs::remove_file(dir.join("text_model.onnx")).unwrap();
    assert_eq!(OwlConfig::from_dir(&dir).model, dir.join("model.onnx"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn swapped_split_graphs_are_rejected_naming_the_missing_tensor() {
    // The joint graph in the text graph's place, and the text graph in the image graph's.
    let mut c = OwlConfig::split(fixture("owl_tiny.onnx"), fixture("owl_tiny_image.onnx"));
    c.runtime = RuntimeOptions { threads: 1 };
    let e = OwlDetector::new(c).err().expect("an error").to_string();
    assert!(e.contains("text_embeds"), "{e}");
    let mut c = OwlConfig::split(fixture("owl_tiny_text.onnx"), fixture("owl_tiny_text.onnx"));
    c.runtime = RuntimeOptions { threads: 1 };
    let e = OwlDetector::new(c).err().expect("an error").to_string();
    assert!(e.contains("text_embeds") || e.contains("pixel_values"), "{e}");
}
