//! The closed loop in simulation: base, LiDAR and controller ticking together at the base's
//! rate. The controller sees only `Odometry` and `LaserScan` messages; the true pose is read
//! here for scoring and for the camera, never handed to the controller.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_msgs::{LaserScan, Twist};
use roep_sim::base::{BaseConfig, OmniBase};
use roep_sim::lidar::{Lidar, LidarConfig, LidarError};
use roep_sim::physics::SceneWorld;
use roep_sim::room::{Room, RoomWorld};
use roep_sim::world::{wrap_angle, BasePose, Direction};
use serde::Serialize;

use super::controller::{ControllerConfig, LocomotionController, LocomotionError, MoveSummary, Status};

/// Everything the drive simulation is built from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveConfig {
    /// The simulated omnidirectional base: rate, limits, noise.
    pub base: BaseConfig,
    /// The simulated LiDAR.
    pub lidar: LidarConfig,
    /// The controller: it must tick at the base's rate and stay within its velocity limits.
    pub controller: ControllerConfig,
    /// The room around the table: walls and obstacles the LiDAR sees.
    pub room: Room,
    /// Uniform start perturbation: up to this many metres in x and y ...
    pub start_jitter_m: f32,
    /// ... and up to this many radians of heading.
    pub start_jitter_rad: f32,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            base: BaseConfig::default(),
            lidar: LidarConfig::default(),
            controller: ControllerConfig { limits: BaseConfig::default().limits, ..Default::default() },
            room: Room::default(),
            start_jitter_m: 0.0,
            start_jitter_rad: 0.0,
        }
    }
}

impl DriveConfig {
    /// The default config with the start perturbed by up to 5 cm and 5 degrees.
    pub fn jittered() -> Self {
        DriveConfig { start_jitter_m: 0.05, start_jitter_rad: 5f32.to_radians(), ..Default::default() }
    }

    /// Checks the LiDAR's settings, and that the controller ticks at the base's rate within
    /// the base's velocity limits.
    pub fn validate(&self) -> Result<(), DriveError> {
        self.lidar.validate()?;
        let c = &self.controller;
        if !(self.base.rate_hz > 0.0 && (c.rate_hz - self.base.rate_hz).abs() < 1e-9) {
            return Err(DriveError::Config("controller.rate_hz must equal base.rate_hz (> 0)".into()));
        }
        if c.limits.max_linear > self.base.limits.max_linear || c.limits.max_angular > self.base.limits.max_angular {
            return Err(DriveError::Config("controller limits exceed the base's".into()));
        }
        Ok(())
    }
}

/// Why a driving robot could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// The LiDAR's settings are out of range.
    #[error(transparent)]
    Lidar(#[from] LidarError),
    /// The controller does not fit the base (see [`DriveConfig::validate`]).
    #[error("drive config: {0}")]
    Config(String),
    /// The robot's perception could not be had (a detector or renderer).
    #[error("perception: {0}")]
    Perception(String),
}

/// One tick of a recorded trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// Simulated time after the tick, s.
    pub t: f64,
    /// The base's true pose then.
    pub truth: BasePose,
    /// The command the base ran during the tick.
    pub command: Twist,
}

/// One move, scored against the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MoveRecord {
    /// Which way the robot circled.
    pub direction: Direction,
    /// True pose when the move began.
    pub start: BasePose,
    /// True pose at rest after it.
    pub end: BasePose,
    /// Simulated seconds from the start of the move until the base was at rest.
    pub seconds: f64,
    /// The controller's own account of the move, or why it failed.
    pub outcome: Result<MoveSummary, LocomotionError>,
    /// True arc driven less the commanded step (signed), radians.
    pub arc_error: f64,
    /// True distance to the table centre less the target radius, m.
    pub radius_error: f64,
    /// Bearing of the table centre less the true heading, radians.
    pub heading_error: f64,
}

/// The simulated robot's body and its controller.
pub struct DriveSim {
    cfg: DriveConfig,
    scene: SceneWorld,
    room: RoomWorld,
    base: OmniBase,
    lidar: Lidar,
    controller: LocomotionController,
    ticks_per_scan: u64,
    tick: u64,
    last_scan: Option<LaserScan>,
    /// Test hook: the scanner goes silent from this simulated time on.
    scan_outage_from: Option<f64>,
    recording: bool,
    trajectory: Vec<Sample>,
    scans: Vec<(BasePose, LaserScan)>,
}

