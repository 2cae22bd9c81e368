//! The simulator behind the `Robot` interface: teleports between the 12 poses and perceives
//! through any [`Perception`].

use std::path::PathBuf;

use roep_sim::physics::SceneWorld;
use roep_sim::visibility::Thresholds;
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex};
use roep_sim::{Catalog, Scene};
use roep_vision::GroundTruthDetector;

use crate::perception::{Perception, ScenePerception};
use crate::robot::{MoveReport, Observation, Robot, RobotError};

/// A simulated robot in a scene. It owns the scene; a policy only ever sees its observations.
pub struct SimRobot<'c> {
    scene: Scene,
    world: SceneWorld,
    pose: PoseIndex,
    camera: CameraModel,
    perception: ScenePerception<'c>,
}

impl<'c> SimRobot<'c> {
    /// Any perception; a detector or renderer that cannot be had is an error.
    pub fn new(catalog: &'c Catalog, scene: Scene, perception: &Perception<'c>) -> Result<Self, RobotError> {
        let world = SceneWorld::new(catalog, &scene);
        let perception = perception.for_scene(&scene)?;
        Ok(SimRobot { scene, world, pose: PoseIndex::START, camera: CameraModel::default(), perception })
    }

    /// Ground truth from ray casts (`detector`'s thresholds and errors).
    pub fn ray_cast(catalog: &'c Catalog, scene: Scene, detector: GroundTruthDetector) -> Self {
        Self::new(catalog, scene, &Perception::ray_cast(catalog, detector)).expect("ray-cast ground truth needs no device")
    }

    /// Perfect ground truth from ray casts at the default thresholds.
    pub fn ray_cast_default(catalog: &'c Catalog, scene: Scene) -> Self {
        Self::ray_cast(catalog, scene, GroundTruthDetector::new(Thresholds::default()))
    }

    /// Saves every view as `DIR/PREFIXNN.png` (needs a renderer).
    pub fn keep_views(&mut self, dir: PathBuf, prefix: String) -> Result<(), RobotError> {
        self.perception.keep_views(&self.scene, dir, prefix)
    }

    /// The pose the robot is at.
    pub fn pose(&self) -> PoseIndex {
        self.pose
    }

    /// The scene on the table.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
}

impl Robot for SimRobot<'_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let camera = Camera::of_pose(self.pose, self.camera);
        let look = self.perception.look(&self.scene, &self.world, &camera)?;
        Ok(Observation {
            pose: self.pose,
            detections: look.detections,
            base: Some(self.pose.base_pose()),
            scan: None,
            image_path: look.image_path,
            features: look.features,
            frame: look.frame,
        })
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        self.pose = self.pose.after(direction);
        Ok(MoveReport { direction, pose: self.pose, seconds: 0.0, accuracy: None, motion: None })
    }
}
