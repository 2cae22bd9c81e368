//! How a simulated robot perceives: each object's visibility from ray casts or from the
//! renderer's instance masks, turned into detections by the ground-truth detector (optionally
//! corrupted on purpose), and the rendered view kept as a PNG when asked.

use std::path::PathBuf;

use roep_render::{Lease, PreparedScene, RendererPool};
use roep_sim::physics::SceneWorld;
use roep_sim::world::Camera;
use roep_sim::{Catalog, Scene};
use roep_vision::{Detection, GroundTruthDetector, RayCastPerception};

use crate::robot::RobotError;

/// Where per-object visibility comes from.
#[derive(Clone, Copy)]
pub enum ViewSource<'c> {
    /// Surface samples and ray casts (no rendering): fast, the thesis's simulator.
    RayCast,
    /// Rendered instance masks: visible pixels against the pixels the object covers alone.
    Rendered(&'c RendererPool<'c>),
}

/// A simulated robot's perception, shared by every robot an evaluation builds.
#[derive(Clone, Copy)]
pub struct Sensing<'c> {
    pub detector: GroundTruthDetector,
    pub source: ViewSource<'c>,
    /// Seeds the detector's corruption, mixed with the scene's fingerprint and the view's number.
    pub seed: u64,
}

impl Sensing<'static> {
    pub fn ray_cast(p: RayCastPerception) -> Self {
        Sensing { detector: p.detector, source: ViewSource::RayCast, seed: 0 }
    }
}

impl<'c> Sensing<'c> {
    pub fn rendered(detector: GroundTruthDetector, pool: &'c RendererPool<'c>) -> Self {
        Sensing { detector, source: ViewSource::Rendered(pool), seed: 0 }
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
}

/// One robot's perception state: its renderer (when rendering) and the views taken so far.
pub struct Eyes<'c> {
    catalog: &'c Catalog,
    sensing: Sensing<'c>,
    rendered: Option<(Lease<'c, 'c>, PreparedScene)>,
    scene_seed: u64,
    looks: u64,
    keep: Option<(PathBuf, String)>,
}

impl<'c> Eyes<'c> {
    pub fn new(catalog: &'c Catalog, scene: &Scene, sensing: Sensing<'c>) -> Result<Self, RobotError> {
        let rendered = match sensing.source {
            ViewSource::RayCast => None,
            ViewSource::Rendered(pool) => {
                let lease = pool.take().map_err(|e| RobotError::Perception(format!("no renderer: {e}")))?;
                let prepared = lease.prepare(scene).map_err(|e| RobotError::Perception(format!("uploading the scene: {e}")))?;
                Some((lease, prepared))
            }
        };
        Ok(Eyes { catalog, sensing, rendered, scene_seed: scene.fingerprint(), looks: 0, keep: None })
    }

    /// Saves every rendered view as `DIR/PREFIXNN.png` (NN counts the views from 00).
    pub fn keep_views(&mut self, dir: PathBuf, prefix: String) -> Result<(), RobotError> {
        if self.rendered.is_none() {
            return Err(RobotError::Perception("views can only be kept when rendering (ray-cast perception makes no image)".into()));
        }
        std::fs::create_dir_all(&dir).map_err(|e| RobotError::Perception(format!("creating {}: {e}", dir.display())))?;
        self.keep = Some((dir, prefix));
        Ok(())
    }

    /// Detections of `scene` from `camera`.
    pub fn look(&mut self, scene: &Scene, world: &SceneWorld, camera: &Camera) -> Result<Sight, RobotError> {
        let seed = self.sensing.seed ^ self.scene_seed ^ self.looks.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let k = self.looks;
        self.looks += 1;
        let mut image_path = None;
        let views = match self.rendered.as_mut() {
            None => world.views(camera),
            Some((renderer, prepared)) => {
                let full = self.keep.is_some();
                let (frame, alone) = renderer
                    .render_with_alone(prepared, camera, full)
                    .map_err(|e| RobotError::Perception(format!("rendering: {e}")))?;
                if let Some((dir, prefix)) = &self.keep {
                    let path = dir.join(format!("{prefix}{k:02}.png"));
                    let record = roep_render::provenance::ViewRecord::new(self.catalog, scene, camera);
                    roep_render::image::write_rgb_view(&path, frame.width, frame.height, &frame.rgb, &record)
                        .map_err(|e| RobotError::Perception(format!("saving the view: {e}")))?;
                    image_path = Some(path.display().to_string());
                }
                roep_render::views_from(&frame.mask, &alone, camera.model.width)
            }
        };
        let detections = self.sensing.detector.detect(self.catalog, scene, &views, &camera.model, seed);
        Ok(Sight { detections, image_path })
    }
}
