//! Pepper's omnidirectional base: three omni wheels at 120 degrees, driven by `Twist`
//! commands in the base frame, integrated at a fixed rate with wheel slip and odometry drift.
//!
//! Two poses are kept apart: the *true* pose (where the base is in the world) and the
//! *odometry* pose (what the wheel encoders and gyro integrate, starting at the odometry
//! origin, zero, wherever the robot is switched on). Slip moves the true pose without the
//! encoders noticing; drift corrupts the odometry without moving the base.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_msgs::{Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist, TwistWithCovariance, Vector3};
use serde::{Deserialize, Serialize};

use crate::world::BasePose;

/// Velocity and acceleration limits of the base. Pepper's documented maxima are about
/// 0.35 m/s and 1 rad/s; the accelerations are ours (Pepper's base is soft-limited near these).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseLimits {
    /// Planar speed |(vx, vy)|, m/s.
    pub max_linear: f64,
    /// |wz|, rad/s.
    pub max_angular: f64,
    /// |d(vx, vy)/dt|, m/s^2.
    pub max_linear_accel: f64,
    /// |dwz/dt|, rad/s^2.
    pub max_angular_accel: f64,
}

impl Default for BaseLimits {
    fn default() -> Self {
        BaseLimits { max_linear: 0.35, max_angular: 1.0, max_linear_accel: 0.5, max_angular_accel: 1.5 }
    }
}

impl BaseLimits {
    /// Whether a twist is within the velocity limits (with a tolerance for rounding).
    pub fn admits(&self, t: &Twist) -> bool {
        t.linear.x.hypot(t.linear.y) <= self.max_linear + 1e-9 && t.angular.z.abs() <= self.max_angular + 1e-9
    }
}

/// Wheel slip and odometry errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseNoise {
    /// Std of each wheel's multiplicative slip (0.05 = 5%): the ground moves by
    /// `(1 + s) x` what the wheel turned. Slip is a first-order Gauss-Markov process.
    pub slip: f64,
    /// Correlation time of the slip process, s.
    pub slip_tau: f64,
    /// Std of the per-tick encoder noise, relative.
    pub encoder: f64,
    /// Std of the constant gyro bias drawn per base, rad/s: the heading drift of odometry.
    pub gyro_bias: f64,
}

impl Default for BaseNoise {
    fn default() -> Self {
        BaseNoise { slip: 0.05, slip_tau: 0.5, encoder: 0.005, gyro_bias: 0.005 }
    }
}

impl BaseNoise {
    /// A base without slip, encoder noise or gyro bias: odometry matches the true motion.
    pub fn none() -> Self {
        BaseNoise { slip: 0.0, slip_tau: 0.5, encoder: 0.0, gyro_bias: 0.0 }
    }
}

/// Settings of the simulated omni base: tick rate, wheel geometry, limits and noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseConfig {
    /// Integration (and odometry) rate, Hz.
    pub rate_hz: f64,
    /// Distance of each omni wheel from the base centre, m.
    pub wheel_base: f64,
    /// Velocity and acceleration limits.
    pub limits: BaseLimits,
    /// Wheel slip and odometry error settings.
    pub noise: BaseNoise,
}

impl Default for BaseConfig {
    fn default() -> Self {
        BaseConfig { rate_hz: 100.0, wheel_base: 0.2, limits: BaseLimits::default(), noise: BaseNoise::default() }
    }
}

/// Wheel mounting angles (Pepper: one at the front, two behind at 120 degrees).
const WHEEL_ANGLES: [f64; 3] = [0.0, 2.0 * std::f64::consts::FRAC_PI_3, 4.0 * std::f64::consts::FRAC_PI_3];

/// The simulated base.
pub struct OmniBase {
    cfg: BaseConfig,
    rng: ChaCha8Rng,
    /// True pose (x, y, theta) in the world.
    pose: [f64; 3],
    /// Odometry pose in the odometry frame.
    odom: [f64; 3],
    /// Commanded twist (vx, vy, wz), already clamped to the velocity limits.
    command: [f64; 3],
    /// The base's velocity setpoint after the acceleration limits: what the wheels turn.
    velocity: [f64; 3],
    /// The body twist odometry measured on the last tick.
    odom_twist: [f64; 3],
    slip: [f64; 3],
    gyro_bias: f64,
    ticks: u64,
}

impl OmniBase {
    /// A base standing still at `start` (world frame); odometry starts at zero.
    pub fn new(cfg: BaseConfig, start: BasePose, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gyro_bias = cfg.noise.gyro_bias * gauss(&mut rng);
        let slip = [0.0; 3].map(|_: f64| cfg.noise.slip * gauss(&mut rng));
        OmniBase {
            cfg,
            rng,
            pose: [start.x as f64, start.y as f64, start.theta as f64],
            odom: [0.0; 3],
            command: [0.0; 3],
            velocity: [0.0; 3],
            odom_twist: [0.0; 3],
            slip,
            gyro_bias,
            ticks: 0,
        }
    }

