//! How a simulated robot perceives. Ground truth: each object's visibility from ray casts or
//! from the renderer's instance masks, turned into detections by the ground-truth detector
//! (optionally corrupted on purpose). Trained: roep's own detector on the rendered view, the
//! default pipeline. Either way the rendered view can be kept as a PNG.

use std::collections::HashMap;
use std::path::PathBuf;

use roep_render::{Lease, PreparedScene, RendererPool};
use roep_sim::physics::SceneWorld;
use roep_sim::world::Camera;
use roep_sim::{Catalog, Scene};
use roep_vision::trained::DetectorLease;
use roep_vision::{Detection, DetectorPool, GroundTruthDetector, RayCastPerception, RgbImage};

use crate::robot::RobotError;

/// Where ground truth's per-object visibility comes from.
#[derive(Clone, Copy)]
pub enum ViewSource<'c> {
    /// Surface samples and ray casts (no rendering): fast, the thesis's simulator.
    RayCast,
    /// Rendered instance masks: visible pixels against the pixels the object covers alone.
    Rendered(&'c RendererPool<'c>),
}

/// What turns a view into detections.
#[derive(Clone, Copy)]
pub enum Perceiver<'c> {
    /// The simulator's ground truth, read from `source`.
    GroundTruth { detector: GroundTruthDetector, source: ViewSource<'c> },
    /// roep's trained detector on rendered RGB views.
    Trained { renderers: &'c RendererPool<'c>, detectors: &'c DetectorPool<'c> },
}

/// A simulated robot's perception, shared by every robot an evaluation builds.
#[derive(Clone, Copy)]
pub struct Sensing<'c> {
    pub perceiver: Perceiver<'c>,
    /// Seeds ground truth's corruption, mixed with the scene's fingerprint and the view's number.
    pub seed: u64,
}

impl<'c> Sensing<'c> {
    pub fn ray_cast(p: RayCastPerception) -> Self {
        Sensing { perceiver: Perceiver::GroundTruth { detector: p.detector, source: ViewSource::RayCast }, seed: 0 }
    }
    /// Ground truth from `source`.
    pub fn ground_truth(detector: GroundTruthDetector, source: ViewSource<'c>) -> Self {
        Sensing { perceiver: Perceiver::GroundTruth { detector, source }, seed: 0 }
    }
    /// Ground truth from rendered masks.
    pub fn rendered(detector: GroundTruthDetector, pool: &'c RendererPool<'c>) -> Self {
        Self::ground_truth(detector, ViewSource::Rendered(pool))
    }
    /// The trained detector on rendered views.
    pub fn trained(renderers: &'c RendererPool<'c>, detectors: &'c DetectorPool<'c>) -> Self {
        Sensing { perceiver: Perceiver::Trained { renderers, detectors }, seed: 0 }
    }
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
}

/// What one look returned.
pub struct Sight {
    pub detections: Vec<Detection>,
    pub image_path: Option<String>,
    /// The trained detector's pooled features (trained perception only).
    pub features: Option<Vec<f32>>,
}

/// A robot's own devices: nothing (ray casts), a renderer, or a renderer and a detector.
enum Devices<'c> {
    RayCast(GroundTruthDetector),
    Renderer(GroundTruthDetector, Lease<'c, 'c>, PreparedScene),
    Detector { renderer: Lease<'c, 'c>, prepared: PreparedScene, detector: DetectorLease<'c, 'c>, seen: HashMap<[u32; 12], (Vec<Detection>, Vec<f32>)> },
}

/// One robot's perception state: its renderer (when rendering) and the views taken so far.
pub struct Eyes<'c> {
    catalog: &'c Catalog,
    seed: u64,
    devices: Devices<'c>,
    scene_seed: u64,
    looks: u64,
    keep: Option<(PathBuf, String)>,
}

