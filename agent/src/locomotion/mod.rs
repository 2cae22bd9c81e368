//! Locomotion: the LiDAR-based controller that circles the table (appendix A), the table
//! estimator it rests on, and the closed loop with the simulated base and scanner.

pub mod controller;
pub mod drive_sim;
pub mod estimator;

pub use controller::{ControllerConfig, LocomotionController, LocomotionError, MoveSummary, Status, Tolerance};
pub use drive_sim::{DriveConfig, DriveError, DriveSim, MoveRecord};
pub use estimator::{estimate_table, EstimateError, EstimatorConfig, TableEstimate, TableModel};
