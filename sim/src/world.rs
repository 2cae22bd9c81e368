//! The fixed geometry of the ROEP task (FACTS.md, from the authors' `config.py`): a round
//! table, the robot's 12 poses on a circle around it, its head camera, and the moves.
//!
//! World frame: metres, z up, the table centre at the origin of the floor. Pose 0 stands at
//! (0, -1) facing +y; `rotate_right` circles anticlockwise (seen from above) to the next pose,
//! `rotate_left` clockwise, which is the robot stepping to its own left while facing the table.

use serde::{Deserialize, Serialize};
use std::f32::consts::{PI, TAU};
use std::fmt;

/// Radius of the round table top, metres.
pub const TABLE_RADIUS: f32 = 0.50;
/// Height of the table top above the floor, metres.
pub const TABLE_HEIGHT: f32 = 0.72;
/// Objects' centres stay this far inside the table's edge.
pub const PLACEMENT_MARGIN: f32 = 0.08;
/// Radius of the disc, centred on the table, that objects' centres stay within, metres.
pub const PLACEMENT_RADIUS: f32 = TABLE_RADIUS - PLACEMENT_MARGIN;
/// Distance of the robot (its camera's vertical axis) from the table centre.
pub const ROBOT_RADIUS: f32 = 1.00;
/// Height of the head camera above the floor, metres.
pub const CAMERA_HEIGHT: f32 = 1.082;
/// Number of poses on the circle around the table.
pub const N_POSES: u8 = 12;
/// Angle between neighbouring poses, seen from the table centre, radians (30 degrees).
pub const POSE_STEP: f32 = TAU / N_POSES as f32;
/// Most moves the robot may make in one episode before it must answer.
pub const MAX_MOVES: usize = 6;
/// Pepper's head camera: about 57 degrees horizontally.
pub const DEFAULT_HFOV_DEG: f32 = 57.0;

/// One of the 12 poses on the circle around the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PoseIndex(u8);

impl PoseIndex {
    /// Pose 0, where every episode starts: at (0, -1) facing +y.
    pub const START: PoseIndex = PoseIndex(0);

    /// The pose `k mod 12`.
    pub fn new(k: i64) -> Self {
        PoseIndex(k.rem_euclid(N_POSES as i64) as u8)
    }
    /// The 12 poses in order, from pose 0.
    pub fn all() -> impl Iterator<Item = PoseIndex> {
        (0..N_POSES).map(PoseIndex)
    }
    /// The pose's number, 0 to 11.
    pub fn index(self) -> usize {
        self.0 as usize
    }
    /// The pose one move away.
    pub fn after(self, d: Direction) -> Self {
        match d {
            Direction::Right => PoseIndex::new(self.0 as i64 + 1),
            Direction::Left => PoseIndex::new(self.0 as i64 - 1),
        }
    }
    /// Angle of the robot's position around the table centre, anticlockwise from +x.
    pub fn azimuth(self) -> f32 {
        -0.5 * PI + self.0 as f32 * POSE_STEP
    }
    /// The base pose the thesis's simulator teleports to.
    pub fn base_pose(self) -> BasePose {
        let a = self.azimuth();
        BasePose { x: ROBOT_RADIUS * a.cos(), y: ROBOT_RADIUS * a.sin(), theta: wrap_angle(a + PI) }
    }
}

impl fmt::Display for PoseIndex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "pose {}", self.0)
    }
}

/// Which way to circle the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// `rotate_left`: the robot steps to its left, clockwise around the table (chapter 5's
    /// `circle_left`).
    Left,
    /// `rotate_right`: anticlockwise (chapter 5's `circle_right`).
    Right,
}

impl Direction {
    /// The other way round the table.
    pub fn opposite(self) -> Self {
        match self {
            Direction::Left => Direction::Right,
            Direction::Right => Direction::Left,
        }
    }
    /// Sign of the azimuth change: +1 for anticlockwise.
    pub fn sign(self) -> f32 {
        match self {
            Direction::Left => -1.0,
            Direction::Right => 1.0,
        }
    }
    /// The action's name in appendix A's action space.
    pub fn action_name(self) -> &'static str {
        match self {
            Direction::Left => "rotate_left",
            Direction::Right => "rotate_right",
        }
    }
}

