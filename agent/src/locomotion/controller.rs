//! The LiDAR-based locomotion controller of appendix A: circles the table by one step
//! (30 degrees) at the robot radius while facing the centre, from scans and odometry only.
//!
//! The table is tracked in the odometry frame: each scan's fit (centre, leg-pattern angle) is
//! carried into `odom` with the odometry pose at that instant and blended into the track
//! (gain `track_gain`). Slip makes the table drift slowly in `odom`; the blend follows it.
//! Between scans the controller runs at the odometry rate on (odometry pose - tracked table).
//!
//! The arc is measured against the legs, not the odometry: the robot's azimuth about the
//! tracked centre, less the tracked leg-pattern angle, is drift-free. A move ends when the
//! azimuth is `step` from where it started, the distance to the centre is `radius` and the
//! heading points at the centre, all within tolerance.

use roep_msgs::{LaserScan, Odometry, Twist};
use roep_sim::base::BaseLimits;
use roep_sim::world::{Direction, POSE_STEP, ROBOT_RADIUS};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

use super::estimator::{estimate_table, EstimateError, EstimatorConfig, TableEstimate, TableModel};

/// How close to its target a move must end to be done.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerance {
    /// Arc angle, radians.
    pub angle: f64,
    /// Distance to the centre, m.
    pub radius: f64,
    /// Heading off the centre, radians.
    pub heading: f64,
}

/// The controller's tuning, and what it assumes of the base and the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControllerConfig {
    /// Limits the commands respect (velocity and, between consecutive commands, acceleration).
    pub limits: BaseLimits,
    /// Rate the controller is ticked at (the odometry rate), Hz.
    pub rate_hz: f64,
    /// The circle to drive on, m.
    pub radius: f64,
    /// One move's arc, radians.
    pub step: f64,
    /// Tangential cruise speed, m/s (below `limits.max_linear`).
    pub cruise: f64,
    /// Deceleration planned for stopping, m/s^2 (below `limits.max_linear_accel`).
    pub brake: f64,
    /// When a move is done.
    pub tolerance: Tolerance,
    /// Simulated seconds a move may take.
    pub timeout: f64,
    /// Stop when no scan has arrived for this long, s.
    pub scan_timeout: f64,
    /// Stop when any return is nearer than this (from the scanner), m.
    pub safety_distance: f64,
    /// Scans averaged before moving off.
    pub acquire_scans: usize,
    /// How long scans without a table fit are retried before the move fails, s.
    pub acquire_timeout: f64,
    /// Weight of each scan's fit when blended into the table track (1: the latest fit alone).
    pub track_gain: f64,
    /// Gain from the arc left (m along the circle) to tangential speed, 1/s: the proportional
    /// approach that ends the braking profile.
    pub k_arc: f64,
    /// Gain from the radius error to radial speed, 1/s (the speed clamped to 0.1 m/s).
    pub k_radius: f64,
    /// Gain from the heading error to turn rate, 1/s, on top of the turn that follows the arc.
    pub k_heading: f64,
    /// The table the estimator looks for.
    pub table: TableModel,
    /// The table estimator's settings.
    pub estimator: EstimatorConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            limits: BaseLimits::default(),
            rate_hz: 100.0,
            radius: ROBOT_RADIUS as f64,
            step: POSE_STEP as f64,
            cruise: 0.30,
            brake: 0.35,
            tolerance: Tolerance { angle: 0.3f64.to_radians(), radius: 0.005, heading: 0.5f64.to_radians() },
            timeout: 10.0,
            scan_timeout: 0.15,
            safety_distance: 0.35,
            acquire_scans: 3,
            acquire_timeout: 1.0,
            track_gain: 0.3,
            k_arc: 2.0,
            k_radius: 2.0,
            k_heading: 3.0,
            table: TableModel::default(),
            estimator: EstimatorConfig::default(),
        }
    }
}