impl<'c> Eyes<'c> {
    pub fn new(catalog: &'c Catalog, scene: &Scene, sensing: Sensing<'c>) -> Result<Self, RobotError> {
        let renderer = |pool: &'c RendererPool<'c>| -> Result<(Lease<'c, 'c>, PreparedScene), RobotError> {
            let lease = pool.take().map_err(|e| RobotError::Perception(format!("no renderer: {e}")))?;
            let prepared = lease.prepare(scene).map_err(|e| RobotError::Perception(format!("uploading the scene: {e}")))?;
            Ok((lease, prepared))
        };
        let devices = match sensing.perceiver {
            Perceiver::GroundTruth { detector, source: ViewSource::RayCast } => Devices::RayCast(detector),
            Perceiver::GroundTruth { detector, source: ViewSource::Rendered(pool) } => {
                let (lease, prepared) = renderer(pool)?;
                Devices::Renderer(detector, lease, prepared)
            }
            Perceiver::Trained { renderers, detectors } => {
                let (lease, prepared) = renderer(renderers)?;
                let detector = detectors.take().map_err(|e| RobotError::Perception(format!("loading the detector: {e}")))?;
                Devices::Detector { renderer: lease, prepared, detector, seen: HashMap::new() }
            }
        };
        Ok(Eyes { catalog, seed: sensing.seed, devices, scene_seed: scene.fingerprint(), looks: 0, keep: None })
    }

    /// Saves every rendered view as `DIR/PREFIXNN.png` (NN counts the views from 00).
    pub fn keep_views(&mut self, dir: PathBuf, prefix: String) -> Result<(), RobotError> {
        if matches!(self.devices, Devices::RayCast(_)) {
            return Err(RobotError::Perception("views can only be kept when rendering (ray-cast perception makes no image)".into()));
        }
        std::fs::create_dir_all(&dir).map_err(|e| RobotError::Perception(format!("creating {}: {e}", dir.display())))?;
        self.keep = Some((dir, prefix));
        Ok(())
    }

    /// Detections of `scene` from `camera`.
    pub fn look(&mut self, scene: &Scene, world: &SceneWorld, camera: &Camera) -> Result<Sight, RobotError> {
        let seed = self.seed ^ self.scene_seed ^ self.looks.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let k = self.looks;
        self.looks += 1;
        let keep = self.keep.as_ref().map(|(dir, prefix)| dir.join(format!("{prefix}{k:02}.png")));
        let catalog = self.catalog;
        let save = |path: &PathBuf, frame: &roep_render::Frame| -> Result<Option<String>, RobotError> {
            let record = roep_render::provenance::ViewRecord::new(catalog, scene, camera);
            roep_render::image::write_rgb_view(path, frame.width, frame.height, &frame.rgb, &record)
                .map_err(|e| RobotError::Perception(format!("saving the view: {e}")))?;
            Ok(Some(path.display().to_string()))
        };
        match &mut self.devices {
            Devices::RayCast(detector) => {
                let views = world.views(camera);
                Ok(Sight { detections: detector.detect(catalog, scene, &views, &camera.model, seed), image_path: None, features: None })
            }
            Devices::Renderer(detector, renderer, prepared) => {
                let (frame, alone) = renderer
                    .render_with_alone(prepared, camera, keep.is_some())
                    .map_err(|e| RobotError::Perception(format!("rendering: {e}")))?;
                let image_path = match &keep {
                    Some(path) => save(path, &frame)?,
                    None => None,
                };
                let views = roep_render::views_from(&frame.mask, &alone, camera.model.width);
                Ok(Sight { detections: detector.detect(catalog, scene, &views, &camera.model, seed), image_path, features: None })
            }
            Devices::Detector { renderer, prepared, detector, seen } => {
                // A view seen before (the robot came back to a pose) gives the same detections;
                // it is only rendered again when views are kept.
                let key = camera_key(camera);
                if keep.is_none() {
                    if let Some((d, f)) = seen.get(&key) {
                        return Ok(Sight { detections: d.clone(), image_path: None, features: Some(f.clone()) });
                    }
                }
                let frame = renderer.render(prepared, camera).map_err(|e| RobotError::Perception(format!("rendering: {e}")))?;
                let image_path = match &keep {
                    Some(path) => save(path, &frame)?,
                    None => None,
                };
                let image = RgbImage::new(frame.width, frame.height, frame.rgb).map_err(|e| RobotError::Perception(e.to_string()))?;
                let (detections, features) = detector.detect_with_features(&image).map_err(|e| RobotError::Perception(format!("detecting: {e}")))?;
                seen.insert(key, (detections.clone(), features.clone()));
                Ok(Sight { detections, image_path, features: Some(features) })
            }
        }
    }
}

/// A camera's exact pose as bits, for recognising a view seen before.
fn camera_key(c: &Camera) -> [u32; 12] {
    let mut k = [0u32; 12];
    for (i, v) in c.eye.iter().chain(&c.forward).chain(&c.right).chain(&c.up).enumerate() {
        k[i] = v.to_bits();
    }
    k
}
