//! How a simulated robot perceives. Its detector (vision's one seam, [`roep_vision::Detector`])
//! reads each view the camera takes: the rendered image (roep's trained detector, OWL-ViT) or the
//! simulator's visibility (ground truth, from ray casts or rendered masks). A view is rendered
//! only when the detector reads it or the robot keeps its views as PNGs.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use roep_render::{Lease, PreparedScene, RendererPool};
use roep_sim::physics::SceneWorld;
use roep_sim::visibility::Thresholds;
use roep_sim::world::Camera;
use roep_sim::{Catalog, Scene};
use roep_vision::{Detected, Detector, DetectorSource, GroundTruth, GroundTruthDetector, Needs, RgbImage, Truth, View, Visibility};

use crate::robot::RobotError;

/// What simulated robots perceive with: a source of detectors and, when views are rendered,
/// a renderer pool. Shared by every robot an evaluation builds; cheap to clone.
#[derive(Clone)]
pub struct Perception<'c> {
    catalog: &'c Catalog,
    detectors: Arc<dyn DetectorSource<'c> + 'c>,
    renderers: Option<&'c RendererPool<'c>>,
    /// Seeds detector errors, mixed with the scene's fingerprint and the view's number.
    seed: u64,
    /// Whether each look hands back its rendered frame (for recordings).
    capture: bool,
}

impl<'c> Perception<'c> {
    /// Detectors from `detectors`; `renderers` is needed when they read rendered views, and lets
    /// robots keep their views as PNGs.
    pub fn new(
        catalog: &'c Catalog,
        detectors: Arc<dyn DetectorSource<'c> + 'c>,
        renderers: Option<&'c RendererPool<'c>>,
    ) -> Result<Self, RobotError> {
        if detectors.needs().rendering() && renderers.is_none() {
            return Err(RobotError::Perception("this detector reads rendered views, and no renderer was given".into()));
        }
        Ok(Perception { catalog, detectors, renderers, seed: 0, capture: false })
    }

    /// Ground truth from ray casts: no renderer, no model.
    pub fn ray_cast(catalog: &'c Catalog, detector: GroundTruthDetector) -> Self {
        Perception {
            catalog,
            detectors: Arc::new(GroundTruth { detector, visibility: Visibility::RayCast }),
            renderers: None,
            seed: 0,
            capture: false,
        }
    }

    /// Perfect ground truth from ray casts at `thresholds`.
    pub fn ray_cast_default(catalog: &'c Catalog, thresholds: Thresholds) -> Self {
        Self::ray_cast(catalog, GroundTruthDetector::new(thresholds))
    }

    /// Ground truth from the rendered instance masks.
    pub fn rendered_truth(catalog: &'c Catalog, detector: GroundTruthDetector, renderers: &'c RendererPool<'c>) -> Self {
        Perception {
            catalog,
            detectors: Arc::new(GroundTruth { detector, visibility: Visibility::Masks }),
            renderers: Some(renderers),
            seed: 0,
            capture: false,
        }
    }

    /// Seeds detector errors (0 unless set), so a run's perception replays from its seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Every look renders its view (when there is a renderer) and hands back the colour and
    /// depth as [`Look::frame`], whatever the detector reads: what a recording stores.
    pub fn capture(mut self, on: bool) -> Self {
        self.capture = on;
        self
    }

    /// Whether the robot is recorded ([`Perception::capture`]): driving robots then keep each
    /// move's ticks and scans too.
    pub fn recording(&self) -> bool {
        self.capture
    }

    /// Whether looks hand back their frames: capture is on and views can be rendered.
    pub fn captures(&self) -> bool {
        self.capture && self.renderers.is_some()
    }

    /// The catalog the detectors report labels from.
    pub fn catalog(&self) -> &'c Catalog {
        self.catalog
    }

    /// What the detectors read of each view (image, visibility).
    pub fn needs(&self) -> Needs {
        self.detectors.needs()
    }

    /// One robot's perception of `scene`: its own detector and, when needed, renderer.
    pub fn for_scene(&self, scene: &Scene) -> Result<ScenePerception<'c>, RobotError> {
        let detector = self.detectors.take().map_err(|e| RobotError::Perception(format!("loading the detector: {e}")))?;
        let renderer = match self.renderers {
            Some(pool) if detector.needs().rendering() || self.capture => Some(prepare(pool, scene)?),
            _ => None,
        };
        Ok(ScenePerception {
            catalog: self.catalog,
            detector,
            renderers: self.renderers,
            renderer,
            seed: self.seed,
            scene_seed: scene.fingerprint(),
            looks: 0,
            keep: None,
            capture: self.captures(),
            seen: HashMap::new(),
        })
    }
}

fn prepare<'c>(pool: &'c RendererPool<'c>, scene: &Scene) -> Result<(Lease<'c, 'c>, PreparedScene), RobotError> {
    let lease = pool.take().map_err(|e| RobotError::Perception(format!("no renderer: {e}")))?;
    let prepared = lease.prepare(scene).map_err(|e| RobotError::Perception(format!("uploading the scene: {e}")))?;
    Ok((lease, prepared))
}

