//! The robot the server drives ([`Rig`]): the simulated one ([`crate::SimRig`]) or the ROS 2
//! one ([`crate::Ros2Rig`]), each behind roep's [`Robot`] interface, with what an MCP session
//! needs besides: starting an episode on a scene and saying when the robot may not be used.

use roep_agent::robot::Robot;
use roep_sim::world::PoseIndex;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario, Scene};

/// A scene to put on the table, with what is known about it.
#[derive(Debug, Clone)]
pub struct Staged {
    /// The objects.
    pub scene: Scene,
    /// In words: a scenario's title, a generated scene's seed and level.
    pub title: String,
    /// The question that comes with it.
    pub question: String,
}

impl Staged {
    /// A scenario file's scene.
    pub fn scenario(s: Scenario) -> Self {
        Staged { scene: s.scene, title: s.title, question: s.question }
    }

    /// The generator's sample `index` of (`seed`, `level`), with the question about its query.
    pub fn generated(catalog: &Catalog, seed: u64, level: Level, index: u64) -> Self {
        let sample = Generator::new(catalog, GeneratorConfig::default()).sample(seed, level, index);
        Staged {
            scene: sample.scene,
            title: format!("{level} seed {seed} index {index} ({:?})", sample.scene_type),
            question: roep_agent::Question::about(catalog.get(sample.query)).text,
        }
    }
}

/// Why a robot could not start an episode.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// This robot cannot do it (the ROS 2 robot's table is the real one).
    #[error("{0}")]
    Unsupported(String),
    /// Setting up the robot for the scene failed (a renderer or detector could not be had).
    #[error("setting up the robot: {0}")]
    Setup(String),
}

/// A robot an MCP session drives.
pub trait Rig {
    /// Which robot, for `status`: `sim` or `ros2`.
    fn kind(&self) -> &'static str;
    /// What is on the table, in words.
    fn scene(&self) -> String;
    /// The question that comes with the scene, when there is one.
    fn question(&self) -> Option<String>;
    /// Starts a new episode: on `scene` when given, else on the current one. Returns the pose
    /// the episode starts from. `episode` names the episode's saved views.
    fn begin(&mut self, scene: Option<Staged>, episode: u64) -> Result<PoseIndex, RigError>;
    /// The robot of the current episode.
    fn robot(&mut self) -> &mut dyn Robot;
    /// Why the robot may not be used now (an engaged emergency stop), if it may not.
    fn halted(&mut self) -> Option<String> {
        None
    }
    /// Whether the emergency stop is engaged, for robots that have one.
    fn estop(&mut self) -> Option<bool> {
        None
    }
}
