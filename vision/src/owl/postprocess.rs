//! `logits` and `pred_boxes` -> detections: sigmoid scores, best query per box, threshold,
//! boxes back to pixels, per-class non-maximum suppression.
//!
//! As in OWL-ViT's `post_process_object_detection` (Minderer et al. 2022), each predicted box
//! is given the query it scores highest on; `score = sigmoid(logit)`.

use crate::detection::Detection;
use crate::detector::Query;
use crate::owl::preprocess::Letterbox;

/// The logistic function, which turns an OWL-ViT logit into a score in 0..1.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Detections from one image's outputs: `logits` is [N, Q] row-major, `boxes` is [N, 4] of
/// (cx, cy, w, h) fractions of the padded square. Boxes scoring below `threshold` are dropped;
/// the rest are suppressed per label at `nms_iou` and returned best first.
pub fn decode(logits: &[f32], boxes: &[f32], queries: &[Query], letterbox: &Letterbox, threshold: f32, nms_iou: f32) -> Vec<Detection> {
    let q = queries.len();
    if q == 0 {
        return Vec::new();
    }
    let n = (logits.len() / q).min(boxes.len() / 4);
    let mut dets = Vec::new();
    for i in 0..n {
        let row = &logits[i * q..(i + 1) * q];
        let Some((best, &logit)) = row.iter().enumerate().filter(|(_, l)| l.is_finite()).max_by(|a, b| a.1.total_cmp(b.1)) else {
            continue;
        };
        let score = sigmoid(logit);
        if score < threshold {
            continue;
        }
        let b = &boxes[4 * i..4 * i + 4];
        if b.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let bbox = letterbox.to_pixels(b[0], b[1], b[2], b[3]);
        dets.push(Detection { label: queries[best].label.clone(), score, bbox: Some(bbox) });
    }
    nms(dets, nms_iou)
}

/// Per-label non-maximum suppression: within each label, a box overlapping a better one by
/// more than `iou` is dropped. Output is sorted by score, best first (ties by label).
pub fn nms(mut dets: Vec<Detection>, iou: f32) -> Vec<Detection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score).then_with(|| a.label.cmp(&b.label)));
    let mut kept: Vec<Detection> = Vec::with_capacity(dets.len());
    for d in dets {
        let suppressed = kept.iter().any(|k| {
            k.label == d.label
                && match (&k.bbox, &d.bbox) {
                    (Some(a), Some(b)) => a.iou(b) > iou,
                    _ => false,
                }
        });
        if !suppressed {
            kept.push(d);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detection::BBox;

    fn logit(p: f32) -> f32 {
        (p / (1.0 - p)).ln()
    }

    fn d(label: &str, score: f32, x0: f32) -> Detection {
        Detection { label: label.into(), score, bbox: Some(BBox::from_corners(x0, 0.0, x0 + 10.0, 10.0)) }
    }

    #[test]
    fn nms_suppresses_overlaps_within_a_label_only() {
        let out = nms(vec![d("mug", 0.6, 1.0), d("mug", 0.9, 0.0), d("cup", 0.5, 0.0), d("mug", 0.7, 50.0)], 0.5);
        let got: Vec<(&str, f32)> = out.iter().map(|x| (x.label.as_str(), x.score)).collect();
        assert_eq!(got, [("mug", 0.9), ("mug", 0.7), ("cup", 0.5)]);
    }

    #[test]
    fn decode_assigns_the_best_query_thresholds_and_maps_boxes() {
        let queries = [Query::new("mug"), Query::new("laptop")];
        // Three boxes on a 200x100 image (padded square 200); fractions are exact in binary.
        let logits = [
            logit(0.9),
            logit(0.2), // box 0: mug
            logit(0.1),
            logit(0.6), // box 1: laptop
            logit(0.2),
            logit(0.25), // box 2: below the threshold
        ];
        let boxes = [0.25, 0.25, 0.125, 0.125, 0.75, 0.25, 0.25, 0.25, 0.5, 0.5, 0.125, 0.125];
        let lb = Letterbox::new(200, 100);
        let out = decode(&logits, &boxes, &queries, &lb, 0.3, 0.5);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].label, "mug");
        assert!((out[0].score - 0.9).abs() < 1e-5);
        assert_eq!(out[0].bbox, Some(BBox::from_corners(37.5, 37.5, 62.5, 62.5)));
        assert_eq!(out[1].label, "laptop");
        assert_eq!(out[1].bbox, Some(BBox::from_corners(125.0, 25.0, 175.0, 75.0)));
        // A lower threshold lets the third box in; a higher one keeps only the mug.
        assert_eq!(decode(&logits, &boxes, &queries, &lb, 0.24, 0.5).len(), 3);
        assert_eq!(decode(&logits, &boxes, &queries, &lb, 0.7, 0.5).len(), 1);
    }

    #[test]
    fn decode_suppresses_duplicate_boxes_and_skips_non_finite_values() {
        let queries = [Query::new("mug")];
        let logits = [logit(0.8), logit(0.7), f32::NAN];
        let boxes = [0.5, 0.5, 0.2, 0.2, 0.51, 0.5, 0.2, 0.2, 0.5, 0.5, 0.2, 0.2];
        let out = decode(&logits, &boxes, &queries, &Letterbox::new(100, 100), 0.1, 0.5);
        assert_eq!(out.len(), 1);
        assert!((out[0].score - 0.8).abs() < 1e-5);
    }

    proptest::proptest! {
        #[test]
        fn decoded_boxes_lie_in_the_image_and_survivors_do_not_overlap(
            w in 1u32..2000, h in 1u32..2000,
            raw in proptest::collection::vec((-0.5f32..1.5, -0.5f32..1.5, 0f32..1.5, 0f32..1.5, -6f32..6.0, -6f32..6.0), 1..40),
        ) {
            let queries = [Query::new("mug"), Query::new("pen")];
            let logits: Vec<f32> = raw.iter().flat_map(|r| [r.4, r.5]).collect();
            let boxes: Vec<f32> = raw.iter().flat_map(|r| [r.0, r.1, r.2, r.3]).collect();
            let out = decode(&logits, &boxes, &queries, &Letterbox::new(w, h), 0.2, 0.4);
            for d in &out {
                let b = d.bbox.unwrap();
                proptest::prop_assert!(d.score >= 0.2);
                proptest::prop_assert!(0.0 <= b.x0 && b.x0 <= b.x1 && b.x1 <= w as f32);
                proptest::prop_assert!(0.0 <= b.y0 && b.y0 <= b.y1 && b.y1 <= h as f32);
            }
            for (i, a) in out.iter().enumerate() {
                for b in &out[i + 1..] {
                    proptest::prop_assert!(a.score >= b.score);
                    if a.label == b.label {
                        proptest::prop_assert!(a.bbox.unwrap().iou(&b.bbox.unwrap()) <= 0.4);
                    }
                }
            }
        }
    }
}