/// Where the robot's base is on the floor: position and heading (anticlockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BasePose {
    /// World x, metres.
    pub x: f32,
    /// World y, metres.
    pub y: f32,
    /// Heading, radians anticlockwise from world +x.
    pub theta: f32,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f32) -> f32 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// A pinhole camera: the robot's head camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal field of view in degrees; pixels are square.
    pub hfov_deg: f32,
}

impl Default for CameraModel {
    fn default() -> Self {
        CameraModel { width: 256, height: 256, hfov_deg: DEFAULT_HFOV_DEG }
    }
}

impl CameraModel {
    /// Focal length in pixels, from the width and horizontal field of view.
    pub fn focal_px(&self) -> f32 {
        0.5 * self.width as f32 / (0.5 * self.hfov_deg.to_radians()).tan()
    }
    /// Vertical field of view in degrees, from the height and the focal length.
    pub fn vfov_deg(&self) -> f32 {
        (2.0 * (0.5 * self.height as f32 / self.focal_px()).atan()).to_degrees()
    }
}

/// A camera placed in the world: eye position and an orthonormal frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image size and field of view.
    pub model: CameraModel,
    /// Position of the camera's optical centre, world frame, metres.
    pub eye: [f32; 3],
    /// Unit viewing direction, world frame.
    pub forward: [f32; 3],
    /// Unit vector towards the image's right edge, world frame.
    pub right: [f32; 3],
    /// Unit vector towards the image's top edge, world frame.
    pub up: [f32; 3],
}

/// An object's size as [`Camera::measure`] reads it off its image box, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredBox {
    /// Across the image, at the object's depth.
    pub width: f32,
    /// Above the table top.
    pub height: f32,
    /// From the camera to where the object meets the table, along the floor.
    pub distance: f32,
}

/// The head's downward tilt that centres the table at the nominal 1 m distance.
pub fn head_pitch() -> f32 {
    ((CAMERA_HEIGHT - TABLE_HEIGHT) / ROBOT_RADIUS).atan()
}

impl Camera {
    /// The head camera of a robot standing at `base`, tilted down by [`head_pitch`].
    pub fn at(base: BasePose, model: CameraModel) -> Self {
        Camera::looking(base, head_pitch(), model)
    }

    /// A head camera with an explicit downward pitch (radians).
    pub fn looking(base: BasePose, pitch: f32, model: CameraModel) -> Self {
        let (s, c) = base.theta.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let forward = [c * cp, s * cp, -sp];
        let right = [s, -c, 0.0];
        let up = cross(right, forward);
        Camera { model, eye: [base.x, base.y, CAMERA_HEIGHT], forward, right, up }
    }

    /// The camera of a nominal pose.
    pub fn of_pose(pose: PoseIndex, model: CameraModel) -> Self {
        Camera::at(pose.base_pose(), model)
    }

    /// Pixel coordinates (x right, y down) of a world point, and its depth along `forward`.
    /// `None` behind the camera.
    pub fn project(&self, p: [f32; 3]) -> Option<(f32, f32, f32)> {
        let d = sub(p, self.eye);
        let z = dot(d, self.forward);
        if z <= 1e-4 {
            return None;
        }
        let f = self.model.focal_px();
        let u = 0.5 * self.model.width as f32 + f * dot(d, self.right) / z;
        let v = 0.5 * self.model.height as f32 - f * dot(d, self.up) / z;
        Some((u, v, z))
    }

    /// Whether a world point falls inside the image.
    pub fn sees(&self, p: [f32; 3]) -> bool {
        self.project(p).is_some_and(|(u, v, _)| u >= 0.0 && v >= 0.0 && u < self.model.width as f32 && v < self.model.height as f32)
    }

    /// The direction (not normalised; unit depth along `forward`) of the ray through pixel
    /// `(u, v)`: the inverse of [`Self::project`].
    pub fn ray(&self, u: f32, v: f32) -> [f32; 3] {
        let f = self.model.focal_px();
        let (a, b) = ((u - 0.5 * self.model.width as f32) / f, (0.5 * self.model.height as f32 - v) / f);
        [0, 1, 2].map(|k| self.forward[k] + a * self.right[k] + b * self.up[k])
    }

