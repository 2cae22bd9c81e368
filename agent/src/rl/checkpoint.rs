//! Checkpoints: `model.safetensors` (F16 weights) with `config.json` beside it.

use candle_core::{DType, Device};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use roep_sim::Catalog;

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
    let config: CheckpointConfig =
        serde_json::from_str(&text).map_err(|e| RlError::Config(format!("{}: {e}", p.display())))?;
    if config.obs != ObsKind::Detections {
        return Err(RlError::Config(format!("{}: only the `detections` observation can be loaded", p.display())));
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
