//! Checkpoints: `model.safetensors` (F16 weights) with `config.json` beside it.

use candle_core::{DType, Device};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use roep_sim::Catalog;

use super::features::Encoding;
use super::model::{ModelConfig, RlModel};
use super::train::TrainConfig;
use super::RlError;

pub const WEIGHTS_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "config.json";

/// Which observation the model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsKind {
    Detections,
    Pixels,
}

impl std::str::FromStr for ObsKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "detections" => Ok(ObsKind::Detections),
            "pixels" => Ok(ObsKind::Pixels),
            _ => Err(format!("unknown observation `{s}`: expected detections or pixels")),
        }
    }
}

/// `config.json`: what the weights mean and how they were trained.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointConfig {
    pub obs: ObsKind,
    pub model: ModelConfig,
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
                &stamp.sha256[..12.min(stamp.sha256.len())],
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

pub fn save(dir: &Path, model: &RlModel, config: &CheckpointConfig) -> Result<(), RlError> {
    std::fs::create_dir_all(dir).map_err(|e| RlError::Io(dir.display().to_string(), e))?;
    candle_core::safetensors::save(&model.tensors(DType::F16)?, dir.join(WEIGHTS_FILE))?;
    let json = serde_json::to_string_pretty(config).map_err(|e| RlError::Config(e.to_string()))?;
    let p = dir.join(CONFIG_FILE);
    std::fs::write(&p, json + "\n").map_err(|e| RlError::Io(p.display().to_string(), e))
}

/// Loads a checkpoint directory, checking that its classes are this catalog's.
pub fn load(dir: &Path, catalog: &Catalog) -> Result<(RlModel, CheckpointConfig), RlError> {
    let p = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| RlError::Io(p.display().to_string(), e))?;
    let config: CheckpointConfig = serde_json::from_str(&text).map_err(|e| RlError::Config(format!("{}: {e}", p.display())))?;
    let encoded = match config.model.encoding {
        Encoding::Detections { .. } => ObsKind::Detections,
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
    if !w.exists() {
        return Err(RlError::Config(format!("{} is missing", w.display())));
    }
    let tensors = candle_core::safetensors::load(&w, &Device::Cpu)?;
    Ok((RlModel::from_tensors(config.model, &tensors)?, config))
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(matches!(model.config.encoding, Encoding::Detections { classes: 27 }));
        assert!(cfg.detector.is_none());
    }
}
