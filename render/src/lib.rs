//! Offscreen rendering of the ROEP world with wgpu: the robot's view as RGB, depth in metres
//! and an instance mask from one pass, recognisable procedural models of the catalog's
//! objects, optional seeded domain randomisation, and mask-based visibility that plugs into
//! ground-truth perception in place of `roep_sim`'s ray casts.
//!
//! Runs headless on the CPU through Mesa (Vulkan via lavapipe, GL via EGL as a fallback).
#![warn(missing_docs)]

pub mod dataset;
pub mod error;
pub mod image;
pub mod look;
pub mod mesh;
pub mod models;
pub mod perception;
pub mod pool;
pub mod provenance;
pub mod renderer;

pub use error::RenderError;
pub use look::{Look, Randomization};
pub use perception::{mask_boxes, mask_views, views_from};
pub use pool::{Lease, RendererPool};
pub use renderer::{look_at, Backend, Frame, PreparedScene, RenderOptions, Renderer};
