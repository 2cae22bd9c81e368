//! Episodes recorded as MCAP, the container Foxglove, rosbag2 (`ros2 bag` with the MCAP plugin)
//! and the `mcap` tools read.
//!
//! A recording holds what the robot sensed and did as ROS 2 messages (CDR with `ros2msg`
//! schemas: the camera and depth images, detections, LiDAR scans, odometry, velocity commands,
//! TF), the simulated table and objects for Foxglove's 3D panel, and what the agent thought as roep's own JSON channels (question, prompts, model
//! replies, decisions, answers, episode boundaries). Times come from the episode's own clock
//! (the simulator's), episodes one after another, so a file plays back in order.
//! [`read_traces`] gives back the episodes' traces, which `roep replay` re-runs.
#![warn(missing_docs)]

use std::path::PathBuf;

pub mod background;
pub mod episode;
pub mod node;
pub mod order;
pub mod read;
pub mod scene;
pub mod topics;
pub mod writer;

pub use background::BackgroundRecorder;
pub use episode::{EpisodeInfo, EpisodeRecorder};
pub use node::NodeRecorder;
pub use order::InOrder;
pub use read::{read_traces, ReadBack, MAX_FILE_BYTES};
pub use scene::SceneMarkers;
pub use writer::{JsonSchema, PixelData, Pixels, Recorder, Written};

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The recording.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP layer refused a record, or the file is not valid MCAP.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// What the MCAP library said.
        #[source]
        source: mcap::McapError,
    },
    /// A message could not be encoded.
    #[error("encoding a message for {topic}: {reason}")]
    Encode {
        /// The topic it was for.
        topic: String,
        /// What the encoder said.
        reason: String,
    },
    /// One topic was given messages of two types.
    #[error("topic {topic} carries {first}; a {now} cannot go on it too")]
    TopicType {
        /// The topic.
        topic: String,
        /// The type it was first written with.
        first: &'static str,
        /// The type written now.
        now: &'static str,
    },
    /// A file read back is not a roep recording, or a message in it is malformed.
    #[error("{}: {reason}", path.display())]
    Malformed {
        /// The recording.
        path: PathBuf,
        /// What is wrong, and where.
        reason: String,
    },
}
