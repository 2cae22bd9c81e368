//! The simulator behind the `Robot` interface with the body in the loop: an omnidirectional
//! base, a LiDAR and the locomotion controller drive each move, and the next view is taken
//! from wherever the robot really ended up.

use roep_sim::physics::SceneWorld;
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex};
use roep_sim::{Catalog, Scene};

use crate::locomotion::{DriveConfig, DriveError, DriveSim, MoveRecord};
use crate::perception::{Perception, ScenePerception};
use crate::robot::{Motion, MoveAccuracy, MoveReport, Observation, Robot, RobotError};

/// A simulated robot that drives. Same seed, same scene, same config: same episode.
pub struct DriveRobot<'c> {
    scene: Scene,
    sim: DriveSim,
    /// The pose the robot believes it is at: START plus the moves that succeeded.
    pose: PoseIndex,
    camera: CameraModel,
    perception: ScenePerception<'c>,
    moves: Vec<MoveRecord>,
}

impl<'c> DriveRobot<'c> {
    /// A robot at the start pose of `scene` (jittered as `cfg` says), all noise from `seed`; an
    /// invalid `cfg` or perception that cannot be had is an error.
    pub fn new(catalog: &'c Catalog, scene: Scene, perception: &Perception<'c>, cfg: DriveConfig, seed: u64) -> Result<Self, DriveError> {
        let world = SceneWorld::new(catalog, &scene);
        let mut sim = DriveSim::new(cfg, world, PoseIndex::START.base_pose(), seed)?;
        sim.record(perception.recording());
        let perception = perception.for_scene(&scene).map_err(|e| DriveError::Perception(e.to_string()))?;
        Ok(DriveRobot { scene, sim, pose: PoseIndex::START, camera: CameraModel::default(), perception, moves: Vec::new() })
    }

    /// Saves every view as `DIR/PREFIXNN.png` (needs a renderer).
    pub fn keep_views(&mut self, dir: std::path::PathBuf, prefix: String) -> Result<(), RobotError> {
        self.perception.keep_views(&self.scene, dir, prefix)
    }

    /// Keeps every control tick and scan of the moves from now on ([`DriveSim::trajectory`]),
    /// for a drawing of the true path; a recording asks for this through its perception.
    pub fn keep_ticks(&mut self) {
        self.sim.record(true);
    }

    /// The pose the robot believes it is at: the start plus the moves that succeeded.
    pub fn pose(&self) -> PoseIndex {
        self.pose
    }

    /// Every move so far, scored against the truth.
    pub fn moves(&self) -> &[MoveRecord] {
        &self.moves
    }

    /// The body and controller being driven (true pose, scans, trajectory).
    pub fn sim(&self) -> &DriveSim {
        &self.sim
    }
}

impl Robot for DriveRobot<'_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let truth = self.sim.true_pose();
        let camera = Camera::at(truth, self.camera);
        let look = self.perception.look(&self.scene, self.sim.scene(), &camera)?;
        Ok(Observation {
            pose: self.pose,
            detections: look.detections,
            base: Some(truth),
            scan: self.sim.last_scan().cloned(),
            image_path: look.image_path,
            features: look.features,
            frame: look.frame,
        })
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let (ticks_before, scans_before, t0) = (self.sim.trajectory().len(), self.sim.recorded_scans().len(), self.sim.time());
        let record = self.sim.run_move(direction);
        let seconds = record.seconds;
        let motion = self.sim.recording().then(|| Motion {
            ticks: self.sim.trajectory()[ticks_before..].iter().map(|s| (s.t - t0, s.truth, s.command)).collect(),
            scans: self.sim.recorded_scans()[scans_before..]
                .iter()
                .map(|(pose, scan)| (scan.header.stamp.as_secs_f64() - t0, *pose, scan.clone()))
                .collect(),
        });
        let accuracy = MoveAccuracy {
            arc_error_deg: record.arc_error.to_degrees(),
            radius_error_m: record.radius_error,
            heading_error_deg: record.heading_error.to_degrees(),
        };
        let outcome = record.outcome.clone();
        self.moves.push(record);
        match outcome {
            Ok(_) => {
                self.pose = self.pose.after(direction);
                Ok(MoveReport { direction, pose: self.pose, seconds, accuracy: Some(accuracy), motion })
            }
            Err(e) => Err(RobotError::MoveFailed { direction, reason: e.to_string() }),
        }
    }
}

/// A robot factory for [`crate::eval::run_level`]: each scene gets a `DriveRobot` seeded from
/// `seed` and the scene itself, so an episode replays exactly. The config is checked here, once.
pub fn drive_robot<'c>(
    catalog: &'c Catalog,
    perception: Perception<'c>,
    cfg: DriveConfig,
    seed: u64,
) -> Result<impl Fn(Scene) -> Result<Box<dyn Robot + 'c>, RobotError> + Sync + Send + 'c, DriveError> {
    cfg.validate()?;
    Ok(move |scene: Scene| -> Result<Box<dyn Robot + 'c>, RobotError> {
        let s = seed ^ scene.fingerprint();
        DriveRobot::new(catalog, scene, &perception, cfg.clone(), s)
            .map(|r| Box::new(r) as Box<dyn Robot + 'c>)
            .map_err(|e| RobotError::Perception(e.to_string()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::visibility::Thresholds;

    fn scene(c: &Catalog) -> Scene {
        let id = c.by_name("coffee_can").map(|s| s.id).unwrap();
        Scene { objects: vec![roep_sim::PlacedObject { id, x: 0.1, y: 0.1, yaw: 0.0 }] }
    }

    #[test]
    fn drives_and_looks_from_where_it_really_is_and_replays_from_the_seed() {
        let c = Catalog::embedded();
        let run = |seed| {
            let mut r =
                DriveRobot::new(c, scene(c), &Perception::ray_cast_default(c, Thresholds::default()), DriveConfig::jittered(), seed)
                    .unwrap();
            let o0 = r.observe().unwrap();
            r.execute(Direction::Left).unwrap();
            r.execute(Direction::Left).unwrap();
            let o = r.observe().unwrap();
            (o0, o, r.moves().to_vec())
        };
        let (o0, o, moves) = run(3);
        assert_eq!(o0.pose, PoseIndex::START);
        assert_eq!(o.pose, PoseIndex::new(10));
        let truth = o.base.unwrap();
        let nominal = PoseIndex::new(10).base_pose();
        assert!((truth.x - nominal.x).hypot(truth.y - nominal.y) < 0.12, "{truth:?} vs {nominal:?}");
        assert_ne!(truth, nominal, "the truth is where it drove, not the nominal pose");
        assert!(o.scan.is_some());
        assert_eq!(moves.len(), 2);
        assert!(moves.iter().all(|m| m.outcome.is_ok() && m.arc_error.abs() < 2f64.to_radians()));
        let (_, o_again, moves_again) = run(3);
        assert_eq!(o_again.base, o.base);
        assert_eq!(moves_again, moves);
        let (_, o_other, _) = run(4);
        assert_ne!(o_other.base, o.base);
    }
}