/// The table centre in the world (the scene's frame): what scoring compares against.
const TABLE_CENTRE: [f64; 2] = [0.0, 0.0];

impl DriveSim {
    /// A robot at `nominal` perturbed by the config's jitter; all noise from `seed`.
    pub fn new(cfg: DriveConfig, scene: SceneWorld, nominal: BasePose, seed: u64) -> Result<Self, DriveError> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (jm, jr) = (cfg.start_jitter_m, cfg.start_jitter_rad);
        let mut u = |h: f32| if h > 0.0 { rng.gen_range(-h..=h) } else { 0.0 };
        let start = BasePose { x: nominal.x + u(jm), y: nominal.y + u(jm), theta: wrap_angle(nominal.theta + u(jr)) };
        let base = OmniBase::new(cfg.base, start, seed ^ 0xba5e);
        let lidar = Lidar::new(cfg.lidar, seed ^ 0x11da)?;
        let ticks_per_scan = (cfg.base.rate_hz / cfg.lidar.rate_hz).round().max(1.0) as u64;
        let room = RoomWorld::new(&cfg.room);
        let controller = LocomotionController::new(cfg.controller);
        let mut sim = DriveSim {
            cfg,
            scene,
            room,
            base,
            lidar,
            controller,
            ticks_per_scan,
            tick: 0,
            last_scan: None,
            scan_outage_from: None,
            recording: false,
            trajectory: Vec::new(),
            scans: Vec::new(),
        };
        sim.take_scan();
        Ok(sim)
    }

    /// The config it was built from.
    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }

    /// The physics world of the scene on the table (what the LiDAR and camera see).
    pub fn scene(&self) -> &SceneWorld {
        &self.scene
    }

    /// Where the base really is (never shown to the controller).
    pub fn true_pose(&self) -> BasePose {
        self.base.true_pose()
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.base.time()
    }

    /// The latest scan taken.
    pub fn last_scan(&self) -> Option<&LaserScan> {
        self.last_scan.as_ref()
    }

    /// The locomotion controller, for its estimates.
    pub fn controller(&self) -> &LocomotionController {
        &self.controller
    }

    /// Keep every tick's true pose and command, and every scan with the pose it was taken at.
    pub fn record(&mut self, on: bool) {
        self.recording = on;
    }

    /// Whether ticks and scans are being kept ([`DriveSim::record`]).
    pub fn recording(&self) -> bool {
        self.recording
    }

    /// Every tick recorded so far (see [`DriveSim::record`]).
    pub fn trajectory(&self) -> &[Sample] {
        &self.trajectory
    }

    /// Every scan recorded so far, with the true pose it was taken at.
    pub fn recorded_scans(&self) -> &[(BasePose, LaserScan)] {
        &self.scans
    }

    /// The scanner stops publishing from simulated time `t` on (a cable, a driver crash).
    pub fn fail_scanner_at(&mut self, t: f64) {
        self.scan_outage_from = Some(t);
    }

    /// Drives one move and waits for the base to come to rest.
    pub fn run_move(&mut self, direction: Direction) -> MoveRecord {
        let start = self.base.true_pose();
        let t0 = self.time();
        self.controller.on_odometry(&self.base.odometry());
        self.controller.start(direction);
        // The controller's own timeout ends every move; this bound only guards the loop.
        let max_ticks = ((self.cfg.controller.timeout + 2.0) * self.cfg.base.rate_hz) as u64;
        let mut outcome = Err(LocomotionError::Timeout { elapsed_s: 0.0, angle_left_deg: f64::NAN });
        for _ in 0..max_ticks {
            let (cmd, status) = self.tick();
            match status {
                Status::Active => {}
                Status::Done(s) => {
                    outcome = Ok(s);
                    break;
                }
                Status::Failed(e) => {
                    outcome = Err(e);
                    break;
                }
            }
            debug_assert!(self.cfg.controller.limits.admits(&cmd));
            tracing::trace!(t = self.time(), ?cmd, errors = ?self.controller.errors(), "locomotion tick");
        }
        self.settle();
        let end = self.base.true_pose();
        let (a0, a1) = (azimuth(start), azimuth(end));
        let step = direction.sign() as f64 * self.cfg.controller.step;
        let (ex, ey) = (end.x as f64 - TABLE_CENTRE[0], end.y as f64 - TABLE_CENTRE[1]);
        MoveRecord {
            direction,
            start,
            end,
            seconds: self.time() - t0,
            outcome,
            arc_error: wrap(a1 - a0 - step),
            radius_error: ex.hypot(ey) - self.cfg.controller.radius,
            heading_error: wrap((-ey).atan2(-ex) - end.theta as f64),
        }
    }

    /// Zero command until the base is at rest (its acceleration limit brakes it).
    fn settle(&mut self) {
        self.base.set_command(&Twist::zero());
        for _ in 0..(2.0 * self.cfg.base.rate_hz) as u64 {
            if self.base.velocity().is_zero() {
                break;
            }
            self.advance(Twist::zero());
        }
    }

    /// One control tick: odometry (and a scan when due) in, a command out, physics on.
    fn tick(&mut self) -> (Twist, Status) {
        self.controller.on_odometry(&self.base.odometry());
        if self.tick.is_multiple_of(self.ticks_per_scan) && self.tick > 0 {
            if let Some(scan) = self.take_scan() {
                self.controller.on_scan(&scan);
            }
        }
        let (cmd, status) = self.controller.command();
        self.advance(cmd);
        (cmd, status)
    }

    fn advance(&mut self, cmd: Twist) {
        self.base.set_command(&cmd);
        self.base.step();
        self.tick += 1;
        if self.recording {
            self.trajectory.push(Sample { t: self.time(), truth: self.base.true_pose(), command: cmd });
        }
    }

    fn take_scan(&mut self) -> Option<LaserScan> {
        let t = self.time();
        if self.scan_outage_from.is_some_and(|from| t >= from) {
            return None;
        }
        let pose = self.base.true_pose();
        let scan = self.lidar.scan(&self.scene, Some(&self.room), pose, t);
        if self.recording {
            self.scans.push((pose, scan.clone()));
        }
        self.last_scan = Some(scan.clone());
        Some(scan)
    }
}

