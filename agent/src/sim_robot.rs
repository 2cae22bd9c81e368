//! The simulator behind the `Robot` interface: teleports between the 12 poses and perceives
//! through ground truth, from ray casts or rendered masks.

use std::path::PathBuf;

use roep_sim::physics::SceneWorld;
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex};
use roep_sim::{Catalog, Scene};
use roep_vision::RayCastPerception;

use crate::perception::{Eyes, Sensing};
use crate::robot::{MoveReport, Observation, Robot, RobotError};

/// A simulated robot in a scene. It owns the scene; a policy only ever sees its observations.
pub struct SimRobot<'c> {
    scene: Scene,
    world: SceneWorld,
    pose: PoseIndex,
    camera: CameraModel,
    eyes: Eyes<'c>,
}

impl<'c> SimRobot<'c> {
    /// Ray-cast perception: cannot fail.
    pub fn new(catalog: &'c Catalog, scene: Scene, perception: RayCastPerception) -> Self {
        Self::with_sensing(catalog, scene, Sensing::ray_cast(perception)).expect("ray-cast perception needs no device")
    }

    /// Any perception; rendering needs a renderer from the pool, which can fail.
    pub fn with_sensing(catalog: &'c Catalog, scene: Scene, sensing: Sensing<'c>) -> Result<Self, RobotError> {
        let world = SceneWorld::new(catalog, &scene);
        let eyes = Eyes::new(catalog, &scene, sensing)?;
        Ok(SimRobot { scene, world, pose: PoseIndex::START, camera: CameraModel::default(), eyes })
    }

    /// Saves every view as `DIR/PREFIXNN.png` (rendered perception only).
    pub fn keep_views(&mut self, dir: PathBuf, prefix: String) -> Result<(), RobotError> {
        self.eyes.keep_views(dir, prefix)
    }

    pub fn pose(&self) -> PoseIndex {
        self.pose
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }
}

impl Robot for SimRobot<'_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let camera = Camera::of_pose(self.pose, self.camera);
        let sight = self.eyes.look(&self.scene, &self.world, &camera)?;
        Ok(Observation {
            pose: self.pose,
            detections: sight.detections,
            base: Some(self.pose.base_pose()),
            scan: None,
            image_path: sight.image_path,
            features: sight.features,
        })
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        self.pose = self.pose.after(direction);
        Ok(MoveReport { direction, pose: self.pose, seconds: 0.0 })
    }
}
