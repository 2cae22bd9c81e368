//! The reinforcement-learning baseline of section 5.5: the recurrent agent, REINFORCE with a
//! learned baseline and PPO, chapter 5's and chapter 6's (IRRL) rewards.

pub mod checkpoint;
pub mod features;
pub mod model;
pub mod plot;
pub mod policy;
pub mod reward;
pub mod rollout;
pub mod train;

pub use checkpoint::{default_checkpoint_dir, CheckpointConfig, ObsKind};
pub use model::{ModelConfig, RlModel};
pub use policy::RlPolicy;
pub use reward::RewardKind;
pub use train::{Algo, Curriculum, MetricRow, TrainConfig, Trainer};

#[derive(Debug, thiserror::Error)]
pub enum RlError {
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    #[error("checkpoint config: {0}")]
    Config(String),
    #[error("{0}")]
    Perception(String),
}
