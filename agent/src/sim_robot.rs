//! The simulator behind the `Robot` interface: teleports between the 12 poses and perceives
//! through ray-cast ground truth.

use roep_sim::physics::SceneWorld;
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex};
use roep_sim::{Catalog, Scene};
use roep_vision::RayCastPerception;

use crate::robot::{MoveReport, Observation, Robot, RobotError};

/// A simulated robot in a scene. It owns the scene; a policy only ever sees its observations.
pub struct SimRobot<'c> {
    catalog: &'c Catalog,
    scene: Scene,
    world: SceneWorld,
    pose: PoseIndex,
    camera: CameraModel,
    perception: RayCastPerception,
}

impl<'c> SimRobot<'c> {
    pub fn new(catalog: &'c Catalog, scene: Scene, perception: RayCastPerception) -> Self {
        let world = SceneWorld::new(catalog, &scene);
        SimRobot { catalog, scene, world, pose: PoseIndex::START, camera: CameraModel::default(), perception }
    }

    pub fn pose(&self) -> PoseIndex {
        self.pose
    }
}

impl Robot for SimRobot<'_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let camera = Camera::of_pose(self.pose, self.camera);
        let detections = self.perception.detect(self.catalog, &self.scene, &self.world, &camera);
        Ok(Observation { pose: self.pose, detections, base: Some(self.pose.base_pose()), scan: None, image_path: None })
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        self.pose = self.pose.after(direction);
        Ok(MoveReport { direction, pose: self.pose, seconds: 0.0 })
    }
}
