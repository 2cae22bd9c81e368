//! Images to detections to scene descriptions. Knows nothing of policies.
#![warn(missing_docs)]

pub mod catalog_phrases;
pub mod description;
pub mod detection;
pub mod detector;
pub mod error;
pub mod ground_truth;
pub mod image;
pub mod owl;
pub mod runtime;
pub mod scoring;
pub mod spec;
pub mod text;
pub mod trained;

pub use description::{describe, PhraseTable, Phrases};
pub use detection::{BBox, Detection};
pub use detector::{Detected, Detector, DetectorSource, Needs, Query, Truth, View, Visibility};
pub use error::VisionError;
pub use ground_truth::{Corruption, GroundTruth, GroundTruthDetector, RayCastPerception};
pub use image::RgbImage;
pub use owl::{OwlConfig, OwlDetector};
pub use spec::{DetectorPool, DetectorSpec};
pub use trained::{model_checksum, TrainedDetector};
