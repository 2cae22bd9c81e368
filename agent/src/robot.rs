//! The one narrow interface between the agent and a robot, simulated or real.

use std::sync::Arc;

use roep_msgs::{LaserScan, Twist};
use roep_sim::world::{BasePose, Direction, PoseIndex};
use roep_vision::Detection;
use serde::{Deserialize, Serialize};

/// What the robot perceives at one stop.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Observation {
    /// The pose the robot believes it is at (its nominal place on the circle).
    pub pose: PoseIndex,
    /// Detections of the current view, left to right.
    pub detections: Vec<Detection>,
    /// Where the base really is when the robot can tell (odometry or simulation), for traces.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<BasePose>,
    /// The latest LiDAR scan, when the robot has one.
    #[serde(skip)]
    pub scan: Option<LaserScan>,
    /// Path of the saved camera view, when the robot keeps images.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_path: Option<String>,
    /// The trained detector's `features` output for this view (its class score maps,
    /// max-pooled), when perception ran it: what the RL agent's `pixels` observation reads.
    /// Traces keep it only for policies that read it (the RL agent), so that they replay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<Vec<f32>>,
    /// The rendered camera view, when the robot was asked to capture its views (for
    /// recordings). Never in a trace file; evaluation drops it once the episode is recorded.
    #[serde(skip)]
    pub frame: Option<Arc<CameraFrame>>,
}

/// One rendered view: colour and depth, pixel for pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel, top row first.
    pub rgb: Vec<u8>,
    /// Metres along the camera's forward axis, one per pixel, same order.
    pub depth: Vec<f32>,
    /// Focal length in pixels (square pixels, the principal point at the image's centre, as
    /// `roep_sim::world::Camera::project` has them), for a recording's camera intrinsics.
    pub focal_px: f32,
}

/// What the body did during one move, for recordings: every control tick and every scan, with
/// times in seconds from the start of the move.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Motion {
    /// Each tick: time, the base's true pose after it, the command it ran.
    pub ticks: Vec<(f64, BasePose, Twist)>,
    /// Each scan taken during the move: time, the pose it was taken at, the scan.
    pub scans: Vec<(f64, BasePose, LaserScan)>,
}

/// How a move went.
#[derive(Debug, Clone, Serialize)]
pub struct MoveReport {
    /// Which way the robot circled.
    pub direction: Direction,
    /// The pose it believes it reached.
    pub pose: PoseIndex,
    /// Simulated or wall seconds the move took.
    pub seconds: f64,
    /// How far the base really ended from where it should be, when the robot knows the truth
    /// (the driving simulator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<MoveAccuracy>,
    /// The ticks and scans of the move, when the robot drives and was asked to keep them.
    #[serde(skip)]
    pub motion: Option<Motion>,
}

/// A driven move against its target: the 30-degree step, the circle's radius, facing the centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MoveAccuracy {
    /// Arc driven less the commanded step, degrees.
    pub arc_error_deg: f64,
    /// Distance to the table centre less the circle's radius, m.
    pub radius_error_m: f64,
    /// Bearing of the table centre less the heading, degrees.
    pub heading_error_deg: f64,
}

/// Why a robot could not observe or move.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A move did not reach its pose; the robot still believes it is where it started.
    #[error("move {direction:?} failed: {reason}")]
    MoveFailed {
        /// The move asked for.
        direction: Direction,
        /// Why it failed (the locomotion controller's error, say).
        reason: String,
    },
    /// Perceiving failed, or what it needs (a detector, a renderer, fresh detections) could not
    /// be had.
    #[error("perception failed: {0}")]
    Perception(String),
    /// The link to a real robot failed.
    #[error("robot connection: {0}")]
    Connection(String),
}

/// A robot that can look and circle the table.
pub trait Robot {
    /// Perceive from where the robot stands now.
    fn observe(&mut self) -> Result<Observation, RobotError>;
    /// Circle the table by one step (30 degrees).
    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError>;
}
