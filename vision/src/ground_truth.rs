//! Ground-truth perception: detections read off the simulator instead of an image model.
//!
//! An object is detected when its visible fraction from the camera reaches the visible
//! threshold. The fraction comes from ray casts ([`RayCastPerception`]) or from the renderer's
//! instance masks (visible pixels against the pixels the object covers alone); either way the
//! views go through [`GroundTruthDetector`], which can also corrupt them on purpose (missed
//! objects, confused labels, false positives) to measure how a policy copes with a worse detector.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use roep_sim::physics::SceneWorld;
use roep_sim::visibility::{ObjectView, Thresholds};
use roep_sim::world::{Camera, CameraModel};
use roep_sim::{Catalog, Scene};

use crate::detection::{BBox, Detection};
use crate::detector::{Detected, Detector, DetectorSource, Needs, View, Visibility};
use crate::error::VisionError;

/// Rates of deliberate detector errors. All zero is a perfect detector.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Corruption {
    /// Probability that a visible object is not reported.
    pub miss: f64,
    /// Probability that a reported object carries another catalog object's label.
    pub confusion: f64,
    /// Probability that a view gains one object that is not there.
    pub false_positive: f64,
}

/// A corruption rate outside [0, 1], as [`Corruption::new`] rejects it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} rate {value} is not a probability: expected a number in [0, 1]")]
pub struct RateError {
    /// Which rate is wrong: "miss", "confusion" or "false-positive".
    pub name: &'static str,
    /// The rate as given.
    pub value: f64,
}

impl Corruption {
    /// Corruption at the given rates; fails naming the first rate that is not in [0, 1].
    pub fn new(miss: f64, confusion: f64, false_positive: f64) -> Result<Self, RateError> {
        for (name, value) in [("miss", miss), ("confusion", confusion), ("false-positive", false_positive)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(RateError { name, value });
            }
        }
        Ok(Corruption { miss, confusion, false_positive })
    }

    /// Whether every rate is zero, i.e. the detector is perfect.
    pub fn is_none(&self) -> bool {
        self.miss == 0.0 && self.confusion == 0.0 && self.false_positive == 0.0
    }
}

/// Detections from per-object views, optionally corrupted with a seeded generator.
#[derive(Debug, Clone, Copy, Default)]
pub struct GroundTruthDetector {
    /// Visible-fraction thresholds; an object is reported when at least `thresholds.visible` of it is seen.
    pub thresholds: Thresholds,
    /// Rates of the deliberate errors applied to the detections.
    pub corruption: Corruption,
}

impl GroundTruthDetector {
    /// A perfect detector (no corruption) with the given visibility thresholds.
    pub fn new(thresholds: Thresholds) -> Self {
        GroundTruthDetector { thresholds, corruption: Corruption::default() }
    }

    /// The same detector, with deliberate errors at the rates of `corruption`.
    pub fn with_corruption(mut self, corruption: Corruption) -> Self {
        self.corruption = corruption;
        self
    }

    /// Detections of `scene` given each object's view (`views[i]` belongs to
    /// `scene.objects[i]`), left to right. `seed` picks the corruption; the same seed gives the
    /// same errors, and a perfect detector ignores it.
    pub fn detect(&self, catalog: &Catalog, scene: &Scene, views: &[ObjectView], camera: &CameraModel, seed: u64) -> Vec<Detection> {
        let mut out: Vec<Detection> = views
            .iter()
            .zip(&scene.objects)
            .filter(|(v, _)| v.fraction >= self.thresholds.visible)
            .map(|(v, o)| Detection {
                label: catalog.get(o.id).name.clone(),
                score: 1.0,
                bbox: v.bbox.map(|[x0, y0, x1, y1]| BBox { x0, y0, x1, y1 }),
            })
            .collect();
        if !self.corruption.is_none() {
            self.corrupt(catalog, &mut out, camera, seed);
        }
        sort_left_to_right(&mut out);
        out
    }

