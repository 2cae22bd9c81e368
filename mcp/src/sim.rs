//! The simulated robot as a [`Rig`]: a new [`SimRobot`] (teleporting between the 12 poses) or
//! [`DriveRobot`] (the base, LiDAR and locomotion controller) for every episode, perceiving
//! through the [`Perception`] it is given, as `roep ask` builds it.

use std::path::PathBuf;

use roep_agent::locomotion::DriveConfig;
use roep_agent::perception::Perception;
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::{DriveRobot, SimRobot};
use roep_sim::world::{Direction, PoseIndex};
use roep_sim::Catalog;

use crate::rig::{Rig, RigError, Staged};

/// How the simulated robot moves between views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Jump between the 12 poses (the thesis's simulator).
    Teleport,
    /// Drive with the simulated base, LiDAR and locomotion controller.
    Drive,
}

/// The simulator behind the MCP tools.
pub struct SimRig<'c> {
    catalog: &'c Catalog,
    perception: Perception<'c>,
    motion: Motion,
    views: Option<PathBuf>,
    seed: u64,
    staged: Staged,
    robot: Box<dyn Robot + 'c>,
}

impl<'c> SimRig<'c> {
    /// A robot at the start pose of `staged`, ready for episode 1, saving its views under
    /// `views` when given (the images `look` and `ask` return need them). `seed` seeds
    /// perception and driving.
    pub fn new(
        catalog: &'c Catalog,
        perception: Perception<'c>,
        motion: Motion,
        views: Option<PathBuf>,
        seed: u64,
        staged: Staged,
    ) -> Result<Self, RigError> {
        let mut rig = SimRig { catalog, perception, motion, views, seed, staged, robot: Box::new(Parked) };
        rig.robot = rig.build(1)?;
        Ok(rig)
    }

    /// A robot at the start pose of the staged scene, for `episode`.
    fn build(&self, episode: u64) -> Result<Box<dyn Robot + 'c>, RigError> {
        let perception = self.perception.clone().seed(self.seed ^ episode);
        let scene = self.staged.scene.clone();
        let setup = |e: &dyn std::fmt::Display| RigError::Setup(e.to_string());
        // Views are named by episode, so a directory keeps every view of a session.
        let prefix = format!("mcp-e{episode:03}-");
        Ok(match self.motion {
            Motion::Teleport => {
                let mut r = SimRobot::new(self.catalog, scene, &perception).map_err(|e| setup(&e))?;
                if let Some(dir) = &self.views {
                    r.keep_views(dir.clone(), prefix).map_err(|e| setup(&e))?;
                }
                Box::new(r)
            }
            Motion::Drive => {
                let seed = self.seed ^ episode ^ scene.fingerprint();
                let mut r = DriveRobot::new(self.catalog, scene, &perception, DriveConfig::default(), seed).map_err(|e| setup(&e))?;
                if let Some(dir) = &self.views {
                    r.keep_views(dir.clone(), prefix).map_err(|e| setup(&e))?;
                }
                Box::new(r)
            }
        })
    }
}

impl Rig for SimRig<'_> {
    fn kind(&self) -> &'static str {
        "sim"
    }

    fn scene(&self) -> String {
        self.staged.title.clone()
    }

    fn question(&self) -> Option<String> {
        Some(self.staged.question.clone())
    }

    fn begin(&mut self, scene: Option<Staged>, episode: u64) -> Result<PoseIndex, RigError> {
        let previous = scene.map(|s| std::mem::replace(&mut self.staged, s));
        match self.build(episode) {
            Ok(robot) => {
                self.robot = robot;
                Ok(PoseIndex::START)
            }
            Err(e) => {
                // A scene that cannot be set up leaves the table as it was.
                if let Some(p) = previous {
                    self.staged = p;
                }
                Err(e)
            }
        }
    }

    fn robot(&mut self) -> &mut dyn Robot {
        self.robot.as_mut()
    }
}

/// Stands in for the robot only while the first one is built in [`SimRig::new`].
struct Parked;

impl Robot for Parked {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        Err(RobotError::Perception("no robot yet".into()))
    }
    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        Err(RobotError::MoveFailed { direction, reason: "no robot yet".into() })
    }
}
