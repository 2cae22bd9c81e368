//! One module per subcommand: each holds its clap `Args` and a `run` function.

pub mod detect;
pub mod detect_eval;
pub mod drive;
pub mod agent_args;
pub mod ask;
pub mod chat;
pub mod common;
pub mod eval;
pub mod scene;
pub mod train;
pub mod render;
pub mod dataset;
pub mod ros2;
pub mod narrate;
pub mod prompt;
pub mod replay;
pub mod scene_pick;
