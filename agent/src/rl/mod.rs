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
pub use model::{ModelConfig, QueryInput, Readout, RlModel};
pub use policy::RlPolicy;
pub use reward::RewardKind;
pub use train::{Algo, Curriculum, MetricRow, TrainConfig, Trainer};

/// Why training, saving or loading the agent failed.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// A tensor operation failed (or a weights file did not read).
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    /// Reading or writing the named path failed.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// A checkpoint or training config that is malformed or does not fit (catalog, detector,
    /// encoding).
    #[error("checkpoint config: {0}")]
    Config(String),
    /// Observing the training scenes failed.
    #[error("{0}")]
    Perception(String),
}
