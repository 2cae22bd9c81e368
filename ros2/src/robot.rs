//! A ROS 2 robot behind roep's [`Robot`] interface.
//!
//! Moves run the LiDAR locomotion controller closed-loop on `/scan` and `/odom`, publishing
//! `/cmd_vel` on every odometry message (the controller's tick), until the controller reports
//! the move done or failed. An engaged emergency stop, or a scan or odometry topic gone quiet
//! for longer than its timeout, commands zero at once and fails the move.
//!
//! Perception is read from a `vision_msgs/Detection2DArray` topic. An observation only
//! accepts detections stamped at or after the odometry stamp at which the base came to rest,
//! so a view is never one from before the move. (No image detector is trained yet, so the
//! simulator publishes ground-truth detections; on a real robot a detector node does.)

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use roep_agent::locomotion::{ControllerConfig, LocomotionController, MoveSummary, Status};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_msgs::{type_names, BoolMsg, Detection2DArray, LaserScan, Odometry, Time, Twist};
use roep_sim::world::{Direction, PoseIndex};
use ros2_client::{Publisher, Subscription};

use crate::detections::from_msg;
use crate::error::Ros2Error;
use crate::node::{Ros2Node, Topic};
use crate::safety::{clamp_twist, EStop, Watchdog};
use crate::topics::Ros2Config;

/// Odometry kept to look up the pose a scan was captured at.
const ODOM_HISTORY: usize = 256;

/// New sensor data from one wake-up.
#[derive(Debug, Default)]
struct Inbound {
    odoms: Vec<Odometry>,
    scans: Vec<LaserScan>,
}

/// The agent's side of the robot: drives the base over `/cmd_vel` and observes through ROS 2 topics.
pub struct Ros2Robot {
    node: Ros2Node,
    cfg: Ros2Config,
    controller: LocomotionController,
    cmd_vel: Topic<Publisher<Twist>>,
    scan: Topic<Subscription<LaserScan>>,
    odom: Topic<Subscription<Odometry>>,
    detections: Topic<Subscription<Detection2DArray>>,
    estop_sub: Topic<Subscription<BoolMsg>>,
    clock: Instant,
    estop: EStop,
    scan_watch: Watchdog,
    odom_watch: Watchdog,
    odom_history: VecDeque<Odometry>,
    last_scan: Option<LaserScan>,
    last_detections: Option<(Detection2DArray, f64)>,
    pose: PoseIndex,
    /// Detections must be stamped at or after this (the end of the last move).
    fresh_after: Option<Time>,
    commands_sent: u64,
    last_move: Option<MoveSummary>,
    shutdown: Option<Arc<AtomicBool>>,
}

impl Ros2Robot {
    /// Validates `cfg` and creates the `roep_agent` node with its command, sensor, detection and e-stop endpoints.
    pub fn new(cfg: Ros2Config) -> Result<Self, Ros2Error> {
        cfg.validate()?;
        let mut node = Ros2Node::new("roep_agent", &cfg.network)?;
        let t = &cfg.topics;
        let q = &cfg.qos;
        let cmd_vel = node.publisher(&t.cmd_vel, type_names::TWIST, &q.command)?;
        let scan = node.subscription(&t.scan, type_names::LASER_SCAN, &q.sensor)?;
        let odom = node.subscription(&t.odom, type_names::ODOMETRY, &q.sensor)?;
        let detections = node.subscription(&t.detections, type_names::DETECTION_2D_ARRAY, &q.sensor)?;
        let estop_sub = node.subscription(&t.estop, type_names::BOOL, &q.latched)?;
        let controller = LocomotionController::new(controller_config(&cfg));
        let s = cfg.safety;
        Ok(Ros2Robot {
            node,
            controller,
            cmd_vel,
            scan,
            odom,
            detections,
            estop_sub,
            clock: Instant::now(),
            estop: EStop::default(),
            scan_watch: Watchdog::new(s.scan_timeout_s, 0.0),
            odom_watch: Watchdog::new(s.odom_timeout_s, 0.0),
            odom_history: VecDeque::new(),
            last_scan: None,
            last_detections: None,
            pose: PoseIndex::START,
            fresh_after: None,
            commands_sent: 0,
            last_move: None,
            shutdown: None,
            cfg,
        })
    }

    /// The node, for the agent's own topics (question, answer, ...), which wake the same poll.
    pub fn node_mut(&mut self) -> &mut Ros2Node {
        &mut self.node
    }

    /// A flag that, once set, stops any move in progress (commanding zero) and refuses new ones.
    pub fn set_shutdown(&mut self, flag: Arc<AtomicBool>) {
        self.shutdown = Some(flag);
    }

