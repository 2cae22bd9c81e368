//! `roep ros2 sim`: the simulator as a ROS 2 robot. The omnidirectional base and the LiDAR
//! step at their rates in (scaled) real time; `/cmd_vel` drives the base; odometry, scans,
//! the camera image and ground-truth detections go out, and the scene's ground truth (for
//! tests, never read by the agent) on its own topic.
//!
//! Safety: a `/cmd_vel` older than `cmd_timeout_s` (simulated seconds) reads as zero, every
//! command is clamped to the velocity limits, and an engaged emergency stop brakes the base
//! at once and ignores commands until it is released.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use roep_msgs::{type_names, BoolMsg, Detection2DArray, Header, Image, LaserScan, Odometry, StringMsg, Time, Twist};
use roep_sim::base::{BaseConfig, OmniBase};
use roep_sim::lidar::{Lidar, LidarConfig};
use roep_sim::physics::SceneWorld;
use roep_sim::room::{Room, RoomWorld};
use roep_sim::world::{wrap_angle, BasePose, Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Scene};
use roep_vision::{Detection, RayCastPerception};
use ros2_client::{Publisher, Subscription};
use serde::Serialize;
use serde_json::json;

use crate::detections::to_msg;
use crate::error::Ros2Error;
use crate::node::{Ros2Node, Topic};
use crate::safety::{clamp_twist, EStop};
use crate::topics::Ros2Config;

/// Where the camera image comes from.
pub trait ImageSource {
    /// Row-major `rgb8` pixels of the view from `camera`, `width * height * 3` bytes.
    fn render(&mut self, camera: &Camera, detections: &[Detection]) -> Result<Vec<u8>, String>;
}

/// A cheap stand-in for a rendered view: grey, with each ground-truth detection's box filled
/// in a colour derived from its label. Correctly shaped `rgb8`, at any rate.
pub struct SchematicImage;

impl ImageSource for SchematicImage {
    fn render(&mut self, camera: &Camera, detections: &[Detection]) -> Result<Vec<u8>, String> {
        let (w, h) = (camera.model.width as usize, camera.model.height as usize);
        let mut px = vec![96u8; w * h * 3];
        for d in detections {
            let Some(b) = d.bbox else { continue };
            let hash = d.label.bytes().fold(0x811c_9dc5u32, |h, c| (h ^ c as u32).wrapping_mul(0x0100_0193));
            let colour = [(hash >> 16) as u8 | 0x40, (hash >> 8) as u8 | 0x40, hash as u8 | 0x40];
            let clampx = |v: f32| (v.max(0.0) as usize).min(w);
            let clampy = |v: f32| (v.max(0.0) as usize).min(h);
            for y in clampy(b.y0)..clampy(b.y1) {
                for x in clampx(b.x0)..clampx(b.x1) {
                    px[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&colour);
                }
            }
        }
        Ok(px)
    }
}

/// The scene the simulated robot stands at, and what is true about it.
#[derive(Debug, Clone)]
pub struct SimScene {
    /// The objects on the table.
    pub scene: Scene,
    /// Where it came from, e.g. `seed 3 L3 #0` or a scenario file.
    pub source: String,
    /// The question the scene was made for, published with the ground truth.
    pub question: Option<String>,
    /// The true answer to `question` (`true` for yes).
    pub answer: Option<bool>,
}

/// How the simulator runs: seeds, start jitter, speed, duration and camera.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    /// Seed of the base's slip and drift, the LiDAR noise and the start perturbation.
    pub seed: u64,
    /// Perturb the start by up to 5 cm and 5 degrees.
    pub jitter: bool,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// Stop after this many simulated seconds.
    pub duration: Option<f64>,
    /// Camera intrinsics and image size of the published image and detections.
    pub camera: CameraModel,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions { seed: 0, jitter: true, time_scale: 1.0, duration: None, camera: CameraModel::default() }
    }
}

/// What the robot went through, for logs and tests.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SimStats {
    /// Base integration steps simulated (one per odometry period).
    pub ticks: u64,
    /// Velocity commands taken in from `cmd_vel` (the newest of those that arrived together).
    pub commands: u64,
    /// Commands outside the velocity limits that were clamped.
    pub clamped: u64,
    /// Times the command went stale while the base was commanded to move.
    pub stale_stops: u64,
    /// Times the emergency stop was engaged.
    pub estop_trips: u32,
    /// LiDAR scans published.
    pub scans: u64,
    /// Camera frames (image and detections) published.
    pub frames: u64,
    /// Ticks that started later than one period behind schedule.
    pub late_ticks: u64,
}