    fn corrupt(&self, catalog: &Catalog, dets: &mut Vec<Detection>, camera: &CameraModel, seed: u64) {
        let c = self.corruption;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = catalog.len();
        let other = |rng: &mut ChaCha8Rng, not: Option<&str>| loop {
            let spec = &catalog.objects()[rng.gen_range(0..n)];
            if Some(spec.name.as_str()) != not || n == 1 {
                return spec.name.clone();
            }
        };
        // Draw every decision even when its rate is 0, so that raising one rate does not
        // reshuffle the others' errors.
        dets.retain(|_| rng.gen::<f64>() >= c.miss);
        for d in dets.iter_mut() {
            let confuse = rng.gen::<f64>() < c.confusion;
            let label = other(&mut rng, Some(&d.label));
            if confuse {
                d.label = label;
                d.score = 0.5;
            }
        }
        let add = rng.gen::<f64>() < c.false_positive;
        let label = other(&mut rng, None);
        let (w, h) = (camera.width as f32, camera.height as f32);
        let (cx, cy, s) = (rng.gen_range(0.2..0.8) * w, rng.gen_range(0.4..0.7) * h, rng.gen_range(0.04..0.15) * w);
        if add && !dets.iter().any(|d| d.label == label) {
            dets.push(Detection { label, score: 0.5, bbox: Some(BBox::from_corners(cx - s, cy - s, cx + s, cy + s)) });
        }
    }
}

/// Ground truth as the robot's detector: the simulator's visibility, from `visibility`.
#[derive(Debug, Clone, Copy)]
pub struct GroundTruth {
    /// Turns the per-object views into detections, corrupting them if asked.
    pub detector: GroundTruthDetector,
    /// Whether visibility comes from ray casts or from rendered instance masks.
    pub visibility: Visibility,
}

impl GroundTruth {
    /// Perfect ground truth from ray casts.
    pub fn ray_cast(thresholds: Thresholds) -> Self {
        GroundTruth { detector: GroundTruthDetector::new(thresholds), visibility: Visibility::RayCast }
    }
}

impl Detector for GroundTruth {
    fn needs(&self) -> Needs {
        Needs { image: false, visibility: Some(self.visibility) }
    }
    fn detect(&mut self, view: &View<'_>) -> Result<Detected, VisionError> {
        let truth = view.require_truth("gt")?;
        Ok(Detected { detections: self.detector.detect(view.catalog, truth.scene, truth.views, view.camera, view.seed), features: None })
    }
}

/// Ground truth needs no model: each thread gets a copy.
impl<'c> DetectorSource<'c> for GroundTruth {
    fn needs(&self) -> Needs {
        Detector::needs(self)
    }
    fn take(&self) -> Result<Box<dyn Detector + 'c>, VisionError> {
        Ok(Box::new(*self))
    }
}

/// Perfect perception from ray-cast visibility.
#[derive(Debug, Clone, Copy, Default)]
pub struct RayCastPerception {
    /// Turns the ray-cast views into detections, corrupting them if asked.
    pub detector: GroundTruthDetector,
}

impl RayCastPerception {
    /// Perfect ray-cast perception with the given visibility thresholds.
    pub fn new(thresholds: Thresholds) -> Self {
        RayCastPerception { detector: GroundTruthDetector::new(thresholds) }
    }

    /// The same perception, with deliberate errors at the rates of `corruption`.
    pub fn with_corruption(mut self, corruption: Corruption) -> Self {
        self.detector.corruption = corruption;
        self
    }

    /// Objects of `scene` visible from `camera`, left to right.
    pub fn detect(&self, catalog: &Catalog, scene: &Scene, world: &SceneWorld, camera: &Camera) -> Vec<Detection> {
        self.detect_seeded(catalog, scene, world, camera, 0)
    }

    /// As [`Self::detect`], with the corruption drawn from `seed`.
    pub fn detect_seeded(&self, catalog: &Catalog, scene: &Scene, world: &SceneWorld, camera: &Camera, seed: u64) -> Vec<Detection> {
        self.detector.detect(catalog, scene, &world.views(camera), &camera.model, seed)
    }
}