    /// The configuration the robot was created with.
    pub fn config(&self) -> &Ros2Config {
        &self.cfg
    }

    /// The pose on the circle the robot believes it is at: the start pose, advanced by each successful move.
    pub fn pose(&self) -> PoseIndex {
        self.pose
    }

    /// Whether the emergency stop is engaged, as last heard on the e-stop topic.
    pub fn estopped(&self) -> bool {
        self.estop.engaged()
    }

    /// Number of velocity commands sent on the `cmd_vel` topic so far, zero commands included.
    pub fn commands_sent(&self) -> u64 {
        self.commands_sent
    }

    /// The controller's summary of the last successful move, if any.
    pub fn last_move(&self) -> Option<&MoveSummary> {
        self.last_move.as_ref()
    }

    /// The newest odometry message received, if any.
    pub fn last_odometry(&self) -> Option<&Odometry> {
        self.odom_history.back()
    }

    /// Wall seconds since the robot was created.
    fn now(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    /// Waits up to `timeout` for data and takes in everything that arrived.
    pub fn spin(&mut self, timeout: Duration) {
        let _ = self.pump(timeout);
    }

    fn pump(&mut self, timeout: Duration) -> Inbound {
        if !timeout.is_zero() {
            self.node.wait(timeout);
        }
        let now = self.now();
        for m in self.estop_sub.drain() {
            if m.data && !self.estop.engaged() {
                tracing::warn!("emergency stop engaged");
                // Zero first, bookkeeping after: the stop must not wait for anything.
                self.send_zero();
            }
            self.estop.update(m.data);
        }
        let odoms = self.odom.drain();
        if !odoms.is_empty() {
            self.odom_watch.feed(now);
        }
        for o in &odoms {
            if self.odom_history.len() == ODOM_HISTORY {
                self.odom_history.pop_front();
            }
            self.odom_history.push_back(o.clone());
        }
        let scans = self.scan.drain();
        if let Some(s) = scans.last() {
            self.scan_watch.feed(now);
            self.last_scan = Some(s.clone());
        }
        if let Some(d) = self.detections.drain().pop() {
            self.last_detections = Some((d, now));
        }
        Inbound { odoms, scans }
    }

    fn send(&mut self, cmd: &Twist) {
        let c = clamp_twist(cmd, &self.cfg.limits);
        self.cmd_vel.publish_or_warn(c);
        self.commands_sent += 1;
    }

    fn send_zero(&mut self) {
        self.send(&Twist::zero());
    }

    /// The newest odometry at or before `stamp`.
    fn odom_at(&self, stamp: Time) -> Option<&Odometry> {
        self.odom_history.iter().rev().find(|o| o.header.stamp <= stamp)
    }

    /// Why the base may not move now, if it may not.
    fn blocked(&self, now: f64) -> Option<String> {
        if self.shutdown.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)) {
            return Some("shutting down".into());
        }
        if self.estop.engaged() {
            return Some(format!("emergency stop engaged on {}", self.cfg.topics.estop));
        }
        if self.scan_watch.stale(now) {
            return Some(format!(
                "no scan on {} for {:.2} s (limit {:.2} s)",
                self.cfg.topics.scan,
                self.scan_watch.silent(now),
                self.scan_watch.limit
            ));
        }
        if self.odom_watch.stale(now) {
            return Some(format!(
                "no odometry on {} for {:.2} s (limit {:.2} s)",
                self.cfg.topics.odom,
                self.odom_watch.silent(now),
                self.odom_watch.limit
            ));
        }
        None
    }

    /// Runs one move to its end; the base has been commanded to zero whatever the outcome.
    fn drive(&mut self, direction: Direction) -> Result<MoveSummary, String> {
        // Let a first scan and odometry arrive when the robot has only just been connected.
        let connect_until = self.now() + 2.0 * self.cfg.safety.scan_timeout_s.max(self.cfg.safety.odom_timeout_s);
        while self.odom_history.is_empty() || self.last_scan.is_none() {
            if self.now() > connect_until {
                break;
            }
            self.spin(Duration::from_millis(10));
        }
        self.spin(Duration::ZERO);
        if let Some(why) = self.blocked(self.now()) {
            self.send_zero();
            return Err(why);
        }
        let Some(start) = self.odom_history.back().cloned() else {
            return Err(format!("no odometry on {}", self.cfg.topics.odom));
        };
        self.controller.on_odometry(&start);
        self.controller.start(direction);
        // The controller's own timeout (in odometry time) ends a move; this guards the wall clock.
        let deadline = self.now() + self.controller.config().timeout + 5.0;
        let mut pending: Vec<LaserScan> = Vec::new();
        loop {
            let inbound = self.pump(Duration::from_millis(10));
            if let Some(why) = self.blocked(self.now()) {
                self.send_zero();
                return Err(why);
            }
            pending.extend(inbound.scans);
            pending.sort_by_key(|s| s.header.stamp);
            for o in &inbound.odoms {
                // Scans captured up to this odometry go in first, each at the pose it was taken at.
                let due: Vec<LaserScan> = pending.iter().filter(|s| s.header.stamp <= o.header.stamp).cloned().collect();
                pending.retain(|s| s.header.stamp > o.header.stamp);
                for s in &due {
                    let at = self.odom_at(s.header.stamp).cloned().unwrap_or_else(|| o.clone());
                    self.controller.on_odometry(&at);
                    self.controller.on_scan(s);
                }
                self.controller.on_odometry(o);
                let (cmd, status) = self.controller.command();
                self.send(&cmd);
                match status {
                    Status::Active => {}
                    Status::Done(s) => return Ok(s),
                    Status::Failed(e) => {
                        self.send_zero();
                        return Err(e.to_string());
                    }
                }
            }
            if self.now() > deadline {
                self.send_zero();
                return Err("the move did not finish in time (wall clock)".into());
            }
        }
    }

    /// Commands zero until odometry shows the base at rest (or 2 s pass), and returns the
    /// odometry stamp at rest.
    fn settle(&mut self) -> Option<Time> {
        let until = self.now() + 2.0;
        let mut still = 0;
        while self.now() < until {
            let inbound = self.pump(Duration::from_millis(10));
            for o in &inbound.odoms {
                self.send_zero();
                let t = o.twist.twist;
                // A gyro bias leaves a small yaw rate in odometry at rest.
                let at_rest = t.linear.x.hypot(t.linear.y) < 5e-3 && t.angular.z.abs() < 2e-2;
                still = if at_rest { still + 1 } else { 0 };
                if still >= 3 {
                    return Some(o.header.stamp);
                }
            }
        }
        self.send_zero();
        self.odom_history.back().map(|o| o.header.stamp)
    }
}

