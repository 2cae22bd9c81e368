//! Which detector perceives, as a user names it (`--detector roep|gt|owl|DIR`, the same on every
//! command), and the pool that hands one to each worker thread.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use roep_sim::visibility::Thresholds;
use roep_sim::Catalog;
use serde::{Deserialize, Serialize};

use crate::detector::{Detected, Detector, DetectorSource, Needs, Query, View, Visibility};
use crate::error::VisionError;
use crate::ground_truth::{Corruption, GroundTruth, GroundTruthDetector};
use crate::owl::{OwlCatalogDetector, OwlConfig, OwlDetector};
use crate::runtime::RuntimeOptions;
use crate::trained::TrainedDetector;

/// Where an OWL-ViT export is looked for when `--detector owl` names no directory.
pub const OWL_DEFAULT_DIR: &str = "models/owlvit-base-patch32";

/// A detector and its settings. Each variant is one detector file of this crate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DetectorSpec {
    /// roep's own detector as shipped (`vision/models/roep-det`, or `$ROEP_DETECTOR`).
    Roep,
    /// A trained roep detector's directory (`model.onnx` + `config.json`).
    Model {
        /// The directory holding `model.onnx` and `config.json`.
        dir: PathBuf,
    },
    /// An OWL-ViT ONNX export (open vocabulary): its directory or its model file.
    Owl {
        /// An export directory (`model.onnx`, or `text_model.onnx` + `image_model.onnx`) or one `.onnx` file.
        path: PathBuf,
    },
    /// The simulator's ground truth, optionally with deliberate errors.
    GroundTruth {
        /// Whether per-object visibility comes from ray casts or rendered instance masks.
        visibility: Visibility,
        /// Rates of the deliberate errors; all zero for perfect perception.
        corruption: Corruption,
    },
}

impl std::str::FromStr for DetectorSpec {
    type Err = VisionError;
    /// `roep`, `gt` (ray-cast visibility; see [`DetectorSpec::with_visibility`]), `owl`, or a
    /// path: a roep detector's directory, or an OWL-ViT export directory or `.onnx` file.
    fn from_str(s: &str) -> Result<Self, VisionError> {
        let s = s.trim();
        Ok(match s {
            "roep" => DetectorSpec::Roep,
            "gt" => DetectorSpec::GroundTruth { visibility: Visibility::RayCast, corruption: Corruption::default() },
            "owl" => DetectorSpec::Owl { path: PathBuf::from(OWL_DEFAULT_DIR) },
            path => {
                let p = PathBuf::from(path);
                let config = p.join("config.json");
                let roep = std::fs::read_to_string(&config).is_ok_and(|t| t.contains("roep-centernet"));
                if p.is_dir() && roep {
                    DetectorSpec::Model { dir: p }
                } else if p.is_dir() && (p.join("model.onnx").is_file() || p.join("image_model.onnx").is_file()) || p.is_file() {
                    DetectorSpec::Owl { path: p }
                } else {
                    return Err(VisionError::UnknownDetector { given: path.into() });
                }
            }
        })
    }
}

impl DetectorSpec {
    /// Ground truth reading visibility from `visibility` (other detectors are unchanged).
    pub fn with_visibility(mut self, visibility: Visibility) -> Self {
        if let DetectorSpec::GroundTruth { visibility: v, .. } = &mut self {
            *v = visibility;
        }
        self
    }

    /// Ground truth with deliberate errors (other detectors are unchanged).
    pub fn with_corruption(mut self, corruption: Corruption) -> Self {
        if let DetectorSpec::GroundTruth { corruption: c, .. } = &mut self {
            *c = corruption;
        }
        self
    }

    /// Whether this is the simulator's ground truth rather than an image model.
    pub fn is_ground_truth(&self) -> bool {
        matches!(self, DetectorSpec::GroundTruth { .. })
    }

    /// The model directory of a trained roep detector (`roep` or a directory), `None` for the
    /// others.
    pub fn trained_dir(&self) -> Result<Option<PathBuf>, VisionError> {
        match self {
            DetectorSpec::Roep => TrainedDetector::locate().map(Some),
            DetectorSpec::Model { dir } => Ok(Some(dir.clone())),
            _ => Ok(None),
        }
    }

    /// The model directory of a trained roep detector, or an error saying that `what` needs one.
    pub fn require_trained(&self, what: &str) -> Result<PathBuf, VisionError> {
        self.trained_dir()?.ok_or_else(|| VisionError::NeedsTrained { what: what.into(), given: self.describe() })
    }

    /// The `--detector` value that names this spec: `roep`, `gt`, `owl` or the path.
    pub fn name(&self) -> String {
        match self {
            DetectorSpec::Roep => "roep".into(),
            DetectorSpec::Model { dir } => dir.display().to_string(),
            DetectorSpec::Owl { path } if path.as_path() == std::path::Path::new(OWL_DEFAULT_DIR) => "owl".into(),
            DetectorSpec::Owl { path } => path.display().to_string(),
            DetectorSpec::GroundTruth { .. } => "gt".into(),
        }
    }

    /// For report headers, e.g. "trained detector (vision/models/roep-det) on rendered views".
    pub fn describe(&self) -> String {
        match self {
            DetectorSpec::Roep => match TrainedDetector::locate() {
                Ok(dir) => format!("trained detector ({}) on rendered views", dir.display()),
                Err(_) => "trained detector (roep) on rendered views".into(),
            },
            DetectorSpec::Model { dir } => format!("trained detector ({}) on rendered views", dir.display()),
            DetectorSpec::Owl { path } => format!("OWL-ViT ({}) on rendered views", path.display()),
            DetectorSpec::GroundTruth { visibility, corruption } => {
                let src = match visibility {
                    Visibility::RayCast => "ground truth (ray casts)",
                    Visibility::Masks => "ground truth (rendered masks)",
                };
                if corruption.is_none() {
                    src.into()
                } else {
                    format!(
                        "{src} (miss {}, confusion {}, false positive {})",
                        corruption.miss, corruption.confusion, corruption.false_positive
                    )
                }
            }
        }
    }

