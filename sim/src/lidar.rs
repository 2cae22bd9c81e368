//! A low-mounted 2D LiDAR, simulated by rapier ray casts through the scene (table legs) and the
//! room (walls, floor obstacles), published as a ROS `sensor_msgs/LaserScan`.
//!
//! Mount: on the base's vertical axis, `height` above the floor (default 0.30 m, under the
//! 0.69 m table top, so the beams meet the legs). Its +x is the base's heading. The robot has
//! no collider, so the scanner never sees itself. A scan is captured at one instant
//! (`time_increment` = 0: no motion skew). ROS (REP 117) conventions: beams anticlockwise from
//! `angle_min` to `angle_max` inclusive; `+inf` where nothing is within `range_max`; `NaN` for
//! a dropped beam (an erroneous measurement); returns below `range_min` are reported as `-inf`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_msgs::{Header, LaserScan, Time};
use serde::{Deserialize, Serialize};

use crate::base::gauss;
use crate::physics::SceneWorld;
use crate::room::RoomWorld;
use crate::world::BasePose;

/// Mounting and characteristics of the simulated 2D LiDAR.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LidarConfig {
    /// Height of the scan plane above the floor, m.
    pub height: f32,
    /// Field of view, degrees, centred on the heading.
    pub fov_deg: f32,
    /// Beams per scan (both ends of the FOV included).
    pub rays: usize,
    /// Scans per second.
    pub rate_hz: f64,
    /// Smallest range reported, metres; nearer returns are `-inf`.
    pub range_min: f32,
    /// Largest range reported, metres; farther returns, or none at all, read `+inf`.
    pub range_max: f32,
    /// Std of the Gaussian range noise, m.
    pub range_sigma: f32,
    /// Probability that a beam returns nothing usable (NaN).
    pub dropout: f64,
}

impl Default for LidarConfig {
    /// A Hokuyo UST-like scanner at a reduced resolution: 270 degrees, 0.5 degrees per beam,
    /// 10 Hz, 0.05-8 m, 1 cm noise, 1% dropouts.
    fn default() -> Self {
        LidarConfig {
            height: 0.30,
            fov_deg: 270.0,
            rays: 541,
            rate_hz: 10.0,
            range_min: 0.05,
            range_max: 8.0,
            range_sigma: 0.01,
            dropout: 0.01,
        }
    }
}

/// Why a LiDAR cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// The configuration is out of range; the message says which setting.
    #[error("LiDAR config: {0}")]
    Config(String),
}

impl LidarConfig {
    /// Checks that every setting is in range.
    pub fn validate(&self) -> Result<(), LidarError> {
        let bad = |m: &str| Err(LidarError::Config(m.to_string()));
        if self.rays < 2 {
            return bad("rays must be at least 2");
        }
        if !(self.fov_deg > 0.0 && self.fov_deg <= 360.0) {
            return bad("fov_deg must be in (0, 360]");
        }
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return bad("rate_hz must be positive");
        }
        if !(self.range_min >= 0.0 && self.range_max > self.range_min) {
            return bad("need 0 <= range_min < range_max");
        }
        if !(self.range_sigma >= 0.0 && (0.0..=1.0).contains(&self.dropout)) {
            return bad("range_sigma must be >= 0 and dropout in [0, 1]");
        }
        Ok(())
    }
}

/// The scanner: configuration and its noise stream.
pub struct Lidar {
    cfg: LidarConfig,
    rng: ChaCha8Rng,
    seq: u64,
}

impl Lidar {
    /// A scanner with this configuration and a noise stream seeded by `seed`; fails on a bad config.
    pub fn new(cfg: LidarConfig, seed: u64) -> Result<Self, LidarError> {
        cfg.validate()?;
        Ok(Lidar { cfg, rng: ChaCha8Rng::seed_from_u64(seed), seq: 0 })
    }

