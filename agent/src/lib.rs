//! Policies (rule baselines now; LLM chains and RL later), the robot interface, episodes and
//! their evaluation.

pub mod drive_robot;
pub mod episode;
pub mod eval;
pub mod llm;
pub mod locomotion;
pub mod perception;
pub mod policy;
pub mod rl;
pub mod robot;
pub mod sim_robot;

pub use drive_robot::DriveRobot;
pub use episode::{run_episode, Trace};
pub use policy::{Decision, EpisodeView, Policy, PolicyOutput, Question};
pub use robot::{Observation, Robot};
pub use sim_robot::SimRobot;
