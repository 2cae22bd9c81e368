//! Checkpoints: `model.safetensors` (F16 weights) with `config.json` beside it.

use candle_core::{DType, Device};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use roep_sim::Catalog;

use super::features::Encoding;
use super::model::{ModelConfig, RlModel};
use super::train::TrainConfig;
use super::RlError;

/// The weights' file name in a checkpoint directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The config's file name in a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";
/// The largest weights file read (the shipped one is well under 1 MB).
pub const MAX_WEIGHTS_BYTES: u64 = 256 << 20;
/// The largest `config.json` read.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Which observation the model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsKind {
    /// The detector's labels, boxes and scores (any detector).
    Detections,
    /// The trained detector's pooled class score maps (that detector only).
    Pixels,
    /// The detections, each with its size measured from its box by the camera's geometry
    /// (any detector that gives boxes).
    Sizes,
}

impl std::str::FromStr for ObsKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "detections" => Ok(ObsKind::Detections),
            "pixels" => Ok(ObsKind::Pixels),
            "sizes" => Ok(ObsKind::Sizes),
            _ => Err(format!("unknown observation `{s}`: expected detections, sizes or pixels")),
        }
    }
}

/// `config.json`: what the weights mean and how they were trained.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// The observation the weights read; must agree with `model.encoding`.
    pub obs: ObsKind,
    /// Layer sizes and encoding.
    pub model: ModelConfig,
    /// How the weights were trained.
    pub train: TrainConfig,
    /// Catalog object names in id order: the class one-hot and the word vocabulary.
    pub classes: Vec<String>,
    /// Training episodes done.
    pub episodes: usize,
    /// `pixels`: the detector whose features the weights read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<DetectorStamp>,
}

/// Which trained detector a `pixels` checkpoint was trained on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DetectorStamp {
    /// The model directory as given at training time (for people; the checksum decides).
    pub dir: String,
    /// SHA-256 of its model.onnx.
    pub sha256: String,
}

impl CheckpointConfig {
    /// A `pixels` checkpoint's features only mean something from its own detector: refuses any
    /// other model directory. `detections` checkpoints read any detector's output.
    pub fn check_detector(&self, detector_dir: &Path) -> Result<(), RlError> {
        let Some(stamp) = &self.detector else { return Ok(()) };
        let sum = roep_vision::model_checksum(detector_dir).map_err(|e| RlError::Config(e.to_string()))?;
        if sum != stamp.sha256 {
            return Err(RlError::Config(format!(
                "this pixels checkpoint was trained on the features of the detector in {} (model.onnx sha256 {}), but {} holds another model ({sum}); use that detector or retrain",
                stamp.dir,
                stamp.sha256.get(..12).unwrap_or(&stamp.sha256),
                detector_dir.display()
            )));
        }
        Ok(())
    }
}

/// The checkpoint shipped with roep.
pub fn default_checkpoint_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join("rl-detections")
}

/// The counting checkpoint shipped with roep (count head, `roep train --curriculum count`): what
/// plain `--policy rl` answers "how many" questions with.
pub fn default_counting_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join("rl-count")
}

/// Writes `model` (as F16) and `config` into `dir`, creating it.
pub fn save(dir: &Path, model: &RlModel, config: &CheckpointConfig) -> Result<(), RlError> {
    std::fs::create_dir_all(dir).map_err(|e| RlError::Io(dir.display().to_string(), e))?;
    candle_core::safetensors::save(&model.tensors(DType::F16)?, dir.join(WEIGHTS_FILE))?;
    let json = serde_json::to_string_pretty(config).map_err(|e| RlError::Config(e.to_string()))?;
    let p = dir.join(CONFIG_FILE);
    std::fs::write(&p, json + "\n").map_err(|e| RlError::Io(p.display().to_string(), e))
}