/// Why a move failed. The base has been commanded to stop in every case.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize)]
pub enum LocomotionError {
    /// No scan at the start of the move gave a table fit within `acquire_timeout`.
    #[error("no table in the scan at the start of the move: {reason}")]
    TableNotFound {
        /// The estimator's last error.
        reason: String,
    },
    /// The table track was lost while driving.
    #[error("lost the table during the move: {reason}")]
    LostTable {
        /// Why the track is gone.
        reason: String,
    },
    /// No scan arrived for longer than `scan_timeout`.
    #[error("no scan for {silent_s:.3} s (limit {limit_s:.3} s)")]
    ScanTimeout {
        /// Seconds since the last scan (or since the move started, without one).
        silent_s: f64,
        /// The limit, s.
        limit_s: f64,
    },
    /// A return nearer than `safety_distance`.
    #[error("obstacle at {range:.2} m, bearing {bearing_deg:.0} deg (safety distance {safety:.2} m)")]
    Obstacle {
        /// Range of the nearest return, m.
        range: f64,
        /// Its bearing in the scanner frame, degrees.
        bearing_deg: f64,
        /// The safety distance, m.
        safety: f64,
    },
    /// The move took longer than `timeout`.
    #[error("move timed out after {elapsed_s:.1} s with {angle_left_deg:.1} deg of arc left")]
    Timeout {
        /// Seconds since the move started.
        elapsed_s: f64,
        /// Arc still to drive by the controller's estimate, degrees (the whole step if the table
        /// was never acquired).
        angle_left_deg: f64,
    },
    /// A command was asked for with no move started.
    #[error("no move in progress")]
    Idle,
}

/// How a finished move ended, by the controller's own estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MoveSummary {
    /// Which way the robot circled.
    pub direction: Direction,
    /// Seconds from the start of the move until it was within tolerance, by odometry time.
    pub seconds: f64,
    /// Estimated arc driven, radians (signed, anticlockwise positive).
    pub arc: f64,
    /// Estimated distance to the table centre at the end, m.
    pub radius: f64,
    /// Estimated bearing of the table centre less the heading at the end, radians.
    pub heading_error: f64,
}

/// What the controller wants now.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Still moving (or acquiring the table before moving).
    Active,
    /// The move ended within tolerance; the command is zero.
    Done(MoveSummary),
    /// The move failed; the command is zero.
    Failed(LocomotionError),
}

#[derive(Debug, Clone, Copy)]
struct Track {
    centre: [f64; 2],
    /// Leg-pattern angle in odom, unwrapped.
    pattern: f64,
}

#[derive(Debug, Clone)]
enum Phase {
    Idle,
    Acquire { sum: [f64; 2], pattern: Vec<f64>, n: usize },
    Drive { target: f64, start_azimuth: f64 },
    Finished,
}

/// The controller. Feed it every odometry message and scan, ask for a command each tick.
pub struct LocomotionController {
    cfg: ControllerConfig,
    phase: Phase,
    direction: Direction,
    started: f64,
    now: f64,
    odom: [f64; 3],
    last_scan: Option<f64>,
    track: Option<Track>,
    last_fit: Option<TableEstimate>,
    last_cmd: [f64; 3],
    failure: Option<LocomotionError>,
    done: Option<MoveSummary>,
    errors: Option<[f64; 3]>,
    acquire_error: Option<String>,
}

