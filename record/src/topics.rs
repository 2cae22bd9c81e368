//! The topics a roep recording writes, and the frames its TF tree names.

/// `sensor_msgs/msg/Image`, `rgb8`: the camera view as rendered.
pub const IMAGE: &str = "/camera/image";
/// `sensor_msgs/msg/Image`, `16UC1`: millimetres along the camera's forward axis (0: no reading).
pub const DEPTH: &str = "/camera/depth";
/// `sensor_msgs/msg/CameraInfo`: the camera's intrinsics, with each view.
pub const CAMERA_INFO: &str = "/camera/camera_info";
/// `vision_msgs/msg/Detection2DArray`: the detector's boxes on the view.
pub const DETECTIONS: &str = "/camera/detections";
/// `foxglove.ImageAnnotations` (JSON): the same boxes and labels, drawn by Foxglove's Image panel.
pub const ANNOTATIONS: &str = "/camera/annotations";
/// `sensor_msgs/msg/LaserScan`.
pub const SCAN: &str = "/scan";
/// `nav_msgs/msg/Odometry`: the base's pose in `odom` (the table's frame) and its velocity.
pub const ODOM: &str = "/odom";
/// `geometry_msgs/msg/Twist`: what the locomotion controller commanded.
pub const CMD_VEL: &str = "/cmd_vel";
/// `tf2_msgs/msg/TFMessage`: `odom` -> `base_link` -> `camera_front` -> `camera_front_optical`.
pub const TF: &str = "/tf";
/// `foxglove.SceneUpdate` (JSON): the table and the objects on it, at each simulated episode's start.
pub const SCENE: &str = "/scene";
/// roep JSON: episode boundaries (`start`, and `end` with the whole trace).
pub const EPISODE: &str = "/roep/episode";
/// roep JSON: the question asked.
pub const QUESTION: &str = "/roep/question";
/// roep JSON: each model call's prompt.
pub const PROMPT: &str = "/roep/prompt";
/// roep JSON: each model call's reply (text, or scored choices).
pub const REPLY: &str = "/roep/reply";
/// roep JSON: each decision with its reasoning.
pub const DECISION: &str = "/roep/decision";
/// roep JSON: the answer, with the truth when it is known.
pub const ANSWER: &str = "/roep/answer";

/// The fixed frame: the table's centre on the floor.
pub const ODOM_FRAME: &str = "odom";
/// The robot's base.
pub const BASE_FRAME: &str = "base_link";
/// The head camera (x forward, pitched down at the table).
pub const CAMERA_FRAME: &str = "camera_front";
/// The head camera's optical frame (z forward, x right, y down), which images, their
/// intrinsics and detections are in, as ROS tools expect.
pub const OPTICAL_FRAME: &str = "camera_front_optical";
/// The LiDAR, at the base's origin.
pub const LASER_FRAME: &str = "base_laser";
