//! Policies (rule baselines, the LLM chains, the RL agent), the robot interface, episodes,
//! their evaluation and replay, and locomotion control.

#![warn(missing_docs)]

pub mod detect_eval;
pub mod drive_robot;
pub mod episode;
pub mod eval;
pub mod locomotion;
pub mod perception;
pub mod policy;
pub mod replay;
pub mod report;
pub mod rl;
pub mod robot;
pub mod sim_robot;
pub mod tally;

pub use drive_robot::DriveRobot;
pub use episode::{run_episode, Trace};
pub use policy::{Answer, Ask, Decision, EpisodeView, Policy, PolicyOutput, PolicySpec, Question};
pub use robot::{Observation, Robot};
pub use sim_robot::SimRobot;