    /// The size in metres of an object standing on the table top whose image box is
    /// `[x0, y0, x1, y1]` (pixels), from the camera's own geometry alone: the box's bottom
    /// centre is taken as where the object meets the table, which fixes its distance; the box's
    /// top is then read on a vertical plane at that distance, and its width at that depth.
    /// `None` when the bottom edge does not look down onto the table plane (above the horizon).
    ///
    /// What the robot can measure of an object it has never been told about; it is exact for a
    /// flat face standing upright facing the camera, and reads a box's visible top face as
    /// extra height, as a person judging from one view would.
    pub fn measure(&self, [x0, y0, x1, y1]: [f32; 4]) -> Option<MeasuredBox> {
        let foot = self.ray(0.5 * (x0 + x1), y1);
        let drop = TABLE_HEIGHT - self.eye[2];
        if foot[2] >= -1e-6 || drop >= 0.0 {
            return None;
        }
        // Depth along `forward` where the foot ray meets the table plane (rays have unit depth).
        let depth = drop / foot[2];
        let horizontal = |d: [f32; 3]| d[0].hypot(d[1]);
        let distance = depth * horizontal(foot);
        let top = self.ray(0.5 * (x0 + x1), y0);
        let top_depth = distance / horizontal(top);
        let height = self.eye[2] + top[2] * top_depth - TABLE_HEIGHT;
        // The box's width comes from its nearer edge: a camera looking down is nearer the top.
        let width = (x1 - x0).max(0.0) * depth.min(top_depth) / self.model.focal_px();
        Some(MeasuredBox { width, height: height.max(0.0), distance })
    }

    /// Where on the table top (world x, y, metres) an object whose image box is `[x0, y0, x1,
    /// y1]` stands, from the camera's geometry alone: the point where the box's bottom centre
    /// meets the table plane, pushed away from the camera by half the measured width (the box's
    /// bottom edge is the footprint's near side, and a footprint is about as deep as it is
    /// wide). `None` above the horizon, as for [`Self::measure`]. What lets a robot tell two
    /// objects of one class apart across views.
    pub fn table_point(&self, bbox: [f32; 4]) -> Option<[f32; 2]> {
        let m = self.measure(bbox)?;
        let foot = self.ray(0.5 * (bbox[0] + bbox[2]), bbox[3]);
        let along = foot[0].hypot(foot[1]);
        if along < 1e-6 {
            return None;
        }
        let reach = m.distance + 0.5 * m.width;
        Some([self.eye[0] + foot[0] / along * reach, self.eye[1] + foot[1] / along * reach])
    }
}

/// Whether an image box touches the picture's border (within a pixel): the object may run on
/// beyond it, so the box's bottom centre says less about where the object stands.
pub fn at_edge([x0, y0, x1, y1]: [f32; 4], model: &CameraModel) -> bool {
    x0 <= 1.0 || y0 <= 1.0 || x1 >= model.width as f32 - 1.0 || y1 >= model.height as f32 - 1.0
}