/// What one look returned.
pub struct Look {
    /// The detector's detections of the view.
    pub detections: Vec<roep_vision::Detection>,
    /// Where the view was saved as a PNG, when views are kept.
    pub image_path: Option<String>,
    /// The detector's features of the view (roep's trained detector only).
    pub features: Option<Vec<f32>>,
    /// The rendered view, when perception captures frames.
    pub frame: Option<std::sync::Arc<crate::robot::CameraFrame>>,
}

/// One robot's perception of its scene: its detector, its renderer when views are rendered,
/// and the views seen so far.
pub struct ScenePerception<'c> {
    catalog: &'c Catalog,
    detector: Box<dyn Detector + 'c>,
    renderers: Option<&'c RendererPool<'c>>,
    renderer: Option<(Lease<'c, 'c>, PreparedScene)>,
    seed: u64,
    scene_seed: u64,
    looks: u64,
    keep: Option<(PathBuf, String)>,
    capture: bool,
    /// Detections of views seen before, by camera pose (image detectors are deterministic).
    seen: HashMap<[u32; 12], Detected>,
}

impl<'c> ScenePerception<'c> {
    /// Saves every view as `DIR/PREFIXNN.png` (NN counts the views from 00).
    pub fn keep_views(&mut self, scene: &Scene, dir: PathBuf, prefix: String) -> Result<(), RobotError> {
        let Some(pool) = self.renderers else {
            return Err(RobotError::Perception("views can only be kept when rendering (ray-cast perception makes no image)".into()));
        };
        if self.renderer.is_none() {
            self.renderer = Some(prepare(pool, scene)?);
        }
        std::fs::create_dir_all(&dir).map_err(|e| RobotError::Perception(format!("creating {}: {e}", dir.display())))?;
        self.keep = Some((dir, prefix));
        Ok(())
    }

    /// Detections of `scene` from `camera`.
    pub fn look(&mut self, scene: &Scene, world: &SceneWorld, camera: &Camera) -> Result<Look, RobotError> {
        let seed = self.seed ^ self.scene_seed ^ self.looks.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let k = self.looks;
        self.looks += 1;
        let keep = self.keep.as_ref().map(|(dir, prefix)| dir.join(format!("{prefix}{k:02}.png")));
        let needs = self.detector.needs();
        let key = camera_key(camera);
        let render = keep.is_some() || self.capture;
        // A view seen before (the robot came back to a pose) gives the same detections from an
        // image model; it is only rendered again when views are kept or captured.
        if needs.image && !render {
            if let Some(d) = self.seen.get(&key) {
                return Ok(Look { detections: d.detections.clone(), image_path: None, features: d.features.clone(), frame: None });
            }
        }
        let masks = needs.visibility == Some(Visibility::Masks);
        let (frame, alone) = match &mut self.renderer {
            Some((renderer, prepared)) if needs.rendering() || render => {
                let rendered = if masks && self.capture {
                    renderer.render_all_with_alone(prepared, camera).map(|(f, a)| (f, Some(a)))
                } else if masks {
                    renderer.render_with_alone(prepared, camera, needs.image || render).map(|(f, a)| (f, Some(a)))
                } else {
                    renderer.render(prepared, camera).map(|f| (f, None))
                };
                let (f, a) = rendered.map_err(|e| RobotError::Perception(format!("rendering: {e}")))?;
                (Some(f), a)
            }
            _ => (None, None),
        };
        let image_path = match (&keep, &frame) {
            (Some(path), Some(frame)) => {
                let record = roep_render::provenance::ViewRecord::new(self.catalog, scene, camera);
                roep_render::image::write_rgb_view(path, frame.width, frame.height, &frame.rgb, &record)
                    .map_err(|e| RobotError::Perception(format!("saving the view: {e}")))?;
                Some(path.display().to_string())
            }
            _ => None,
        };
        let views = match (needs.visibility, &frame, &alone) {
            (Some(Visibility::RayCast), _, _) => Some(world.views(camera)),
            (Some(Visibility::Masks), Some(f), Some(a)) => Some(roep_render::views_from(&f.mask, a, camera.model.width)),
            _ => None,
        };
        let mut frame = frame;
        // Depth is read by nobody else, and colour only by an image detector: move, not copy.
        let captured = match (&mut frame, self.capture) {
            (Some(f), true) => Some(std::sync::Arc::new(crate::robot::CameraFrame {
                width: f.width,
                height: f.height,
                rgb: if needs.image { f.rgb.clone() } else { std::mem::take(&mut f.rgb) },
                depth: std::mem::take(&mut f.depth),
                focal_px: camera.model.focal_px(),
            })),
            _ => None,
        };
        let image = match frame {
            Some(f) if needs.image => Some(RgbImage::new(f.width, f.height, f.rgb).map_err(|e| RobotError::Perception(e.to_string()))?),
            _ => None,
        };
        let view = View {
            catalog: self.catalog,
            camera: &camera.model,
            image: image.as_ref(),
            truth: views.as_deref().map(|v| Truth { scene, views: v }),
            seed,
        };
        let detected = self.detector.detect(&view).map_err(|e| RobotError::Perception(format!("detecting: {e}")))?;
        if needs.image {
            self.seen.insert(key, detected.clone());
        }
        Ok(Look { detections: detected.detections, image_path, features: detected.features, frame: captured })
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
