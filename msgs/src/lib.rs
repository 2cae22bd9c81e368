//! ROS 2 message types as plain serde structs, fields in the order of their `.msg` IDL.
//!
//! CDR (the DDS wire format) serialises a struct as its fields in declaration order, so the
//! order here *is* the wire format: do not reorder fields. The simulator's LiDAR and base, the
//! locomotion controller and the ROS 2 bridge all use these same types.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_secs_f64(t: f64) -> Self {
        let t = t.max(0.0);
        let sec = t.floor();
        Time { sec: sec as i32, nanosec: ((t - sec) * 1e9).round().min(999_999_999.0) as u32 }
    }
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// `std_msgs/msg/Bool`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoolMsg {
    pub data: bool,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

impl Quaternion {
    /// Rotation about +z by `yaw` radians.
    pub fn from_yaw(yaw: f64) -> Self {
        let h = 0.5 * yaw;
        Quaternion { x: 0.0, y: 0.0, z: h.sin(), w: h.cos() }
    }
    /// Yaw (rotation about +z) of this quaternion, in radians.
    pub fn yaw(&self) -> f64 {
        let siny = 2.0 * (self.w * self.z + self.x * self.y);
        let cosy = 1.0 - 2.0 * (self.y * self.y + self.z * self.z);
        siny.atan2(cosy)
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/Twist`: linear velocity (m/s) and angular velocity (rad/s) in the base frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    /// A planar command: forward `vx`, leftward `vy`, anticlockwise `wz`.
    pub fn planar(vx: f64, vy: f64, wz: f64) -> Self {
        Twist { linear: Vector3 { x: vx, y: vy, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: wz } }
    }
    pub fn zero() -> Self {
        Twist::default()
    }
    pub fn is_zero(&self) -> bool {
        *self == Twist::default()
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`: row-major 6x6 covariance over (x, y, z, roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "covariance")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        PoseWithCovariance { pose: Pose::default(), covariance: [0.0; 36] }
    }
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "covariance")]
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        TwistWithCovariance { twist: Twist::default(), covariance: [0.0; 36] }
    }
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `sensor_msgs/msg/LaserScan`. Angles in radians, anticlockwise from the scanner's +x axis;
/// ranges in metres, with values outside `[range_min, range_max]` (or non-finite) meaning
/// "no return", as in ROS.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

impl LaserScan {
    /// The beam angle of ray `i`.
    pub fn angle(&self, i: usize) -> f32 {
        self.angle_min + self.angle_increment * i as f32
    }
    /// Whether ray `i` carries a valid return.
    pub fn is_valid(&self, i: usize) -> bool {
        self.ranges.get(i).is_some_and(|r| r.is_finite() && *r >= self.range_min && *r <= self.range_max)
    }
    /// Valid returns as (x, y) points in the scanner frame.
    pub fn points(&self) -> Vec<(f32, f32)> {
        (0..self.ranges.len())
            .filter(|&i| self.is_valid(i))
            .map(|i| {
                let (a, r) = (self.angle(i), self.ranges[i]);
                (r * a.cos(), r * a.sin())
            })
            .collect()
    }
}

/// `sensor_msgs/msg/Image`. `data` holds `height` rows of `step` bytes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "bytes_as_seq")]
    pub data: Vec<u8>,
}

/// `vision_msgs/msg/Point2D`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point2D {
    pub x: f64,
    pub y: f64,
}

/// `vision_msgs/msg/Pose2D` (vision_msgs 4.x, ROS 2 Humble and later).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2D {
    pub position: Point2D,
    pub theta: f64,
}

/// `vision_msgs/msg/BoundingBox2D`: centre and size in pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox2D {
    pub center: Pose2D,
    pub size_x: f64,
    pub size_y: f64,
}

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/msg/Detection2D`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox2D,
    pub id: String,
}

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2DArray {
    pub header: Header,
    pub detections: Vec<Detection2D>,
}

/// ROS's `uint8[]` is a CDR sequence of octets; serde's default for `Vec<u8>` is the same
/// sequence, written out here so that the intent survives a change of serializer.
mod bytes_as_seq {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        v.serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        Vec::<u8>::deserialize(d)
    }
}

/// `float64[36]` is a fixed-size IDL array: CDR writes it as 36 doubles with no length
/// prefix, which is serde's tuple form (serde derives only arrays up to 32 elements).
mod covariance {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};
    use std::fmt;

    pub fn serialize<S: Serializer>(v: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = [f64; 36];
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("36 doubles")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 36], A::Error> {
                let mut out = [0.0; 36];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq.next_element()?.ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// The ROS 2 type names (`package::msg::dds_::Name_`) that DDS peers must agree on.
pub mod type_names {
    pub const STRING: &str = "std_msgs::msg::dds_::String_";
    pub const BOOL: &str = "std_msgs::msg::dds_::Bool_";
    pub const TWIST: &str = "geometry_msgs::msg::dds_::Twist_";
    pub const LASER_SCAN: &str = "sensor_msgs::msg::dds_::LaserScan_";
    pub const IMAGE: &str = "sensor_msgs::msg::dds_::Image_";
    pub const ODOMETRY: &str = "nav_msgs::msg::dds_::Odometry_";
    pub const DETECTION_2D_ARRAY: &str = "vision_msgs::msg::dds_::Detection2DArray_";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_round_trips_seconds() {
        let t = Time::from_secs_f64(12.25);
        assert_eq!(t, Time { sec: 12, nanosec: 250_000_000 });
        assert!((t.as_secs_f64() - 12.25).abs() < 1e-9);
    }

    #[test]
    fn quaternion_yaw_round_trips() {
        for k in -6..=6 {
            let yaw = k as f64 * 0.5;
            let wrapped = (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            assert!((Quaternion::from_yaw(yaw).yaw() - wrapped).abs() < 1e-9, "yaw {yaw}");
        }
    }

    #[test]
    fn scan_points_skip_invalid_returns() {
        let scan = LaserScan {
            angle_min: 0.0,
            angle_increment: std::f32::consts::FRAC_PI_2,
            range_min: 0.1,
            range_max: 5.0,
            ranges: vec![1.0, f32::INFINITY, 0.05, 2.0],
            ..Default::default()
        };
        let pts = scan.points();
        assert_eq!(pts.len(), 2);
        assert!((pts[0].0 - 1.0).abs() < 1e-6 && pts[0].1.abs() < 1e-6);
        assert!((pts[1].0 + 0.0).abs() < 1e-5 && (pts[1].1 + 2.0).abs() < 1e-5);
    }
}
