//! The ROEP world: object catalog, table and robot poses, scenes and their generator, rapier
//! colliders and ray-cast visibility. Knows nothing of perception models or policies.
#![warn(missing_docs)]

pub mod base;
pub mod catalog;
pub mod generator;
pub mod geometry;
pub mod lidar;
pub mod physics;
pub mod room;
pub mod scene;
pub mod source;
pub mod svg;
pub mod visibility;
pub mod world;

pub use catalog::{Catalog, Category, ObjectId, ObjectSet, ObjectSpec, Shape};
pub use generator::{Generator, GeneratorConfig, Level, Sample, SceneType};
pub use scene::{PlacedObject, Scenario, Scene};
pub use source::SourceError;