impl Drop for Ros2Robot {
    /// The last word to the base is zero, however the agent ends.
    fn drop(&mut self) {
        self.send_zero();
    }
}

/// The controller, ticked on odometry and limited to the configured velocities.
pub fn controller_config(cfg: &Ros2Config) -> ControllerConfig {
    ControllerConfig {
        limits: cfg.limits,
        rate_hz: cfg.rates.odom_hz,
        scan_timeout: cfg.safety.scan_timeout_s,
        ..ControllerConfig::default()
    }
}

impl Robot for Ros2Robot {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let started = self.now();
        let limit = self.cfg.safety.detections_timeout_s;
        self.spin(Duration::ZERO);
        // Before any move: a view taken after now (by odometry time, or by arrival).
        let after = self.fresh_after.or_else(|| self.odom_history.back().map(|o| o.header.stamp));
        loop {
            if let Some((msg, received)) = &self.last_detections {
                let fresh = match after {
                    Some(t) => msg.header.stamp >= t,
                    None => *received >= started,
                };
                if fresh {
                    return Ok(Observation {
                        pose: self.pose,
                        detections: from_msg(msg),
                        base: None,
                        scan: self.last_scan.clone(),
                        image_path: None,
                        features: None,
                        frame: None,
                    });
                }
            }
            if self.now() - started > limit {
                let since = after.map(|t| format!(" stamped at or after {:.3} s", t.as_secs_f64())).unwrap_or_default();
                return Err(RobotError::Perception(format!(
                    "no detections{since} on {} within {limit:.1} s (is a detector or `roep ros2 sim` publishing?)",
                    self.cfg.topics.detections
                )));
            }
            self.spin(Duration::from_millis(10));
        }
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let t0 = self.now();
        let outcome = self.drive(direction);
        let at_rest = self.settle();
        self.fresh_after = at_rest.or(self.fresh_after);
        let seconds = self.now() - t0;
        match outcome {
            Ok(summary) => {
                tracing::info!(?direction, arc_deg = summary.arc.to_degrees(), seconds, "move done");
                self.last_move = Some(summary);
                self.pose = self.pose.after(direction);
                Ok(MoveReport { direction, pose: self.pose, seconds, accuracy: None, motion: None })
            }
            Err(reason) => {
                tracing::warn!(?direction, "move failed: {reason}");
                Err(RobotError::MoveFailed { direction, reason })
            }
        }
    }
}