fn azimuth(p: BasePose) -> f64 {
    (p.y as f64 - TABLE_CENTRE[1]).atan2(p.x as f64 - TABLE_CENTRE[0])
}

fn wrap(a: f64) -> f64 {
    let (pi, tau) = (std::f64::consts::PI, std::f64::consts::TAU);
    (a + pi).rem_euclid(tau) - pi
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::room::Obstacle;
    use roep_sim::world::PoseIndex;
    use roep_sim::{Catalog, Scene};

    fn sim(cfg: DriveConfig, start: PoseIndex, seed: u64) -> DriveSim {
        DriveSim::new(cfg, SceneWorld::new(Catalog::embedded(), &Scene::default()), start.base_pose(), seed).unwrap()
    }

    /// 1 cm range noise, 5% slip, start within 5 cm and 5 degrees, the table 1 m from the
    /// odometry origin and in a different odometry direction for each start pose.
    #[test]
    fn closed_loop_moves_land_within_tolerance_under_noise() {
        let cfg = DriveConfig::jittered();
        assert_eq!(cfg.lidar.range_sigma, 0.01);
        assert_eq!(cfg.base.noise.slip, 0.05);
        let mut worst = [0.0f64; 4];
        for (seed, start) in [(1, 0), (2, 3), (3, 7), (4, 10)] {
            let mut s = sim(cfg.clone(), PoseIndex::new(start), seed);
            for d in [Direction::Left, Direction::Left, Direction::Right, Direction::Left] {
                let m = s.run_move(d);
                assert!(m.outcome.is_ok(), "seed {seed}: {:?}", m.outcome);
                for (w, v) in worst.iter_mut().zip([m.arc_error.to_degrees(), m.radius_error, m.heading_error.to_degrees(), m.seconds]) {
                    *w = w.max(v.abs());
                }
            }
        }
        let [arc, radius, heading, secs] = worst;
        assert!(arc < 1.5 && radius < 0.03 && heading < 2.0 && secs < 8.0, "worst {worst:?}");
    }

    #[test]
    fn commands_never_exceed_the_limits() {
        let mut s = sim(DriveConfig::jittered(), PoseIndex::START, 9);
        s.record(true);
        for d in [Direction::Right, Direction::Right, Direction::Left] {
            assert!(s.run_move(d).outcome.is_ok());
        }
        let l = s.config().controller.limits;
        let dt = 1.0 / s.config().base.rate_hz;
        let tr = s.trajectory();
        assert!(tr.len() > 300);
        let mut peak = 0.0f64;
        for w in tr.windows(2) {
            let (a, b) = (w[0].command, w[1].command);
            assert!(l.admits(&b), "{b:?}");
            let dl = (b.linear.x - a.linear.x).hypot(b.linear.y - a.linear.y);
            // Braking to zero is the base's job (its own acceleration limit); the controller
            // ramps every other change.
            if !b.is_zero() {
                assert!(dl <= l.max_linear_accel * dt + 1e-9, "{a:?} -> {b:?}");
                assert!((b.angular.z - a.angular.z).abs() <= l.max_angular_accel * dt + 1e-9);
            }
            peak = peak.max(b.linear.x.hypot(b.linear.y));
        }
        assert!(peak > 0.2, "the controller does cruise ({peak} m/s)");
    }

    #[test]
    fn the_base_stops_within_200_ms_of_the_last_scan() {
        let mut s = sim(DriveConfig::jittered(), PoseIndex::START, 11);
        s.record(true);
        let t_fail = s.time() + 1.05;
        s.fail_scanner_at(t_fail);
        let m = s.run_move(Direction::Left);
        assert!(matches!(m.outcome, Err(LocomotionError::ScanTimeout { .. })), "{:?}", m.outcome);
        let last_scan = s.recorded_scans().last().map(|(_, sc)| sc.header.stamp.as_secs_f64()).unwrap();
        assert!(last_scan < t_fail && last_scan > t_fail - 0.11);
        let late: Vec<_> = s.trajectory().iter().filter(|x| x.t > last_scan + 0.2).collect();
        assert!(!late.is_empty());
        assert!(late.iter().all(|x| x.command.is_zero()), "commands after the last scan + 200 ms");
        // It was moving when the scans stopped.
        assert!(s.trajectory().iter().any(|x| x.t < last_scan && x.command.linear.x.hypot(x.command.linear.y) > 0.1));
    }

    #[test]
    fn an_obstacle_in_the_way_stops_the_move() {
        // Pose 0 is (0, -1); rotate_right heads anticlockwise towards (0.5, -0.87).
        let cfg = DriveConfig {
            room: Room::default().with_obstacle(Obstacle { x: 0.40, y: -1.05, radius: 0.08, height: 0.5 }),
            ..DriveConfig::jittered()
        };
        let mut s = sim(cfg, PoseIndex::START, 12);
        let m = s.run_move(Direction::Right);
        match m.outcome {
            Err(LocomotionError::Obstacle { range, safety, .. }) => assert!(range < safety),
            other => panic!("expected an obstacle stop, got {other:?}"),
        }
        let (ox, oy) = (0.40f32, -1.05f32);
        let gap = (m.end.x - ox).hypot(m.end.y - oy) - 0.08;
        assert!(gap > 0.2, "stopped {gap} m from the obstacle's face");
    }

    #[test]
    fn a_bare_room_without_a_table_fails_to_start() {
        let mut s = sim(DriveConfig::jittered(), PoseIndex::START, 13);
        // Far from the table nothing leg-like is in view: teleport the robot by building it there.
        let far = BasePose { x: -2.0, y: 2.0, theta: 2.4 };
        s = DriveSim::new(s.config().clone(), SceneWorld::new(Catalog::embedded(), &Scene::default()), far, 13).unwrap();
        let m = s.run_move(Direction::Left);
        assert!(matches!(m.outcome, Err(LocomotionError::TableNotFound { .. })), "{:?}", m.outcome);
        assert!((m.end.x - m.start.x).abs() < 1e-6 && (m.end.y - m.start.y).abs() < 1e-6);
    }
}
