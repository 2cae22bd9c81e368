//! One module per subcommand: each holds its clap `Args` and a `run` function.

pub mod agent_args;
pub mod ask;
pub mod chat;
pub mod common;
pub mod dataset;
pub mod detect;
pub mod detect_eval;
pub mod dialogues;
pub mod drive;
pub mod eval;
pub mod mcp;
pub mod narrate;
pub mod prompt;
pub mod render;
pub mod replay;
pub mod ros2;
pub mod scene;
pub mod scene_pick;
pub mod serve;
pub mod train;