    /// The base's settings.
    pub fn config(&self) -> &BaseConfig {
        &self.cfg
    }

    /// Length of one tick, seconds (`1 / rate_hz`).
    pub fn dt(&self) -> f64 {
        1.0 / self.cfg.rate_hz
    }

    /// Simulated seconds since start.
    pub fn time(&self) -> f64 {
        self.ticks as f64 / self.cfg.rate_hz
    }

    /// Sets the velocity command, clamped to the velocity limits (non-finite values read as 0).
    pub fn set_command(&mut self, cmd: &Twist) {
        let f = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (mut vx, mut vy, wz) = (f(cmd.linear.x), f(cmd.linear.y), f(cmd.angular.z));
        let l = self.cfg.limits;
        let s = vx.hypot(vy);
        if s > l.max_linear {
            vx *= l.max_linear / s;
            vy *= l.max_linear / s;
        }
        self.command = [vx, vy, wz.clamp(-l.max_angular, l.max_angular)];
    }

    /// Emergency stop: zero command and the wheels braked at once, past the acceleration limits.
    pub fn halt(&mut self) {
        self.command = [0.0; 3];
        self.velocity = [0.0; 3];
    }

    /// Advances one tick of `1 / rate_hz` seconds.
    pub fn step(&mut self) {
        let dt = self.dt();
        let l = self.cfg.limits;
        // Acceleration limits on the velocity setpoint.
        let (dx, dy) = (self.command[0] - self.velocity[0], self.command[1] - self.velocity[1]);
        let dl = dx.hypot(dy);
        let max_dl = l.max_linear_accel * dt;
        let k = if dl > max_dl { max_dl / dl } else { 1.0 };
        self.velocity[0] += dx * k;
        self.velocity[1] += dy * k;
        let dw = (self.command[2] - self.velocity[2]).clamp(-l.max_angular_accel * dt, l.max_angular_accel * dt);
        self.velocity[2] += dw;

        // Wheel speeds (inverse kinematics), slip on the ground, noise on the encoders.
        let wheels = inverse_kinematics(self.velocity, self.cfg.wheel_base);
        let n = self.cfg.noise;
        let decay = (-dt / n.slip_tau.max(1e-6)).exp();
        let innov = n.slip * (1.0 - decay * decay).sqrt();
        let mut ground = [0.0; 3];
        let mut encoders = [0.0; 3];
        for i in 0..3 {
            self.slip[i] = decay * self.slip[i] + innov * gauss(&mut self.rng);
            ground[i] = wheels[i] * (1.0 + self.slip[i]);
            encoders[i] = wheels[i] * (1.0 + n.encoder * gauss(&mut self.rng));
        }
        let true_twist = forward_kinematics(ground, self.cfg.wheel_base);
        let mut odom_twist = forward_kinematics(encoders, self.cfg.wheel_base);
        odom_twist[2] += self.gyro_bias;
        integrate(&mut self.pose, true_twist, dt);
        integrate(&mut self.odom, odom_twist, dt);
        self.odom_twist = odom_twist;
        self.ticks += 1;
    }

    /// Where the base really is.
    pub fn true_pose(&self) -> BasePose {
        BasePose { x: self.pose[0] as f32, y: self.pose[1] as f32, theta: crate::world::wrap_angle(self.pose[2] as f32) }
    }

    /// The true pose at full precision (x, y, theta unwrapped).
    pub fn true_pose_f64(&self) -> [f64; 3] {
        self.pose
    }

    /// The base's velocity setpoint after the acceleration limits, as a twist.
    pub fn velocity(&self) -> Twist {
        Twist::planar(self.velocity[0], self.velocity[1], self.velocity[2])
    }

    /// The last command, after the velocity limits.
    pub fn command(&self) -> Twist {
        Twist::planar(self.command[0], self.command[1], self.command[2])
    }

    /// Odometry in the ROS convention: pose in `odom`, twist in `base_link`.
    pub fn odometry(&self) -> Odometry {
        let [x, y, th] = self.odom;
        let mut pcov = [0.0; 36];
        // Diagonal growing with the distance integrated so far is what a real driver reports;
        // a fixed small diagonal keeps consumers honest that odometry is uncertain.
        for (i, v) in [(0, 1e-4), (7, 1e-4), (14, 1e6), (21, 1e6), (28, 1e6), (35, 1e-3)] {
            pcov[i] = v;
        }
        Odometry {
            header: Header { stamp: Time::from_secs_f64(self.time()), frame_id: "odom".into() },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose { position: Point { x, y, z: 0.0 }, orientation: Quaternion::from_yaw(th) },
                covariance: pcov,
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 { x: self.odom_twist[0], y: self.odom_twist[1], z: 0.0 },
                    angular: Vector3 { x: 0.0, y: 0.0, z: self.odom_twist[2] },
                },
                covariance: [0.0; 36],
            },
        }
    }
}

