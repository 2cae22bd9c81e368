//! What can go wrong in the bridge.

use std::path::PathBuf;

/// Why a bridge node could not be configured, set up, publish, or get a reply in time.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// An invalid configuration value, topic or node name, remapping, or TOML file.
    #[error("ROS 2 config: {0}")]
    Config(String),
    /// Reading a configuration file failed.
    #[error("reading {path}: {source}")]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// Creating the DDS participant, ROS 2 context, node, topic, an endpoint or the event poll failed.
    #[error("DDS setup ({what}): {reason}")]
    Dds {
        /// The step that failed, e.g. `creating the DDS participant` or `publisher on /scan`.
        what: String,
        /// The DDS or ROS 2 library's error in words.
        reason: String,
    },
    /// Publishing a message failed.
    #[error("publishing on {topic}: {reason}")]
    Publish {
        /// The topic name, e.g. `/cmd_vel`.
        topic: String,
        /// The DDS writer's error in words.
        reason: String,
    },
    /// The simulator could not be set up (e.g. an invalid LiDAR configuration).
    #[error("{0}")]
    Sim(String),
    /// Nothing (or no answer) was heard within the allowed time; says what was awaited.
    #[error("timed out: {0}")]
    Timeout(String),
}

impl Ros2Error {
    pub(crate) fn dds(what: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Ros2Error::Dds { what: what.into(), reason: reason.to_string() }
    }
}
