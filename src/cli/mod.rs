//! One module per subcommand: each holds its clap `Args` and a `run` function.

pub mod detect;
pub mod drive;
pub mod common;
pub mod eval;
pub mod scene;
pub mod train;
pub mod render;
pub mod dataset;