    /// The scanner's configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.cfg
    }

    /// Scans taken so far.
    pub fn scans(&self) -> u64 {
        self.seq
    }

    /// One scan from a base at `pose` (world frame) at simulated time `t`.
    pub fn scan(&mut self, scene: &SceneWorld, room: Option<&RoomWorld>, pose: BasePose, t: f64) -> LaserScan {
        let c = self.cfg;
        let fov = c.fov_deg.to_radians();
        let inc = fov / (c.rays - 1) as f32;
        let angle_min = -0.5 * fov;
        let origin = [pose.x, pose.y, c.height];
        let mut ranges = Vec::with_capacity(c.rays);
        for i in 0..c.rays {
            let a = pose.theta + angle_min + inc * i as f32;
            let dir = [a.cos(), a.sin(), 0.0];
            let hit_scene = scene.cast(origin, dir, c.range_max).map(|(_, t)| t);
            let hit_room = room.and_then(|r| r.cast(origin, dir, c.range_max)).map(|(_, t)| t);
            let true_range = match (hit_scene, hit_room) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            let dropped = c.dropout > 0.0 && self.rng.gen_bool(c.dropout);
            let noise = c.range_sigma * gauss(&mut self.rng) as f32;
            let r = match true_range {
                _ if dropped => f32::NAN,
                None => f32::INFINITY,
                Some(r) => {
                    let r = r + noise;
                    if r > c.range_max {
                        f32::INFINITY
                    } else if r < c.range_min {
                        f32::NEG_INFINITY
                    } else {
                        r
                    }
                }
            };
            ranges.push(r);
        }
        self.seq += 1;
        LaserScan {
            header: Header { stamp: Time::from_secs_f64(t), frame_id: "base_laser".into() },
            angle_min,
            angle_max: angle_min + inc * (c.rays - 1) as f32,
            angle_increment: inc,
            time_increment: 0.0,
            scan_time: (1.0 / c.rate_hz) as f32,
            range_min: c.range_min,
            range_max: c.range_max,
            ranges,
            intensities: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::{table_legs, TABLE_LEG_RADIUS};
    use crate::room::{Obstacle, Room};
    use crate::world::{PoseIndex, ROBOT_RADIUS};
    use crate::{Catalog, Scene};

    fn exact() -> LidarConfig {
        LidarConfig { range_sigma: 0.0, dropout: 0.0, ..Default::default() }
    }

    #[test]
    fn scan_follows_ros_conventions() {
        let w = SceneWorld::new(Catalog::embedded(), &Scene::default());
        let mut l = Lidar::new(LidarConfig::default(), 3).unwrap();
        let s = l.scan(&w, None, PoseIndex::START.base_pose(), 1.25);
        assert_eq!(s.ranges.len(), 541);
        assert!((s.angle_max - s.angle_min - 270f32.to_radians()).abs() < 1e-5);
        assert!((s.angle(540) - s.angle_max).abs() < 1e-5);
        assert!((s.angle_min + 135f32.to_radians()).abs() < 1e-6);
        assert_eq!(s.header.stamp.sec, 1);
        assert_eq!(s.header.frame_id, "base_laser");
        assert!((s.scan_time - 0.1).abs() < 1e-7);
        // No room: most beams see nothing, reported as +inf.
        assert!(s.ranges.iter().filter(|r| **r == f32::INFINITY).count() > 400);
        assert!(s.ranges.iter().any(|r| r.is_nan()), "1% dropouts over 541 beams");
    }

    #[test]
    fn beams_meet_the_legs_walls_and_obstacles() {
        let w = SceneWorld::new(Catalog::embedded(), &Scene::default());
        let room = RoomWorld::new(&Room::default().with_obstacle(Obstacle { x: 0.0, y: -1.6, radius: 0.1, height: 0.4 }));
        let mut l = Lidar::new(exact(), 0).unwrap();
        let pose = PoseIndex::START.base_pose(); // (0, -1) facing +y
        let s = l.scan(&w, Some(&room), pose, 0.0);
        // Each leg: the beam aimed at its centre returns the distance to its near face.
        for [lx, ly] in table_legs() {
            let (dx, dy) = (lx - pose.x, ly - pose.y);
            let bearing = dy.atan2(dx) - pose.theta;
            if bearing.abs() > s.angle_max {
                continue;
            }
            let i = ((bearing - s.angle_min) / s.angle_increment).round() as usize;
            let want = dx.hypot(dy) - TABLE_LEG_RADIUS;
            assert!((s.ranges[i] - want).abs() < 0.01, "leg at {lx},{ly}: {} vs {want}", s.ranges[i]);
        }
        // To the robot's right (bearing -90 degrees, world +x): the wall at x = 2.5.
        let right = ((-std::f32::consts::FRAC_PI_2 - s.angle_min) / s.angle_increment).round() as usize;
        assert!((s.ranges[right] - 2.5).abs() < 1e-3, "{}", s.ranges[right]);
        // The obstacle 0.6 m straight behind lies in the 90-degree blind sector: unseen.
        assert!(s.points().iter().all(|(x, y)| x.hypot(*y) > ROBOT_RADIUS - 0.45));
        // Turned around, the obstacle's near face is 0.6 - 0.1 = 0.5 m ahead.
        let back = BasePose { theta: -std::f32::consts::FRAC_PI_2, ..pose };
        let s = l.scan(&w, Some(&room), back, 0.0);
        let ahead = ((0.0 - s.angle_min) / s.angle_increment).round() as usize;
        assert!((s.ranges[ahead] - 0.5).abs() < 1e-3, "{}", s.ranges[ahead]);
    }

    #[test]
    fn noise_has_the_configured_sigma() {
        let w = SceneWorld::new(Catalog::embedded(), &Scene::default());
        let room = RoomWorld::new(&Room::default());
        let cfg = LidarConfig { range_sigma: 0.01, dropout: 0.0, ..Default::default() };
        let mut noisy = Lidar::new(cfg, 5).unwrap();
        let mut clean = Lidar::new(exact(), 5).unwrap();
        let pose = BasePose { x: 0.3, y: -1.2, theta: 1.0 };
        let (mut ss, mut n) = (0.0f64, 0usize);
        for k in 0..5 {
            let a = noisy.scan(&w, Some(&room), pose, k as f64);
            let b = clean.scan(&w, Some(&room), pose, k as f64);
            for (x, y) in a.ranges.iter().zip(&b.ranges) {
                if x.is_finite() && y.is_finite() {
                    ss += ((x - y) as f64).powi(2);
                    n += 1;
                }
            }
        }
        let sigma = (ss / n as f64).sqrt();
        assert!((sigma - 0.01).abs() < 0.001, "sigma {sigma} over {n} beams");
    }

    #[test]
    fn bad_config_is_an_error() {
        assert!(Lidar::new(LidarConfig { rays: 1, ..Default::default() }, 0).is_err());
        assert!(Lidar::new(LidarConfig { range_max: 0.0, ..Default::default() }, 0).is_err());
    }
}
