//! A new detector, as a user would add one: this file, and one line handing it to the robot's
//! perception. It is ground truth from ray casts that misses everything on the left half of
//! the picture.

use roep_sim::visibility::Thresholds;
use roep_vision::{Detected, Detector, DetectorSource, GroundTruthDetector, Needs, View, Visibility, VisionError};

#[derive(Clone, Copy)]
pub struct HalfBlind;

impl Detector for HalfBlind {
    fn needs(&self) -> Needs {
        Needs { image: false, visibility: Some(Visibility::RayCast) }
    }
    fn detect(&mut self, view: &View<'_>) -> Result<Detected, VisionError> {
        let truth = view.require_truth("half-blind")?;
        let mut detections =
            GroundTruthDetector::new(Thresholds::default()).detect(view.catalog, truth.scene, truth.views, view.camera, view.seed);
        detections.retain(|d| d.bbox.is_some_and(|b| b.center().0 >= view.camera.width as f32 / 2.0));
        Ok(Detected { detections, features: None })
    }
}

impl<'c> DetectorSource<'c> for HalfBlind {
    fn needs(&self) -> Needs {
        Detector::needs(self)
    }
    fn take(&self) -> Result<Box<dyn Detector + 'c>, VisionError> {
        Ok(Box::new(*self))
    }
}
