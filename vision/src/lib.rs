//! Images to detections to scene descriptions. Knows nothing of policies.

pub mod detection;

pub use detection::{BBox, Detection};
