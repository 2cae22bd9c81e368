//! ROS 2 message types as plain serde structs, fields in the order of their `.msg` IDL.
//!
//! CDR (the DDS wire format) serialises a struct as its fields in declaration order, so the
//! order here *is* the wire format: do not reorder fields. The simulator's LiDAR and base, the
//! locomotion controller and the ROS 2 bridge all use these same types.
#![warn(missing_docs)]

use serde::{Deserialize, Serialize};

pub mod definitions;
pub use definitions::RosMessage;

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds since the clock's epoch.
    pub sec: i32,
    /// Nanoseconds past `sec`, 0 to 999 999 999.
    pub nanosec: u32,
}

impl Time {
    /// The time `t` seconds after the epoch, negative values clamped to zero.
    pub fn from_secs_f64(t: f64) -> Self {
        let t = t.max(0.0);
        let sec = t.floor();
        Time { sec: sec as i32, nanosec: ((t - sec) * 1e9).round().min(999_999_999.0) as u32 }
    }
    /// This time in seconds.
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time stamp of the data (when it was acquired).
    pub stamp: Time,
    /// Name of the coordinate frame the data is expressed in, e.g. `odom` or `base_laser`.
    pub frame_id: String,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text carried.
    pub data: String,
}

/// `std_msgs/msg/Bool`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoolMsg {
    /// The boolean value carried.
    pub data: bool,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// Component along the frame's x axis.
    pub x: f64,
    /// Component along the frame's y axis.
    pub y: f64,
    /// Component along the frame's z axis.
    pub z: f64,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Position along the frame's x axis, metres.
    pub x: f64,
    /// Position along the frame's y axis, metres.
    pub y: f64,
    /// Position along the frame's z axis, metres.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x of the vector part: the rotation axis's x times sin(angle / 2).
    pub x: f64,
    /// y of the vector part: the rotation axis's y times sin(angle / 2).
    pub y: f64,
    /// z of the vector part: the rotation axis's z times sin(angle / 2).
    pub z: f64,
    /// Scalar part, cos(angle / 2); 1 (with x, y, z at 0) is no rotation.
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
    /// Position of the pose in the parent frame, metres.
    pub position: Point,
    /// Orientation of the pose in the parent frame, as a unit quaternion.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/Twist`: linear velocity (m/s) and angular velocity (rad/s) in the base frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s: x forward, y left, z up.
    pub linear: Vector3,
    /// Angular velocity about the x, y and z axes, rad/s (z anticlockwise seen from above).
    pub angular: Vector3,
}