/// Difference `a - b` of two 3-vectors.
pub fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// Dot product of two 3-vectors.
pub fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Cross product `a x b` of two 3-vectors.
pub fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// Euclidean length of a 3-vector.
pub fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn twelve_poses_on_the_circle_facing_the_centre() {
        for p in PoseIndex::all() {
            let b = p.base_pose();
            assert!((b.x.hypot(b.y) - ROBOT_RADIUS).abs() < 1e-5);
            let to_centre = (-b.y).atan2(-b.x);
            assert!(wrap_angle(to_centre - b.theta).abs() < 1e-5, "{p}");
        }
        let p0 = PoseIndex::START.base_pose();
        assert!(p0.x.abs() < 1e-6 && (p0.y + 1.0).abs() < 1e-6);
    }

    #[test]
    fn left_is_clockwise_and_the_robots_own_left() {
        let p0 = PoseIndex::START.base_pose();
        let p1 = PoseIndex::START.after(Direction::Left).base_pose();
        // At pose 0 the robot faces +y, so its left is -x.
        assert!(p1.x < p0.x);
        assert_eq!(PoseIndex::START.after(Direction::Left), PoseIndex::new(11));
        assert_eq!(PoseIndex::new(11).after(Direction::Right), PoseIndex::START);
    }

    #[test]
    fn the_table_centre_projects_to_the_image_centre() {
        let cam = Camera::of_pose(PoseIndex::new(5), CameraModel::default());
        let (u, v, z) = cam.project([0.0, 0.0, TABLE_HEIGHT]).unwrap();
        assert!((u - 128.0).abs() < 1e-3 && (v - 128.0).abs() < 1e-3, "{u} {v}");
        assert!((z - (1.0f32 + 0.362 * 0.362).sqrt()).abs() < 1e-3);
    }

    #[test]
    fn the_whole_placement_disc_is_in_view_from_every_pose() {
        for p in PoseIndex::all() {
            let cam = Camera::of_pose(p, CameraModel::default());
            for k in 0..64 {
                let a = k as f32 * TAU / 64.0;
                let q = [PLACEMENT_RADIUS * a.cos(), PLACEMENT_RADIUS * a.sin(), TABLE_HEIGHT];
                assert!(cam.sees(q), "{p} misses {q:?}");
            }
        }
    }

    proptest! {
        /// An upright flat face right ahead of the camera, anywhere between the table's near and
        /// far edge: its box measures back to its width, height and distance.
        #[test]
        fn an_upright_face_ahead_measures_its_own_size(
            pose in 0i64..12, ahead in 0.55f32..1.45, w in 0.02f32..0.3, h in 0.01f32..0.3,
        ) {
            let cam = Camera::of_pose(PoseIndex::new(pose), CameraModel::default());
            let (fx, fy) = (cam.forward[0] / cam.forward[0].hypot(cam.forward[1]), cam.forward[1] / cam.forward[0].hypot(cam.forward[1]));
            let centre = [cam.eye[0] + ahead * fx, cam.eye[1] + ahead * fy];
            let corner = |side: f32, z: f32| [centre[0] + side * 0.5 * w * cam.right[0], centre[1] + side * 0.5 * w * cam.right[1], z];
            let pts = [corner(-1.0, TABLE_HEIGHT), corner(1.0, TABLE_HEIGHT), corner(-1.0, TABLE_HEIGHT + h), corner(1.0, TABLE_HEIGHT + h)];
            let uv: Vec<(f32, f32)> = pts.iter().map(|&p| { let (u, v, _) = cam.project(p).unwrap(); (u, v) }).collect();
            let bbox = [
                uv.iter().map(|p| p.0).fold(f32::MAX, f32::min),
                uv.iter().map(|p| p.1).fold(f32::MAX, f32::min),
                uv.iter().map(|p| p.0).fold(f32::MIN, f32::max),
                uv.iter().map(|p| p.1).fold(f32::MIN, f32::max),
            ];
            let m = cam.measure(bbox).unwrap();
            prop_assert!((m.distance - ahead).abs() < 1e-3 * ahead, "{m:?} vs {ahead}");
            prop_assert!((m.height - h).abs() < 1e-3, "{m:?} vs height {h}");
            prop_assert!((m.width - w).abs() < 1e-3 * w + 1e-5, "{m:?} vs width {w}");
        }
    }

    #[test]
    fn a_box_above_the_horizon_has_no_measure() {
        let cam = Camera::of_pose(PoseIndex::START, CameraModel::default());
        // The horizon is about 20 degrees above the image centre: the top rows look up.
        assert_eq!(cam.measure([100.0, 0.0, 120.0, 1.0]), None);
        assert!(cam.measure([100.0, 100.0, 120.0, 200.0]).is_some());
    }

    proptest! {
        #[test]
        fn wrap_angle_stays_in_range(a in -100.0f32..100.0) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI - 1e-6 && w <= PI + 1e-6);
            prop_assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-3);
        }

        #[test]
        fn moves_are_inverse(k in 0i64..12, left in any::<bool>()) {
            let d = if left { Direction::Left } else { Direction::Right };
            let p = PoseIndex::new(k);
            prop_assert_eq!(p.after(d).after(d.opposite()), p);
        }
    }
}