impl LocomotionController {
    /// A controller with no move in progress.
    pub fn new(cfg: ControllerConfig) -> Self {
        LocomotionController {
            cfg,
            phase: Phase::Idle,
            direction: Direction::Right,
            started: 0.0,
            now: 0.0,
            odom: [0.0; 3],
            last_scan: None,
            track: None,
            last_fit: None,
            last_cmd: [0.0; 3],
            failure: None,
            done: None,
            errors: None,
            acquire_error: None,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Begins a move at the current odometry time. The table track is re-acquired from scans.
    pub fn start(&mut self, direction: Direction) {
        self.direction = direction;
        self.started = self.now;
        self.phase = Phase::Acquire { sum: [0.0; 2], pattern: Vec::new(), n: 0 };
        self.track = None;
        self.failure = None;
        self.done = None;
        self.errors = None;
        self.acquire_error = None;
        self.last_scan = None;
    }

    /// The remaining (arc, radius, heading) errors by the controller's estimate, while driving.
    pub fn errors(&self) -> Option<[f64; 3]> {
        self.errors
    }

    /// The latest scan's table fit, in the scanner frame.
    pub fn last_fit(&self) -> Option<&TableEstimate> {
        self.last_fit.as_ref()
    }

    /// The tracked table centre in the odometry frame.
    pub fn table_in_odom(&self) -> Option<[f64; 2]> {
        self.track.map(|t| t.centre)
    }

    /// Takes an odometry message: the controller's clock and its pose in `odom`.
    pub fn on_odometry(&mut self, odom: &Odometry) {
        let p = odom.pose.pose;
        self.now = odom.header.stamp.as_secs_f64();
        self.odom = [p.position.x, p.position.y, p.orientation.yaw()];
    }

    /// Takes a scan, captured at the pose of the latest odometry message.
    pub fn on_scan(&mut self, scan: &LaserScan) {
        if matches!(self.phase, Phase::Idle | Phase::Finished) {
            return;
        }
        self.last_scan = Some(scan.header.stamp.as_secs_f64());
        if let Some((range, bearing)) = nearest_return(scan) {
            if range < self.cfg.safety_distance {
                self.fail(LocomotionError::Obstacle { range, bearing_deg: bearing.to_degrees(), safety: self.cfg.safety_distance });
                return;
            }
        }
        let prior = self.track.map(|t| self.odom_to_base(t.centre));
        let fit = match estimate_table(scan, &self.cfg.table, &self.cfg.estimator, prior) {
            Ok(f) => f,
            Err(e) => {
                self.on_fit_error(e);
                return;
            }
        };
        let centre = self.base_to_odom(fit.centre);
        let pattern = fit.pattern + self.odom[2];
        let spacing = TAU / self.cfg.table.leg_count.max(1) as f64;
        self.last_fit = Some(fit);
        match &mut self.phase {
            Phase::Acquire { sum, pattern: ps, n } => {
                sum[0] += centre[0];
                sum[1] += centre[1];
                ps.push(pattern);
                *n += 1;
                if *n >= self.cfg.acquire_scans.max(1) {
                    let c = [sum[0] / *n as f64, sum[1] / *n as f64];
                    let p = circular_mean_mod(ps, spacing);
                    self.track = Some(Track { centre: c, pattern: p });
                    let az = self.azimuth(c, p);
                    let target = az + self.direction.sign() as f64 * self.cfg.step;
                    self.phase = Phase::Drive { target, start_azimuth: az };
                }
            }
            Phase::Drive { .. } => {
                if let Some(t) = &mut self.track {
                    let g = self.cfg.track_gain;
                    t.centre[0] += g * (centre[0] - t.centre[0]);
                    t.centre[1] += g * (centre[1] - t.centre[1]);
                    t.pattern += g * wrap_mod(pattern - t.pattern, spacing);
                }
            }
            Phase::Idle | Phase::Finished => {}
        }
    }

    /// The command for this tick and the move's status. Call after the tick's odometry (and
    /// scan, when one arrived).
    pub fn command(&mut self) -> (Twist, Status) {
        if let Some(e) = self.failure.clone() {
            return (self.stop(), Status::Failed(e));
        }
        match self.phase.clone() {
            Phase::Idle => return (self.stop(), Status::Failed(LocomotionError::Idle)),
            Phase::Finished => {
                let status = match self.done {
                    Some(s) => Status::Done(s),
                    None => Status::Failed(LocomotionError::Idle),
                };
                return (self.stop(), status);
            }
            _ => {}
        }
        let since_scan = self.now - self.last_scan.unwrap_or(self.started);
        if since_scan > self.cfg.scan_timeout {
            self.fail(LocomotionError::ScanTimeout { silent_s: since_scan, limit_s: self.cfg.scan_timeout });
            return self.command();
        }
        let elapsed = self.now - self.started;
        let (target, start_azimuth) = match self.phase {
            Phase::Drive { target, start_azimuth } => (target, start_azimuth),
            _ => {
                if let (Some(reason), true) = (&self.acquire_error, elapsed > self.cfg.acquire_timeout) {
                    let reason = reason.clone();
                    self.fail(LocomotionError::TableNotFound { reason });
                    return self.command();
                }
                if elapsed > self.cfg.timeout {
                    self.fail(LocomotionError::Timeout { elapsed_s: elapsed, angle_left_deg: self.cfg.step.to_degrees() });
                    return self.command();
                }
                return (self.stop(), Status::Active);
            }
        };
        let Some(track) = self.track else {
            self.fail(LocomotionError::LostTable { reason: "no track".into() });
            return self.command();
        };
        let [x, y, th] = self.odom;
        let d = [x - track.centre[0], y - track.centre[1]];
        let rho = d[0].hypot(d[1]).max(1e-6);
        let (ur, ut) = ([d[0] / rho, d[1] / rho], [-d[1] / rho, d[0] / rho]);
        let e_arc = wrap(target - self.azimuth(track.centre, track.pattern));
        let e_rad = self.cfg.radius - rho;
        let e_head = wrap(f64::atan2(-d[1], -d[0]) - th);
        self.errors = Some([e_arc, e_rad, e_head]);
        let tol = self.cfg.tolerance;
        if e_arc.abs() < tol.angle && e_rad.abs() < tol.radius && e_head.abs() < tol.heading {
            self.phase = Phase::Finished;
            let summary = MoveSummary {
                direction: self.direction,
                seconds: elapsed,
                arc: wrap(self.azimuth(track.centre, track.pattern) - start_azimuth),
                radius: rho,
                heading_error: e_head,
            };
            self.done = Some(summary);
            return (self.stop(), Status::Done(summary));
        }
        if elapsed > self.cfg.timeout {
            self.fail(LocomotionError::Timeout { elapsed_s: elapsed, angle_left_deg: e_arc.to_degrees() });
            return self.command();
        }
        // Tangential speed: a braking profile into a proportional approach (cleanly stops).
        let s = rho * e_arc;
        let v_t = s.signum() * (self.cfg.cruise).min((2.0 * self.cfg.brake * s.abs()).sqrt()).min(self.cfg.k_arc * s.abs());
        let v_r = (self.cfg.k_radius * e_rad).clamp(-0.1, 0.1);
        let w = v_t / rho + self.cfg.k_heading * e_head;
        let (vox, voy) = (v_t * ut[0] + v_r * ur[0], v_t * ut[1] + v_r * ur[1]);
        let (sn, cs) = th.sin_cos();
        let cmd = [cs * vox + sn * voy, -sn * vox + cs * voy, w];
        (self.limited(cmd), Status::Active)
    }

    /// The robot's azimuth about the table in the table's own (leg-pattern) frame.
    fn azimuth(&self, centre: [f64; 2], pattern: f64) -> f64 {
        let [x, y, _] = self.odom;
        (y - centre[1]).atan2(x - centre[0]) - pattern
    }

    fn on_fit_error(&mut self, e: EstimateError) {
        match self.phase {
            // Retried on the next scans until `acquire_timeout`.
            Phase::Acquire { .. } => self.acquire_error = Some(e.to_string()),
            // One bad scan mid-move is survivable: dead-reckon on the track until the next.
            Phase::Drive { .. } => tracing::debug!("scan without a table fit: {e}"),
            _ => {}
        }
    }

    fn fail(&mut self, e: LocomotionError) {
        tracing::debug!("move failed: {e}");
        if self.failure.is_none() {
            self.failure = Some(e);
        }
        self.phase = Phase::Finished;
    }

    /// Zero velocity. The base's own acceleration limit brakes it.
    fn stop(&mut self) -> Twist {
        self.last_cmd = [0.0; 3];
        Twist::zero()
    }

    /// Clamps to the velocity limits (scaling the whole command, which keeps its arc) and
    /// rate-limits the change from the last command to the acceleration limits.
    fn limited(&mut self, mut c: [f64; 3]) -> Twist {
        let l = self.cfg.limits;
        let margin = 0.98;
        let scale = [1.0, margin * l.max_linear / c[0].hypot(c[1]).max(1e-12), margin * l.max_angular / c[2].abs().max(1e-12)]
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        for v in &mut c {
            *v *= scale;
        }
        let dt = 1.0 / self.cfg.rate_hz;
        let (dx, dy) = (c[0] - self.last_cmd[0], c[1] - self.last_cmd[1]);
        let dl = dx.hypot(dy);
        let max_dl = margin * l.max_linear_accel * dt;
        let k = if dl > max_dl { max_dl / dl } else { 1.0 };
        let max_dw = margin * l.max_angular_accel * dt;
        let out =
            [self.last_cmd[0] + dx * k, self.last_cmd[1] + dy * k, self.last_cmd[2] + (c[2] - self.last_cmd[2]).clamp(-max_dw, max_dw)];
        self.last_cmd = out;
        Twist::planar(out[0], out[1], out[2])
    }

    fn odom_to_base(&self, p: [f64; 2]) -> [f64; 2] {
        let [x, y, th] = self.odom;
        let (s, c) = th.sin_cos();
        let (dx, dy) = (p[0] - x, p[1] - y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    fn base_to_odom(&self, p: [f64; 2]) -> [f64; 2] {
        let [x, y, th] = self.odom;
        let (s, c) = th.sin_cos();
        [x + c * p[0] - s * p[1], y + s * p[0] + c * p[1]]
    }
}

/// The nearest return of a scan (range, bearing); a `-inf` (closer than `range_min`) counts
/// as at `range_min`.
pub fn nearest_return(scan: &LaserScan) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    for (i, &r) in scan.ranges.iter().enumerate() {
        let r = if r == f32::NEG_INFINITY {
            scan.range_min
        } else if scan.is_valid(i) {
            r
        } else {
            continue;
        };
        if best.is_none_or(|(b, _)| (r as f64) < b) {
            best = Some((r as f64, scan.angle(i) as f64));
        }
    }
    best
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// Wraps to `[-m/2, m/2)`.
fn wrap_mod(a: f64, m: f64) -> f64 {
    (a + 0.5 * m).rem_euclid(m) - 0.5 * m
}

/// Mean of angles defined modulo `m`, near the first.
fn circular_mean_mod(a: &[f64], m: f64) -> f64 {
    let Some(&first) = a.first() else { return 0.0 };
    first + a.iter().map(|x| wrap_mod(x - first, m)).sum::<f64>() / a.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::locomotion::estimator::tests::{legs_about, synth, FOV};
    use roep_msgs::{Header, Pose, PoseWithCovariance, Quaternion, Time};

    fn odom_at(t: f64) -> Odometry {
        Odometry {
            header: Header { stamp: Time::from_secs_f64(t), frame_id: "odom".into() },
            pose: PoseWithCovariance { pose: Pose { orientation: Quaternion::from_yaw(0.0), ..Default::default() }, ..Default::default() },
            ..Default::default()
        }
    }

    fn scan_at(t: f64, extra: &[[f64; 3]], seed: u64) -> LaserScan {
        let mut world = legs_about([1.0, 0.0], 0.3);
        world.extend_from_slice(extra);
        let mut s = synth(&world, Some(2.5), 0.01, seed, FOV);
        s.header.stamp = Time::from_secs_f64(t);
        s
    }

    /// Ticks at 100 Hz, scans at 10 Hz until `scans_until`; returns (t, command, status).
    fn run(c: &mut LocomotionController, scans_until: f64, extra: &[[f64; 3]], secs: f64) -> Vec<(f64, Twist, Status)> {
        c.on_odometry(&odom_at(0.0));
        c.start(Direction::Left);
        let mut out = Vec::new();
        for k in 0..(secs * 100.0) as u64 {
            let t = k as f64 / 100.0;
            c.on_odometry(&odom_at(t));
            if k % 10 == 0 && t <= scans_until {
                c.on_scan(&scan_at(t, extra, k));
            }
            let (cmd, st) = c.command();
            out.push((t, cmd, st));
        }
        out
    }

    #[test]
    fn silence_after_the_last_scan_zeroes_the_command_within_200_ms() {
        let mut c = LocomotionController::new(ControllerConfig::default());
        let log = run(&mut c, 0.55, &[], 1.5);
        let last_scan = 0.5;
        assert!(log.iter().any(|(t, cmd, _)| *t < last_scan && !cmd.is_zero()), "it was driving");
        for (t, cmd, st) in &log {
            if *t >= last_scan + 0.2 {
                assert!(cmd.is_zero(), "t {t}: {cmd:?}");
                assert!(matches!(st, Status::Failed(LocomotionError::ScanTimeout { .. })), "{st:?}");
            }
        }
    }

    #[test]
    fn a_return_inside_the_safety_distance_stops_with_a_typed_error() {
        let mut c = LocomotionController::new(ControllerConfig::default());
        let log = run(&mut c, 10.0, &[[0.25, 0.1, 0.05]], 0.5);
        let (_, cmd, st) = log.last().unwrap();
        assert!(cmd.is_zero());
        match st {
            Status::Failed(LocomotionError::Obstacle { range, .. }) => assert!(*range < 0.35 && *range > 0.15),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn no_table_in_view_is_reported_and_nothing_moves() {
        let mut c = LocomotionController::new(ControllerConfig::default());
        c.on_odometry(&odom_at(0.0));
        c.start(Direction::Right);
        let mut s = synth(&[], Some(2.0), 0.01, 1, FOV);
        s.header.stamp = Time::from_secs_f64(0.0);
        c.on_scan(&s);
        let (cmd, st) = c.command();
        assert!(cmd.is_zero());
        assert_eq!(st, Status::Active, "retried until the acquire timeout");
        for k in 1..=12 {
            let t = k as f64 * 0.1;
            c.on_odometry(&odom_at(t));
            s.header.stamp = Time::from_secs_f64(t);
            c.on_scan(&s);
        }
        let (cmd, st) = c.command();
        assert!(cmd.is_zero());
        assert!(matches!(st, Status::Failed(LocomotionError::TableNotFound { .. })), "{st:?}");
    }

    #[test]
    fn the_tracked_table_is_where_the_synthetic_scan_put_it() {
        let mut c = LocomotionController::new(ControllerConfig::default());
        run(&mut c, 10.0, &[[0.6, -0.7, 0.03]], 0.35);
        let t = c.table_in_odom().unwrap();
        assert!((t[0] - 1.0).hypot(t[1]) < 0.01, "{t:?}");
    }
}