    /// One detector for one thread.
    pub fn build<'c>(
        &self,
        catalog: &'c Catalog,
        options: RuntimeOptions,
        thresholds: Thresholds,
    ) -> Result<Box<dyn Detector + 'c>, VisionError> {
        Ok(match self {
            DetectorSpec::Roep => Box::new(TrainedDetector::shipped(catalog, options)?),
            DetectorSpec::Model { dir } => Box::new(TrainedDetector::load(dir, catalog, options)?),
            DetectorSpec::Owl { path } => {
                let mut config = if path.is_dir() { OwlConfig::from_dir(path) } else { OwlConfig::new(path.clone()) };
                config.runtime = options;
                Box::new(OwlCatalogDetector { detector: OwlDetector::new(config)?, queries: Query::catalog(catalog) })
            }
            DetectorSpec::GroundTruth { visibility, corruption } => Box::new(GroundTruth {
                detector: GroundTruthDetector::new(thresholds).with_corruption(*corruption),
                visibility: *visibility,
            }),
        })
    }
}

/// Detectors of one spec for worker threads: each thread borrows one for a whole episode and
/// gives it back when done (dropping the borrowed box returns it).
pub struct DetectorPool<'c> {
    spec: DetectorSpec,
    catalog: &'c Catalog,
    options: RuntimeOptions,
    thresholds: Thresholds,
    needs: Needs,
    feature_shape: Option<[usize; 3]>,
    free: Arc<Mutex<Vec<Box<dyn Detector + 'c>>>>,
}

impl<'c> DetectorPool<'c> {
    /// Builds the first detector at once, so that a bad model is reported here.
    pub fn new(spec: DetectorSpec, catalog: &'c Catalog, options: RuntimeOptions, thresholds: Thresholds) -> Result<Self, VisionError> {
        let first = spec.build(catalog, options, thresholds)?;
        let (needs, feature_shape) = (first.needs(), first.feature_shape());
        Ok(DetectorPool { spec, catalog, options, thresholds, needs, feature_shape, free: Arc::new(Mutex::new(vec![first])) })
    }

    /// The spec every detector in the pool is built from.
    pub fn spec(&self) -> &DetectorSpec {
        &self.spec
    }

    /// The layout of the detectors' features, when they have a fixed one.
    pub fn feature_shape(&self) -> Option<[usize; 3]> {
        self.feature_shape
    }

    /// The model directory, for trained detectors.
    pub fn dir(&self) -> Option<PathBuf> {
        self.spec.trained_dir().ok().flatten()
    }
}

/// A pool of detectors that live for `'c` serves any shorter `'s` too.
impl<'s, 'c: 's> DetectorSource<'s> for DetectorPool<'c> {
    fn needs(&self) -> Needs {
        self.needs
    }

    fn take(&self) -> Result<Box<dyn Detector + 's>, VisionError> {
        let free = self.free.lock().unwrap_or_else(|p| p.into_inner()).pop();
        let detector = match free {
            Some(d) => d,
            None => self.spec.build(self.catalog, self.options, self.thresholds)?,
        };
        Ok(Box::new(Lease { detector: Some(detector), home: Arc::clone(&self.free) }))
    }
}

/// A pooled detector; it goes back to its pool on drop.
struct Lease<'c> {
    detector: Option<Box<dyn Detector + 'c>>,
    home: Arc<Mutex<Vec<Box<dyn Detector + 'c>>>>,
}

impl Detector for Lease<'_> {
    fn needs(&self) -> Needs {
        self.detector.as_ref().map_or(Needs { image: false, visibility: None }, |d| d.needs())
    }
    fn detect(&mut self, view: &View<'_>) -> Result<Detected, VisionError> {
        self.detector.as_mut().expect("present until drop").detect(view)
    }
    fn feature_shape(&self) -> Option<[usize; 3]> {
        self.detector.as_ref().and_then(|d| d.feature_shape())
    }
}

impl Drop for Lease<'_> {
    fn drop(&mut self) {
        if let Some(d) = self.detector.take() {
            self.home.lock().unwrap_or_else(|p| p.into_inner()).push(d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn names_parse_to_the_same_specs_everywhere() {
        assert_eq!("roep".parse::<DetectorSpec>().unwrap(), DetectorSpec::Roep);
        assert!("gt".parse::<DetectorSpec>().unwrap().is_ground_truth());
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/roep-det");
        assert_eq!(shipped.to_str().unwrap().parse::<DetectorSpec>().unwrap(), DetectorSpec::Model { dir: shipped.clone() });
        let e = "/no/such/detector".parse::<DetectorSpec>().unwrap_err().to_string();
        assert!(e.contains("roep") && e.contains("gt") && e.contains("/no/such/detector"), "{e}");
    }

    #[test]
    fn the_pool_hands_back_detectors_and_reuses_them() {
        let c = Catalog::embedded();
        let gt = DetectorSpec::GroundTruth { visibility: Visibility::Masks, corruption: Corruption::default() };
        let pool = DetectorPool::new(gt, c, RuntimeOptions::default(), Thresholds::default()).unwrap();
        assert!(pool.needs().rendering());
        let a = pool.take().unwrap();
        drop(a);
        assert_eq!(pool.free.lock().unwrap().len(), 1, "the lease came back");
        let (_a, _b) = (pool.take().unwrap(), pool.take().unwrap());
        assert_eq!(pool.free.lock().unwrap().len(), 0);
    }
}