/// Loads a checkpoint directory, checking that its classes are this catalog's, its config is
/// consistent and bounded, and its weights are finite and of the config's shapes.
pub fn load(dir: &Path, catalog: &Catalog) -> Result<(RlModel, CheckpointConfig), RlError> {
    let p = dir.join(CONFIG_FILE);
    let len = std::fs::metadata(&p).map_err(|e| RlError::Io(p.display().to_string(), e))?.len();
    if len > MAX_CONFIG_BYTES {
        return Err(RlError::Config(format!("{} is {len} bytes: at most {MAX_CONFIG_BYTES} expected", p.display())));
    }
    let text = std::fs::read_to_string(&p).map_err(|e| RlError::Io(p.display().to_string(), e))?;
    let config: CheckpointConfig = serde_json::from_str(&text).map_err(|e| RlError::Config(format!("{}: {e}", p.display())))?;
    config.model.check().map_err(|e| RlError::Config(format!("{}: model: {e}", p.display())))?;
    if let Some(stamp) = &config.detector {
        if stamp.sha256.len() != 64 || !stamp.sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(RlError::Config(format!("{}: detector.sha256 must be 64 hexadecimal digits", p.display())));
        }
    }
    let encoded = match config.model.encoding {
        Encoding::Detections { sizes: false, .. } => ObsKind::Detections,
        Encoding::Detections { sizes: true, .. } => ObsKind::Sizes,
        Encoding::Pixels { .. } => ObsKind::Pixels,
    };
    if config.obs != encoded {
        return Err(RlError::Config(format!(
            "{}: `obs` is {:?} but the model's encoding is {:?}",
            p.display(),
            config.obs,
            config.model.encoding
        )));
    }
    if config.obs == ObsKind::Pixels && config.detector.is_none() {
        return Err(RlError::Config(format!("{}: a pixels checkpoint must name its detector (`detector`: dir and sha256)", p.display())));
    }
    let names: Vec<String> = catalog.objects().iter().map(|o| o.name.clone()).collect();
    if names != config.classes {
        return Err(RlError::Config(format!(
            "{}: the checkpoint was trained on a catalog with other objects ({} classes; this catalog has {})",
            p.display(),
            config.classes.len(),
            names.len()
        )));
    }
    let w = dir.join(WEIGHTS_FILE);
    let wlen = match std::fs::metadata(&w) {
        Ok(m) => m.len(),
        Err(_) => return Err(RlError::Config(format!("{} is missing", w.display()))),
    };
    if wlen > MAX_WEIGHTS_BYTES {
        return Err(RlError::Config(format!("{} is {wlen} bytes: at most {MAX_WEIGHTS_BYTES} expected", w.display())));
    }
    let tensors = candle_core::safetensors::load(&w, &Device::Cpu)?;
    let model = RlModel::from_tensors(config.model, &tensors).map_err(|e| RlError::Config(format!("{}: {e}", w.display())))?;
    Ok((model, config))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::strategy::Strategy as _;

    fn config(encoding: Encoding, obs: ObsKind, detector: Option<DetectorStamp>) -> (RlModel, CheckpointConfig) {
        let catalog = Catalog::embedded();
        let model = RlModel::new(ModelConfig::thesis(encoding, catalog.len()), 1).unwrap();
        let classes = catalog.objects().iter().map(|o| o.name.clone()).collect();
        (
            model,
            CheckpointConfig {
                obs,
                model: ModelConfig::thesis(encoding, catalog.len()),
                train: TrainConfig::default(),
                classes,
                episodes: 0,
                detector,
            },
        )
    }

    #[test]
    fn a_pixels_checkpoint_round_trips_and_names_its_detector() {
        let catalog = Catalog::embedded();
        let det = tempfile::tempdir().unwrap();
        std::fs::write(det.path().join("model.onnx"), b"not really a model").unwrap();
        let sha256 = roep_vision::model_checksum(det.path()).unwrap();
        let stamp = DetectorStamp { dir: det.path().display().to_string(), sha256 };
        let (model, cfg) = config(Encoding::Pixels { channels: 3, grid: 2 }, ObsKind::Pixels, Some(stamp));
        let dir = tempfile::tempdir().unwrap();
        save(dir.path(), &model, &cfg).unwrap();
        let (back, back_cfg) = load(dir.path(), catalog).unwrap();
        assert_eq!(back.config.encoding, Encoding::Pixels { channels: 3, grid: 2 });
        back_cfg.check_detector(det.path()).unwrap();
        // Another model file is refused, with both checksums' owner named.
        let other = tempfile::tempdir().unwrap();
        std::fs::write(other.path().join("model.onnx"), b"another model").unwrap();
        let e = back_cfg.check_detector(other.path()).unwrap_err().to_string();
        assert!(e.contains("trained on the features of the detector") && e.contains("retrain"), "{e}");
    }

    #[test]
    fn inconsistent_checkpoints_are_refused() {
        let catalog = Catalog::embedded();
        let dir = tempfile::tempdir().unwrap();
        let (model, cfg) = config(Encoding::Pixels { channels: 3, grid: 2 }, ObsKind::Detections, None);
        save(dir.path(), &model, &cfg).unwrap();
        let e = load(dir.path(), catalog).unwrap_err().to_string();
        assert!(e.contains("`obs` is Detections"), "{e}");
        // `sizes` names the sizes encoding and no other.
        let (model, cfg) = config(Encoding::detections(catalog), ObsKind::Sizes, None);
        save(dir.path(), &model, &cfg).unwrap();
        let e = load(dir.path(), catalog).unwrap_err().to_string();
        assert!(e.contains("`obs` is Sizes"), "{e}");
        let (model, cfg) = config(Encoding::detections(catalog).with_sizes(), ObsKind::Sizes, None);
        save(dir.path(), &model, &cfg).unwrap();
        assert!(load(dir.path(), catalog).unwrap().0.config.encoding.has_sizes());
        let (model, cfg) = config(Encoding::Pixels { channels: 3, grid: 2 }, ObsKind::Pixels, None);
        save(dir.path(), &model, &cfg).unwrap();
        let e = load(dir.path(), catalog).unwrap_err().to_string();
        assert!(e.contains("must name its detector"), "{e}");
        // A detections checkpoint needs no detector and reads any.
        let (model, cfg) = config(Encoding::detections(catalog), ObsKind::Detections, None);
        save(dir.path(), &model, &cfg).unwrap();
        let (_, cfg) = load(dir.path(), catalog).unwrap();
        cfg.check_detector(Path::new("/nonexistent")).unwrap();
    }

    #[test]
    fn the_shipped_detections_config_still_reads() {
        let (model, cfg) = load(&default_checkpoint_dir(), Catalog::embedded()).unwrap();
        assert_eq!(cfg.obs, ObsKind::Detections);
        assert!(matches!(model.config.encoding, Encoding::Detections { classes: 27, slots: 4, sizes: false }));
        assert!(cfg.detector.is_none());
        assert_eq!(model.config.head, crate::rl::model::Head::YesNo);
    }

    /// The shipped counting checkpoint has a count head over 0..3 and six size-measured slots.
    #[test]
    fn the_shipped_counting_checkpoint_has_a_count_head() {
        let (model, cfg) = load(&default_counting_dir(), Catalog::embedded()).unwrap();
        assert_eq!(cfg.obs, ObsKind::Sizes);
        assert_eq!(model.config.head, crate::rl::model::Head::Count(3));
        assert_eq!(model.config.encoding, Encoding::Detections { classes: 27, slots: 6, sizes: true });
        assert_eq!(cfg.train.curriculum, crate::rl::Curriculum::Count);
    }

    /// Hostile checkpoints found by the hardening review: each is an error naming the file, not a
    /// panic, an abort or a run that answers by chance.
    #[test]
    fn hostile_checkpoints_are_clear_errors() {
        let catalog = Catalog::embedded();
        let (model, cfg) = config(Encoding::detections(catalog), ObsKind::Detections, None);
        let dir = tempfile::tempdir().unwrap();
        save(dir.path(), &model, &cfg).unwrap();
        let p = dir.path().join(CONFIG_FILE);
        let good: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let with = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v = good.clone();
            f(&mut v);
            std::fs::write(&p, v.to_string()).unwrap();
            load(dir.path(), catalog).map(|_| ()).unwrap_err().to_string()
        };
        for memory in [0u64, 1_000_000_000_000] {
            let e = with(&|v| v["model"]["memory"] = memory.into());
            assert!(e.contains("`memory`") && e.contains("config.json"), "{e}");
        }
        let e = with(&|v| v["model"]["encoding"] = serde_json::json!({"classes": 0}));
        assert!(e.contains("expected 1 to"), "{e}");
        // A pixels stamp whose checksum is not hex (non-ASCII once sliced inside a character).
        let e = with(&|v| {
            v["obs"] = "pixels".into();
            v["model"]["encoding"] = serde_json::json!({"channels": 3, "grid": 2});
            v["detector"] = serde_json::json!({"dir": "d", "sha256": "ééééééééééééé"});
        });
        assert!(e.contains("64 hexadecimal digits"), "{e}");
        std::fs::write(&p, good.to_string()).unwrap();
        load(dir.path(), catalog).unwrap();
        // All-NaN weights.
        let mut t = model.tensors(DType::F32).unwrap();
        for v in t.values_mut() {
            *v = (v.zeros_like().unwrap() / 0.0).unwrap().to_dtype(DType::F16).unwrap();
        }
        candle_core::safetensors::save(&t, dir.path().join(WEIGHTS_FILE)).unwrap();
        let e = load(dir.path(), catalog).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("non-finite") && e.contains(WEIGHTS_FILE), "{e}");
        // A config far beyond any real one.
        std::fs::write(&p, " ".repeat(MAX_CONFIG_BYTES as usize + 1)).unwrap();
        let e = load(dir.path(), catalog).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("bytes: at most"), "{e}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64), ..Default::default() })]
        /// Any model field set to any number (or a string): a checkpoint or an error naming the
        /// config, never a panic or an allocation the bounds do not allow.
        #[test]
        fn any_model_field_value_is_checked(field in proptest::sample::select(vec!["vocab", "det_hidden", "visual", "word", "memory", "action_hidden"]),
                                            value in proptest::prop_oneof![proptest::num::u64::ANY.prop_map(serde_json::Value::from),
                                                                            (0u64..300).prop_map(serde_json::Value::from),
                                                                            proptest::num::f64::ANY.prop_map(serde_json::Value::from),
                                                                            ".{0,8}".prop_map(serde_json::Value::from)]) {
            let catalog = Catalog::embedded();
            let (model, cfg) = config(Encoding::detections(catalog), ObsKind::Detections, None);
            let dir = tempfile::tempdir().unwrap();
            save(dir.path(), &model, &cfg).unwrap();
            let p = dir.path().join(CONFIG_FILE);
            let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            v["model"][field] = value;
            std::fs::write(&p, v.to_string()).unwrap();
            if let Err(e) = load(dir.path(), catalog) {
                proptest::prop_assert!(e.to_string().contains("config.json") || e.to_string().contains("model.safetensors"), "{}", e);
            }
        }
    }
}
