//! Detections on the wire: roep's [`Detection`] as a `vision_msgs/Detection2DArray`.
//!
//! The label travels as `class_id` (a catalog name such as `bank_card`); a detection without
//! a box is sent with a zero-size box, which reads back as `None`.

use roep_msgs::{BoundingBox2D, Detection2D, Detection2DArray, Header, ObjectHypothesis, ObjectHypothesisWithPose, Point2D, Pose2D};
use roep_vision::detection::BBox;
use roep_vision::Detection;

/// Roep detections as a `Detection2DArray` stamped with `header`; a detection without a box gets a zero-size box.
pub fn to_msg(header: Header, dets: &[Detection]) -> Detection2DArray {
    let detections = dets
        .iter()
        .map(|d| {
            let bbox = d
                .bbox
                .map(|b| {
                    let (cx, cy) = b.center();
                    BoundingBox2D {
                        center: Pose2D { position: Point2D { x: cx as f64, y: cy as f64 }, theta: 0.0 },
                        size_x: b.width() as f64,
                        size_y: b.height() as f64,
                    }
                })
                .unwrap_or_default();
            Detection2D {
                header: header.clone(),
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis { class_id: d.label.clone(), score: d.score as f64 },
                    pose: Default::default(),
                }],
                bbox,
                id: String::new(),
            }
        })
        .collect();
    Detection2DArray { header, detections }
}

/// Back to roep detections: the best hypothesis of each detection. Detections without a
/// hypothesis or with a non-finite box are skipped (bad input is dropped, not trusted).
pub fn from_msg(msg: &Detection2DArray) -> Vec<Detection> {
    msg.detections
        .iter()
        .filter_map(|d| {
            let best = d.results.iter().max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))?;
            let b = d.bbox;
            let (cx, cy, w, h) = (b.center.position.x, b.center.position.y, b.size_x, b.size_y);
            if ![cx, cy, w, h].iter().all(|v| v.is_finite()) || w < 0.0 || h < 0.0 {
                return None;
            }
            let bbox = (w > 0.0 && h > 0.0)
                .then(|| BBox::from_corners((cx - w / 2.0) as f32, (cy - h / 2.0) as f32, (cx + w / 2.0) as f32, (cy + h / 2.0) as f32));
            Some(Detection { label: best.hypothesis.class_id.clone(), score: best.hypothesis.score as f32, bbox })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detections_survive_the_message_and_bad_ones_are_dropped() {
        let dets = vec![
            Detection { label: "mug".into(), score: 1.0, bbox: Some(BBox::from_corners(10.0, 20.0, 50.0, 80.0)) },
            Detection { label: "eraser".into(), score: 0.5, bbox: None },
        ];
        let mut msg = to_msg(Header::default(), &dets);
        assert_eq!(from_msg(&msg), dets);
        msg.detections[0].bbox.size_x = f64::NAN;
        msg.detections[1].results.clear();
        assert!(from_msg(&msg).is_empty());
    }
}