impl Twist {
    /// A planar command: forward `vx`, leftward `vy`, anticlockwise `wz`.
    pub fn planar(vx: f64, vy: f64, wz: f64) -> Self {
        Twist { linear: Vector3 { x: vx, y: vy, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: wz } }
    }
    /// A twist with every velocity zero: stand still.
    pub fn zero() -> Self {
        Twist::default()
    }
    /// Whether every velocity component is exactly zero.
    pub fn is_zero(&self) -> bool {
        *self == Twist::default()
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`: row-major 6x6 covariance over (x, y, z, roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The estimated pose.
    pub pose: Pose,
    /// Row-major 6x6 covariance of the pose over (x, y, z, roll, pitch, yaw); metres and radians.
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
    /// The estimated velocity.
    pub twist: Twist,
    /// Row-major 6x6 covariance of the twist over (vx, vy, vz, wx, wy, wz).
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
    /// Header with the time stamp and the frame of the pose (`odom` for the simulated base).
    pub header: Header,
    /// Frame the twist is expressed in (`base_link` for the simulated base).
    pub child_frame_id: String,
    /// Estimated pose of `child_frame_id` in the header's frame, with covariance.
    pub pose: PoseWithCovariance,
    /// Estimated velocity in `child_frame_id`, with covariance.
    pub twist: TwistWithCovariance,
}

/// `sensor_msgs/msg/LaserScan`. Angles in radians, anticlockwise from the scanner's +x axis;
/// ranges in metres, with values outside `[range_min, range_max]` (or non-finite) meaning
/// "no return", as in ROS.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Header with the acquisition time of the first beam and the scanner's frame id.
    pub header: Header,
    /// Angle of the first range reading, radians.
    pub angle_min: f32,
    /// Angle of the last range reading, radians.
    pub angle_max: f32,
    /// Angle between consecutive range readings, radians.
    pub angle_increment: f32,
    /// Time between consecutive range readings, seconds (0 for a scan taken at one instant).
    pub time_increment: f32,
    /// Time between scans, seconds.
    pub scan_time: f32,
    /// Smallest valid range, metres.
    pub range_min: f32,
    /// Largest valid range, metres.
    pub range_max: f32,
    /// Range readings, metres, one per beam from `angle_min` to `angle_max`.
    pub ranges: Vec<f32>,
    /// Return intensities, one per range in device units; empty when the scanner reports none.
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
    /// Header with the acquisition time and the camera's frame id.
    pub header: Header,
    /// Image height: the number of rows, pixels.
    pub height: u32,
    /// Image width: the number of columns, pixels.
    pub width: u32,
    /// Pixel encoding, as in `sensor_msgs/image_encodings` (e.g. `rgb8`).
    pub encoding: String,
    /// 1 if multi-byte pixel values are big-endian, else 0.
    pub is_bigendian: u8,
    /// Length of one row, bytes.
    pub step: u32,
    /// Pixel bytes, `step * height` of them, row by row from the top.
    #[serde(with = "bytes_as_seq")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`: a part of an image (all zero: the whole image).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost pixel of the region.
    pub x_offset: u32,
    /// Topmost pixel of the region.
    pub y_offset: u32,
    /// Height of the region, pixels.
    pub height: u32,
    /// Width of the region, pixels.
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`: the intrinsics that let a tool project an image into 3D
/// (Foxglove's 3D panel, RViz). Matrices are row-major; the header's frame is an optical one
/// (z forward, x right, y down).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// The image's time and optical frame.
    pub header: Header,
    /// Image height, pixels.
    pub height: u32,
    /// Image width, pixels.
    pub width: u32,
    /// `plumb_bob` for `d` = (k1, k2, t1, t2, k3).
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix: fx, 0, cx; 0, fy, cy; 0, 0, 1.
    pub k: [f64; 9],
    /// Rectification rotation (identity for a monocular camera).
    pub r: [f64; 9],
    /// Projection matrix: fx, 0, cx, 0; 0, fy, cy, 0; 0, 0, 1, 0 for a monocular camera.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest (all zero: the whole image).
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// An ideal pinhole camera without distortion: square pixels of focal length `focal_px`,
    /// the principal point `(cx, cy)` in ROS's pixel coordinates (a pixel's centre is an integer).
    pub fn pinhole(header: Header, width: u32, height: u32, focal_px: f64, cx: f64, cy: f64) -> Self {
        let f = focal_px;
        CameraInfo {
            header,
            height,
            width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }
}

/// `vision_msgs/msg/Point2D`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point2D {
    /// x coordinate (in a bounding box: pixels, rightwards).
    pub x: f64,
    /// y coordinate (in a bounding box: pixels, downwards).
    pub y: f64,
}

/// `vision_msgs/msg/Pose2D` (vision_msgs 4.x, ROS 2 Humble and later).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2D {
    /// Position (in a bounding box: the box centre, pixels).
    pub position: Point2D,
    /// Rotation, radians (0 for an axis-aligned box).
    pub theta: f64,
}

/// `vision_msgs/msg/BoundingBox2D`: centre and size in pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox2D {
    /// Centre of the box and its rotation, pixels and radians.
    pub center: Pose2D,
    /// Width of the box along x, pixels.
    pub size_x: f64,
    /// Height of the box along y, pixels.
    pub size_y: f64,
}

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    /// Class of the detected object; roep sends the catalog name, e.g. `bank_card`.
    pub class_id: String,
    /// Confidence that the object belongs to `class_id`, usually 0 to 1.
    pub score: f64,
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    /// The class and its score.
    pub hypothesis: ObjectHypothesis,
    /// Pose of the detected object, with covariance.
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/msg/Detection2D`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2D {
    /// Header with the time stamp and frame id of the image the detection came from.
    pub header: Header,
    /// Class hypotheses for the detected object, each with a score and pose.
    pub results: Vec<ObjectHypothesisWithPose>,
    /// Box around the detected object in the image, pixels.
    pub bbox: BoundingBox2D,
    /// Id that tracks the same object across detection messages; may be empty.
    pub id: String,
}

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2DArray {
    /// Header with the time stamp and frame id of the image the detections came from.
    pub header: Header,
    /// The detections in the image, one per object found.
    pub detections: Vec<Detection2D>,
}

/// `geometry_msgs/msg/Transform`: where a child frame sits in its parent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// The child frame's origin in the parent frame, metres.
    pub translation: Vector3,
    /// The child frame's orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header with the time stamp and the parent frame's id.
    pub header: Header,
    /// The frame this transform places.
    pub child_frame_id: String,
    /// The child frame in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`: what ROS publishes on `/tf`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms, each stamped.
    pub transforms: Vec<TransformStamped>,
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
    /// DDS type name of `std_msgs/msg/String`.
    pub const STRING: &str = "std_msgs::msg::dds_::String_";
    /// DDS type name of `std_msgs/msg/Bool`.
    pub const BOOL: &str = "std_msgs::msg::dds_::Bool_";
    /// DDS type name of `geometry_msgs/msg/Twist`.
    pub const TWIST: &str = "geometry_msgs::msg::dds_::Twist_";
    /// DDS type name of `sensor_msgs/msg/LaserScan`.
    pub const LASER_SCAN: &str = "sensor_msgs::msg::dds_::LaserScan_";
    /// DDS type name of `sensor_msgs/msg/Image`.
    pub const IMAGE: &str = "sensor_msgs::msg::dds_::Image_";
    /// DDS type name of `nav_msgs/msg/Odometry`.
    pub const ODOMETRY: &str = "nav_msgs::msg::dds_::Odometry_";
    /// DDS type name of `vision_msgs/msg/Detection2DArray`.
    pub const DETECTION_2D_ARRAY: &str = "vision_msgs::msg::dds_::Detection2DArray_";
    /// DDS type name of `tf2_msgs/msg/TFMessage`.
    pub const TF_MESSAGE: &str = "tf2_msgs::msg::dds_::TFMessage_";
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
