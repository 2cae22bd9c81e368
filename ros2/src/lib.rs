//! The ROS 2 bridge: roep's agent and simulator as ROS 2 nodes, speaking DDS through
//! `ros2-client` (pure Rust RustDDS, no ROS installation needed).
//!
//! Messages are `roep_msgs`'s serde structs in IDL field order on `rt/` topics with ROS 2 type
//! names, so any ROS 2 node (or plain DDS peer such as Cyclone DDS) interoperates.
//! DDS stays on the loopback interface unless the network config names others.
#![warn(missing_docs)]

pub mod agent_node;
#[cfg(target_os = "linux")]
pub mod bind_guard;
#[cfg(not(target_os = "linux"))]
#[path = "bind_guard_portable.rs"]
pub mod bind_guard;
pub mod client;
pub mod detections;
pub mod error;
pub mod node;
pub mod robot;
pub mod safety;
pub mod sim_node;
pub mod topics;

pub use agent_node::{AgentNode, Outcome};
pub use client::{AskClient, Reply};
pub use error::Ros2Error;
pub use node::{Ros2Node, Topic};
pub use robot::Ros2Robot;
pub use sim_node::{ImageSource, Published, SchematicImage, SimNode, SimOptions, SimScene, SimStats};
pub use topics::{NetworkConfig, QosConfig, QosSpec, Rates, Ros2Config, SafetyConfig, Topics};