/// Orders detections by box centre, then label: a stable reading order for descriptions.
pub fn sort_left_to_right(dets: &mut [Detection]) {
    let key = |d: &Detection| d.bbox.map(|b| b.center().0).unwrap_or(f32::MAX);
    dets.sort_by(|a, b| key(a).total_cmp(&key(b)).then_with(|| a.label.cmp(&b.label)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::scene::PlacedObject;
    use roep_sim::world::{CameraModel, PoseIndex};

    #[test]
    fn sees_what_is_visible_and_not_what_is_hidden() {
        let c = Catalog::embedded();
        let id = |n: &str| c.by_name(n).unwrap().id;
        let scene = Scene {
            objects: vec![
                PlacedObject { id: id("cracker_box"), x: 0.0, y: 0.0, yaw: 0.0 },
                PlacedObject { id: id("eraser"), x: 0.0, y: 0.08, yaw: 0.0 },
                PlacedObject { id: id("mug"), x: -0.25, y: 0.0, yaw: 0.0 },
            ],
        };
        let w = SceneWorld::new(c, &scene);
        let p = RayCastPerception::default();
        let front = p.detect(c, &scene, &w, &Camera::of_pose(PoseIndex::START, CameraModel::default()));
        let labels: Vec<_> = front.iter().map(|d| d.label.as_str()).collect();
        assert_eq!(labels, ["mug", "cracker_box"]);
        let back = p.detect(c, &scene, &w, &Camera::of_pose(PoseIndex::new(6), CameraModel::default()));
        assert!(back.iter().any(|d| d.label == "eraser"));
        // From the back the mug is on the right of the picture.
        assert_eq!(back.last().unwrap().label, "mug");
    }

    fn views(fractions: &[f32]) -> Vec<ObjectView> {
        fractions
            .iter()
            .enumerate()
            .map(|(i, &f)| ObjectView {
                seen: (f * 100.0) as u32,
                unoccluded: 100,
                fraction: f,
                bbox: Some([10.0 + 40.0 * i as f32, 100.0, 40.0 + 40.0 * i as f32, 140.0]),
            })
            .collect()
    }

    fn three() -> Scene {
        let c = Catalog::embedded();
        let id = |n: &str| c.by_name(n).unwrap().id;
        Scene { objects: ["mug", "laptop", "eraser"].iter().map(|n| PlacedObject { id: id(n), x: 0.0, y: 0.0, yaw: 0.0 }).collect() }
    }

    #[test]
    fn the_visible_threshold_decides_what_is_reported() {
        let c = Catalog::embedded();
        let d = GroundTruthDetector::default().detect(c, &three(), &views(&[0.9, 0.5, 0.49]), &CameraModel::default(), 0);
        let labels: Vec<_> = d.iter().map(|d| d.label.as_str()).collect();
        assert_eq!(labels, ["mug", "laptop"]);
    }

    #[test]
    fn corruption_is_seeded_and_its_rates_show_up() {
        let c = Catalog::embedded();
        let det = GroundTruthDetector::default().with_corruption(Corruption::new(0.2, 0.1, 0.3).unwrap());
        let (scene, v, cam) = (three(), views(&[1.0, 1.0, 1.0]), CameraModel::default());
        assert_eq!(det.detect(c, &scene, &v, &cam, 7), det.detect(c, &scene, &v, &cam, 7));
        let (mut kept, mut confused, n) = (0usize, 0usize, 4000u64);
        for seed in 0..n {
            let d = det.detect(c, &scene, &v, &cam, seed);
            let real = d.iter().filter(|d| ["mug", "laptop", "eraser"].contains(&d.label.as_str()) && d.score == 1.0).count();
            kept += real;
            confused += d.iter().filter(|d| d.score < 1.0).count();
            assert!(d.len() <= 4);
        }
        let kept = kept as f64 / (3 * n) as f64;
        // Kept unconfused: (1 - miss) * (1 - confusion) = 0.72.
        assert!((kept - 0.72).abs() < 0.02, "{kept}");
        // Confused: 3 * 0.8 * 0.1; false positives: 0.3 times the 24 in 27 labels not on the table.
        let odd = confused as f64 / n as f64;
        assert!((odd - (0.24 + 0.3 * 24.0 / 27.0)).abs() < 0.04, "{odd}");
    }

    #[test]
    fn rates_outside_zero_one_are_rejected() {
        assert_eq!(Corruption::new(0.0, 1.5, 0.0).unwrap_err().name, "confusion");
        assert!(Corruption::new(-0.1, 0.0, 0.0).is_err());
        assert!(Corruption::new(0.0, 0.0, 0.0).unwrap().is_none());
    }
}