/// Wheel rim speeds from a body twist (vx, vy, wz): each wheel rolls along its tangent.
pub fn inverse_kinematics(v: [f64; 3], wheel_base: f64) -> [f64; 3] {
    WHEEL_ANGLES.map(|a| -a.sin() * v[0] + a.cos() * v[1] + wheel_base * v[2])
}

/// The body twist from wheel rim speeds: the inverse of [`inverse_kinematics`] for three
/// wheels 120 degrees apart.
pub fn forward_kinematics(u: [f64; 3], wheel_base: f64) -> [f64; 3] {
    let mut v = [0.0; 3];
    for (a, ui) in WHEEL_ANGLES.iter().zip(u) {
        v[0] += -2.0 / 3.0 * a.sin() * ui;
        v[1] += 2.0 / 3.0 * a.cos() * ui;
        v[2] += ui / (3.0 * wheel_base);
    }
    v
}

/// Integrates a body twist over `dt` at the mid-point heading.
fn integrate(p: &mut [f64; 3], v: [f64; 3], dt: f64) {
    let th = p[2] + 0.5 * v[2] * dt;
    let (s, c) = th.sin_cos();
    p[0] += (c * v[0] - s * v[1]) * dt;
    p[1] += (s * v[0] + c * v[1]) * dt;
    p[2] += v[2] * dt;
}

/// A standard normal draw (Box-Muller).
pub(crate) fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.gen::<f64>().max(1e-300);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start() -> BasePose {
        BasePose { x: 1.0, y: -2.0, theta: 0.3 }
    }

    #[test]
    fn kinematics_round_trip() {
        for v in [[0.3, 0.0, 0.0], [0.0, -0.2, 0.5], [0.1, 0.2, -0.7]] {
            let back = forward_kinematics(inverse_kinematics(v, 0.2), 0.2);
            for k in 0..3 {
                assert!((back[k] - v[k]).abs() < 1e-12, "{v:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn noiseless_base_drives_the_commanded_arc_and_odometry_agrees() {
        let cfg = BaseConfig { noise: BaseNoise::none(), ..Default::default() };
        let mut b = OmniBase::new(cfg, start(), 1);
        b.set_command(&Twist::planar(0.2, 0.0, 0.0));
        for _ in 0..300 {
            b.step();
        }
        let p = b.true_pose();
        // 3 s at 0.2 m/s less the ramp (0.2 / 0.5 s at half speed) = 0.6 - 0.04 m.
        let d = ((p.x - 1.0).hypot(p.y + 2.0)) as f64;
        assert!((d - 0.56).abs() < 1e-3, "{d}");
        assert!((p.theta - 0.3).abs() < 1e-6);
        let o = b.odometry();
        assert!((o.pose.pose.position.x.hypot(o.pose.pose.position.y) - d).abs() < 1e-4);
        assert!(o.pose.pose.position.y.abs() < 1e-9, "odometry starts at zero facing +x");
        assert_eq!(o.header.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
    }

    #[test]
    fn limits_clamp_commands_and_accelerations() {
        let cfg = BaseConfig::default();
        let mut b = OmniBase::new(cfg, start(), 2);
        b.set_command(&Twist::planar(3.0, 3.0, -9.0));
        assert!(cfg.limits.admits(&b.command()));
        let mut prev = b.velocity();
        for _ in 0..200 {
            b.step();
            let v = b.velocity();
            assert!(cfg.limits.admits(&v));
            let dl = (v.linear.x - prev.linear.x).hypot(v.linear.y - prev.linear.y);
            assert!(dl <= cfg.limits.max_linear_accel * b.dt() + 1e-12);
            assert!((v.angular.z - prev.angular.z).abs() <= cfg.limits.max_angular_accel * b.dt() + 1e-12);
            prev = v;
        }
        b.set_command(&Twist::planar(f64::NAN, 0.0, f64::INFINITY));
        assert!(b.command().is_zero());
    }

    #[test]
    fn slip_makes_truth_and_odometry_differ_and_the_seed_repeats_it() {
        let run = |seed| {
            let mut b = OmniBase::new(BaseConfig::default(), BasePose { x: 0.0, y: 0.0, theta: 0.0 }, seed);
            b.set_command(&Twist::planar(0.3, 0.0, 0.0));
            for _ in 0..500 {
                b.step();
            }
            let o = b.odometry().pose.pose.position;
            (b.true_pose(), o.x, o.y)
        };
        let (p, ox, oy) = run(7);
        let gap = (p.x as f64 - ox).hypot(p.y as f64 - oy);
        assert!(gap > 1e-3 && gap < 0.2, "odometry error {gap} m over ~1.4 m");
        assert_eq!(run(7).0, p);
        assert_ne!(run(8).0, p);
    }
}