/// The simulator as a ROS 2 node: the base, LiDAR and camera of one scene, driven by `cmd_vel`.
pub struct SimNode<'c> {
    node: Ros2Node,
    cfg: Ros2Config,
    opts: SimOptions,
    catalog: &'c Catalog,
    scene: SimScene,
    world: SceneWorld,
    room: RoomWorld,
    base: OmniBase,
    lidar: Lidar,
    perception: RayCastPerception,
    image_source: Box<dyn ImageSource + 'c>,
    cmd_vel: Topic<Subscription<Twist>>,
    estop_sub: Topic<Subscription<BoolMsg>>,
    odom: Topic<Publisher<Odometry>>,
    scan: Topic<Publisher<LaserScan>>,
    image: Topic<Publisher<Image>>,
    detections: Topic<Publisher<Detection2DArray>>,
    ground_truth: Topic<Publisher<StringMsg>>,
    estop: EStop,
    /// The last command and the simulated time it arrived.
    command: Option<(Twist, f64)>,
    stale: bool,
    stats: SimStats,
    tap: Option<Tap<'c>>,
}

/// What [`SimNode::tap`] calls: simulated time and the message.
pub type Tap<'c> = Box<dyn FnMut(f64, Published<'_>) + 'c>;

/// A message the simulator node published or received, handed to its tap ([`SimNode::tap`])
/// with the simulated time: what a recording of the node stores.
#[derive(Debug, Clone, Copy)]
pub enum Published<'a> {
    /// The base's odometry.
    Odometry(&'a Odometry),
    /// A LiDAR scan.
    Scan(&'a LaserScan),
    /// A camera image.
    Image(&'a Image),
    /// The detections of a camera frame.
    Detections(&'a Detection2DArray),
    /// A velocity command received on /cmd_vel (before the node's limits clamp it).
    Command(&'a Twist),
}

fn every(rate_hz: f64, of_hz: f64) -> u64 {
    (rate_hz / of_hz).round().max(1.0) as u64
}

impl<'c> SimNode<'c> {
    /// Validates `cfg` and the time scale (0 < scale <= 10), creates the `roep_sim` node and places the robot at its start pose.
    pub fn new(
        cfg: Ros2Config,
        catalog: &'c Catalog,
        scene: SimScene,
        opts: SimOptions,
        perception: RayCastPerception,
        image_source: Box<dyn ImageSource + 'c>,
    ) -> Result<Self, Ros2Error> {
        cfg.validate()?;
        if !(opts.time_scale > 0.0 && opts.time_scale <= 10.0) {
            return Err(Ros2Error::Config(format!("time scale {} must be in (0, 10]", opts.time_scale)));
        }
        let mut node = Ros2Node::new("roep_sim", &cfg.network)?;
        let (t, q) = (&cfg.topics, &cfg.qos);
        let cmd_vel = node.subscription(&t.cmd_vel, type_names::TWIST, &q.command)?;
        let estop_sub = node.subscription(&t.estop, type_names::BOOL, &q.latched)?;
        let odom = node.publisher(&t.odom, type_names::ODOMETRY, &q.sensor)?;
        let scan = node.publisher(&t.scan, type_names::LASER_SCAN, &q.sensor)?;
        let image = node.publisher(&t.image, type_names::IMAGE, &q.sensor)?;
        let detections = node.publisher(&t.detections, type_names::DETECTION_2D_ARRAY, &q.sensor)?;
        let ground_truth = node.publisher(&t.ground_truth, type_names::STRING, &q.latched)?;

        let base_cfg = BaseConfig { rate_hz: cfg.rates.odom_hz, limits: cfg.limits, ..BaseConfig::default() };
        let lidar_cfg = LidarConfig { rate_hz: cfg.rates.scan_hz, ..LidarConfig::default() };
        let lidar = Lidar::new(lidar_cfg, opts.seed ^ 0x11da).map_err(|e| Ros2Error::Sim(e.to_string()))?;
        let start = start_pose(opts.seed, opts.jitter);
        let base = OmniBase::new(base_cfg, start, opts.seed ^ 0xba5e);
        let world = SceneWorld::new(catalog, &scene.scene);
        let room = RoomWorld::new(&Room::default());
        Ok(SimNode {
            node,
            cfg,
            opts,
            catalog,
            scene,
            world,
            room,
            base,
            lidar,
            perception,
            image_source,
            cmd_vel,
            estop_sub,
            odom,
            scan,
            image,
            detections,
            ground_truth,
            estop: EStop::default(),
            command: None,
            stale: false,
            stats: SimStats::default(),
            tap: None,
        })
    }

    /// Hands every message the node publishes, and every command it receives, to `tap` with the
    /// simulated time (for a recording).
    pub fn tap(&mut self, tap: Tap<'c>) {
        self.tap = Some(tap);
    }

    fn tapped(&mut self, t: f64, p: Published<'_>) {
        if let Some(f) = &mut self.tap {
            f(t, p);
        }
    }

    /// The base's true pose in the world frame (metres, radians), free of odometry drift.
    pub fn true_pose(&self) -> BasePose {
        self.base.true_pose()
    }

    /// What the robot has gone through so far.
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// Runs until `stop` is set or the configured duration has been simulated.
    pub fn run(&mut self, stop: &AtomicBool) -> SimStats {
        let r = self.cfg.rates;
        let per_scan = every(r.odom_hz, r.scan_hz);
        let per_frame = every(r.odom_hz, r.camera_hz);
        let per_truth = every(r.odom_hz, r.ground_truth_hz);
        let period = Duration::from_secs_f64(1.0 / (r.odom_hz * self.opts.time_scale));
        let t0 = Instant::now();
        self.publish_sensors(true, true);
        self.publish_ground_truth();
        let mut k: u64 = 0;
        while !stop.load(Ordering::Relaxed) {
            if self.opts.duration.is_some_and(|d| self.base.time() >= d) {
                break;
            }
            let deadline = t0 + period * (k as u32 + 1).max(1);
            if Instant::now() > deadline + period {
                self.stats.late_ticks += 1;
            }
            loop {
                self.take_commands();
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                self.node.wait(deadline - now);
            }
            self.step();
            k += 1;
            self.publish_sensors(k.is_multiple_of(per_scan), k.is_multiple_of(per_frame));
            if k.is_multiple_of(per_truth) {
                self.publish_ground_truth();
            }
        }
        // Left at rest: nothing should keep moving after the simulator stops.
        self.base.set_command(&Twist::zero());
        self.stats
    }

    fn take_commands(&mut self) {
        let now = self.base.time();
        for m in self.estop_sub.drain() {
            if m.data && !self.estop.engaged() {
                tracing::warn!(t = now, "emergency stop engaged: braking");
                self.base.halt();
            }
            self.estop.update(m.data);
        }
        self.stats.estop_trips = self.estop.trips;
        if let Some(cmd) = self.cmd_vel.latest() {
            self.tapped(now, Published::Command(&cmd));
            self.stats.commands += 1;
            let clamped = clamp_twist(&cmd, &self.cfg.limits);
            if clamped != cmd {
                self.stats.clamped += 1;
            }
            self.command = Some((clamped, now));
            self.stale = false;
        }
    }

    /// The command for this tick after the staleness and e-stop rules.
    fn effective_command(&mut self) -> Twist {
        if self.estop.engaged() {
            return Twist::zero();
        }
        let now = self.base.time();
        match self.command {
            Some((cmd, at)) if now - at <= self.cfg.safety.cmd_timeout_s => cmd,
            Some((cmd, _)) => {
                if !self.stale && !cmd.is_zero() {
                    tracing::warn!(t = now, "no {} for {:.2} s: stopping the base", self.cfg.topics.cmd_vel, self.cfg.safety.cmd_timeout_s);
                    self.stats.stale_stops += 1;
                }
                self.stale = true;
                Twist::zero()
            }
            None => Twist::zero(),
        }
    }

    fn step(&mut self) {
        let cmd = self.effective_command();
        if self.estop.engaged() {
            self.base.halt();
        } else {
            self.base.set_command(&cmd);
        }
        self.base.step();
        self.stats.ticks += 1;
    }

    fn publish_sensors(&mut self, scan: bool, frame: bool) {
        let t = self.base.time();
        let odom = self.base.odometry();
        self.tapped(t, Published::Odometry(&odom));
        self.odom.publish_or_warn(odom);
        let pose = self.base.true_pose();
        if scan {
            let s = self.lidar.scan(&self.world, Some(&self.room), pose, t);
            self.tapped(t, Published::Scan(&s));
            self.scan.publish_or_warn(s);
            self.stats.scans += 1;
        }
        if frame {
            let camera = Camera::at(pose, self.opts.camera);
            let dets = self.perception.detect(self.catalog, &self.scene.scene, &self.world, &camera);
            let header = Header { stamp: Time::from_secs_f64(t), frame_id: "camera_front".into() };
            match self.image_source.render(&camera, &dets) {
                Ok(data) => {
                    let m = camera.model;
                    let image = Image {
                        header: header.clone(),
                        height: m.height,
                        width: m.width,
                        encoding: "rgb8".into(),
                        is_bigendian: 0,
                        step: 3 * m.width,
                        data,
                    };
                    self.tapped(t, Published::Image(&image));
                    self.image.publish_or_warn(image);
                }
                Err(e) => tracing::warn!("camera image: {e}"),
            }
            let msg = to_msg(header, &dets);
            self.tapped(t, Published::Detections(&msg));
            self.detections.publish_or_warn(msg);
            self.stats.frames += 1;
        }
    }

    fn publish_ground_truth(&self) {
        let p = self.base.true_pose();
        let objects: Vec<_> = self
            .scene
            .scene
            .objects
            .iter()
            .map(|o| json!({ "name": self.catalog.get(o.id).name, "x": o.x, "y": o.y, "yaw_deg": o.yaw.to_degrees() }))
            .collect();
        let v = json!({
            "source": self.scene.source,
            "question": self.scene.question,
            "answer": self.scene.answer.map(|a| if a { "yes" } else { "no" }),
            "objects": objects,
            "t": self.base.time(),
            "pose": { "x": p.x, "y": p.y, "theta": p.theta },
            "estop": self.estop.engaged(),
            "stats": self.stats,
        });
        self.ground_truth.publish_or_warn(StringMsg { data: v.to_string() });
    }
}

/// The start pose: pose 0, perturbed by up to 5 cm and 5 degrees from the seed when asked.
fn start_pose(seed: u64, jitter: bool) -> BasePose {
    let nominal = PoseIndex::START.base_pose();
    if !jitter {
        return nominal;
    }
    // SplitMix64 steps: enough for three uniform draws, and stable across rand versions.
    let mut s = seed ^ 0x5eed_5eed;
    let mut u = || {
        s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f32 / (1u64 << 53) as f32 * 2.0 - 1.0
    };
    let (jm, jr) = (0.05, 5f32.to_radians());
    BasePose { x: nominal.x + jm * u(), y: nominal.y + jm * u(), theta: wrap_angle(nominal.theta + jr * u()) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_vision::BBox;

    #[test]
    fn schematic_image_is_rgb8_of_the_camera_size_with_boxes_drawn() {
        let camera = Camera::at(PoseIndex::START.base_pose(), CameraModel { width: 64, height: 48, ..CameraModel::default() });
        let d = Detection { label: "mug".into(), score: 1.0, bbox: Some(BBox::from_corners(10.0, 10.0, 20.0, 20.0)) };
        let off = Detection { label: "eraser".into(), score: 1.0, bbox: Some(BBox::from_corners(-50.0, 40.0, 500.0, 900.0)) };
        let px = SchematicImage.render(&camera, &[d, off]).unwrap();
        assert_eq!(px.len(), 64 * 48 * 3);
        assert_ne!(&px[3 * (15 * 64 + 15)..3 * (15 * 64 + 15) + 3], &[96, 96, 96]);
        assert_eq!(&px[0..3], &[96, 96, 96]);
    }

    #[test]
    fn start_jitter_is_bounded_and_seeded() {
        let n = PoseIndex::START.base_pose();
        assert_eq!(start_pose(3, false), n);
        let a = start_pose(3, true);
        assert_eq!(a, start_pose(3, true));
        assert_ne!(a, start_pose(4, true));
        assert!((a.x - n.x).abs() <= 0.05 && (a.y - n.y).abs() <= 0.05);
    }
}
