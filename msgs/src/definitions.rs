//! The `.msg` definitions of the message types, as ROS 2 tools expect them in a recording.
//!
//! An MCAP file with `ros2msg` schemas carries, for each channel, the type's definition followed
//! by every type it uses (each once, after a line of 80 `=` and a `MSG: pkg/Name` line), which is
//! what rosbag2 writes and what Foxglove and `mcap-ros2-support` decode with. The field lists
//! here mirror the structs in this crate: same order, same types.

/// One message type's own definition and the types its fields use.
#[derive(Debug)]
pub struct Definition {
    /// The ROS name, `package/msg/Name`.
    pub name: &'static str,
    /// Its fields, one per line, types fully qualified.
    pub fields: &'static str,
    /// The message types its fields use directly.
    pub uses: &'static [&'static Definition],
}

impl Definition {
    /// The definition as a recording's schema: this type's fields, then every type used,
    /// depth first, each once.
    pub fn schema_text(&'static self) -> String {
        let mut seen: Vec<&'static str> = Vec::new();
        let mut out = self.fields.to_string();
        fn add(d: &'static Definition, seen: &mut Vec<&'static str>, out: &mut String) {
            for u in d.uses {
                if seen.contains(&u.name) {
                    continue;
                }
                seen.push(u.name);
                out.push_str("\n================================================================================\n");
                out.push_str("MSG: ");
                out.push_str(&u.name.replace("/msg/", "/"));
                out.push('\n');
                out.push_str(u.fields);
                add(u, seen, out);
            }
        }
        add(self, &mut seen, &mut out);
        out
    }
}

/// A message type a recording can carry: its ROS name and definition.
pub trait RosMessage: serde::Serialize {
    /// The type's definition (and, through it, its name).
    const DEFINITION: &'static Definition;
}

macro_rules! def {
    ($id:ident, $name:literal, [$($u:ident),*], $fields:literal) => {
        #[doc = concat!("`", $name, "`.")]
        pub static $id: Definition = Definition { name: $name, fields: $fields, uses: &[$(&$u),*] };
    };
}

def!(TIME, "builtin_interfaces/msg/Time", [], "int32 sec\nuint32 nanosec\n");
def!(HEADER, "std_msgs/msg/Header", [TIME], "builtin_interfaces/Time stamp\nstring frame_id\n");
def!(VECTOR3, "geometry_msgs/msg/Vector3", [], "float64 x\nfloat64 y\nfloat64 z\n");
def!(POINT, "geometry_msgs/msg/Point", [], "float64 x\nfloat64 y\nfloat64 z\n");
def!(QUATERNION, "geometry_msgs/msg/Quaternion", [], "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n");
def!(POSE, "geometry_msgs/msg/Pose", [POINT, QUATERNION], "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n");
def!(POSE_WITH_COVARIANCE, "geometry_msgs/msg/PoseWithCovariance", [POSE], "geometry_msgs/Pose pose\nfloat64[36] covariance\n");
def!(TWIST, "geometry_msgs/msg/Twist", [VECTOR3], "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n");
def!(TWIST_WITH_COVARIANCE, "geometry_msgs/msg/TwistWithCovariance", [TWIST], "geometry_msgs/Twist twist\nfloat64[36] covariance\n");
def!(
    ODOMETRY,
    "nav_msgs/msg/Odometry",
    [HEADER, POSE_WITH_COVARIANCE, TWIST_WITH_COVARIANCE],
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
);
def!(
    LASER_SCAN,
    "sensor_msgs/msg/LaserScan",
    [HEADER],
    "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n"
);
def!(
    IMAGE,
    "sensor_msgs/msg/Image",
    [HEADER],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
);
def!(
    REGION_OF_INTEREST,
    "sensor_msgs/msg/RegionOfInterest",
    [],
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
);
def!(
    CAMERA_INFO,
    "sensor_msgs/msg/CameraInfo",
    [HEADER, REGION_OF_INTEREST],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
);
def!(POINT2D, "vision_msgs/msg/Point2D", [], "float64 x\nfloat64 y\n");
def!(POSE2D, "vision_msgs/msg/Pose2D", [POINT2D], "vision_msgs/Point2D position\nfloat64 theta\n");
def!(BOUNDING_BOX_2D, "vision_msgs/msg/BoundingBox2D", [POSE2D], "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n");
def!(OBJECT_HYPOTHESIS, "vision_msgs/msg/ObjectHypothesis", [], "string class_id\nfloat64 score\n");
def!(
    OBJECT_HYPOTHESIS_WITH_POSE,
    "vision_msgs/msg/ObjectHypothesisWithPose",
    [OBJECT_HYPOTHESIS, POSE_WITH_COVARIANCE],
    "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
);
def!(
    DETECTION_2D,
    "vision_msgs/msg/Detection2D",
    [HEADER, OBJECT_HYPOTHESIS_WITH_POSE, BOUNDING_BOX_2D],
    "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox2D bbox\nstring id\n"
);
def!(
    DETECTION_2D_ARRAY,
    "vision_msgs/msg/Detection2DArray",
    [HEADER, DETECTION_2D],
    "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n"
);
def!(
    TRANSFORM,
    "geometry_msgs/msg/Transform",
    [VECTOR3, QUATERNION],
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
);
def!(
    TRANSFORM_STAMPED,
    "geometry_msgs/msg/TransformStamped",
    [HEADER, TRANSFORM],
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
);
def!(TF_MESSAGE, "tf2_msgs/msg/TFMessage", [TRANSFORM_STAMPED], "geometry_msgs/TransformStamped[] transforms\n");
def!(STRING, "std_msgs/msg/String", [], "string data\n");

macro_rules! ros_message {
    ($($t:ident => $d:ident),* $(,)?) => {
        $(impl RosMessage for crate::$t { const DEFINITION: &'static Definition = &$d; })*
    };
}

ros_message!(
    Image => IMAGE,
    CameraInfo => CAMERA_INFO,
    LaserScan => LASER_SCAN,
    Odometry => ODOMETRY,
    Twist => TWIST,
    Detection2DArray => DETECTION_2D_ARRAY,
    TfMessage => TF_MESSAGE,
    StringMsg => STRING,
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_lists_each_used_type_once_after_the_fields() {
        let text = ODOMETRY.schema_text();
        assert!(text.starts_with("std_msgs/Header header\n"));
        for name in ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Vector3", "geometry_msgs/Twist"] {
            assert_eq!(text.matches(&format!("MSG: {name}\n")).count(), 1, "{name} in\n{text}");
        }
        let sep = "=".repeat(80);
        assert_eq!(text.matches(&sep).count(), text.matches("MSG: ").count());
    }

    #[test]
    fn every_type_used_is_defined() {
        // A field type with a package is either defined among the uses or is missing.
        for d in [&IMAGE, &CAMERA_INFO, &LASER_SCAN, &ODOMETRY, &TWIST, &DETECTION_2D_ARRAY, &TF_MESSAGE] {
            let text = d.schema_text();
            for line in text.lines().filter(|l| !l.starts_with("MSG:") && !l.starts_with('=')) {
                let ty = line.split_whitespace().next().unwrap_or("").trim_end_matches("[]");
                let ty = ty.split('[').next().unwrap();
                if ty.contains('/') {
                    assert!(text.contains(&format!("MSG: {ty}\n")), "{ty} used by {} but not defined", d.name);
                }
            }
        }
    }
}
