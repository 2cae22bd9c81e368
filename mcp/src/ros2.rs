//! The ROS 2 robot as a [`Rig`]: [`Ros2Robot`] drives the base over `/cmd_vel` with the LiDAR
//! locomotion controller, inside the bridge's velocity limits, and stops for its e-stop topic.
//! The table is the real one, so `reset` takes no scene; it only renews the move budget.

use std::time::Duration;

use roep_agent::robot::Robot;
use roep_ros2::Ros2Robot;
use roep_sim::world::PoseIndex;

use crate::rig::{Rig, RigError, Staged};

/// A ROS 2 robot behind the MCP tools.
pub struct Ros2Rig {
    robot: Ros2Robot,
}

impl Ros2Rig {
    /// The tools on `robot`.
    pub fn new(robot: Ros2Robot) -> Self {
        Ros2Rig { robot }
    }

    /// Takes in what arrived on the robot's topics (the e-stop above all).
    fn listen(&mut self) {
        self.robot.spin(Duration::ZERO);
    }
}

impl Rig for Ros2Rig {
    fn kind(&self) -> &'static str {
        "ros2"
    }

    fn scene(&self) -> String {
        format!("the robot's own table (ROS 2, DDS domain {})", self.robot.config().network.domain_id)
    }

    fn question(&self) -> Option<String> {
        None
    }

    fn begin(&mut self, scene: Option<Staged>, _episode: u64) -> Result<PoseIndex, RigError> {
        if scene.is_some() {
            return Err(RigError::Unsupported(
                "the ROS 2 robot stands at a real table: reset takes no scenario or seed there (call reset with no arguments)".into(),
            ));
        }
        Ok(self.robot.pose())
    }

    fn robot(&mut self) -> &mut dyn Robot {
        &mut self.robot
    }

    fn halted(&mut self) -> Option<String> {
        self.listen();
        self.robot.estopped().then(|| {
            format!("the emergency stop is engaged on {}; nothing moves or looks until it is released", self.robot.config().topics.estop)
        })
    }

    fn estop(&mut self) -> Option<bool> {
        self.listen();
        Some(self.robot.estopped())
    }
}
