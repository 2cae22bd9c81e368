//! What can go wrong in the bridge.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS 2 config: {0}")]
    Config(String),
    #[error("reading {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("DDS setup ({what}): {reason}")]
    Dds { what: String, reason: String },
    #[error("publishing on {topic}: {reason}")]
    Publish { topic: String, reason: String },
    #[error("{0}")]
    Sim(String),
    #[error("timed out: {0}")]
    Timeout(String),
}

impl Ros2Error {
    pub(crate) fn dds(what: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Ros2Error::Dds { what: what.into(), reason: reason.to_string() }
    }
}
