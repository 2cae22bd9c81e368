//! The one seam every detector implements and the robot's perception calls: a view in (its
//! image, or the simulator's truth about it), detections out.
//!
//! A new detector is one file in this crate implementing [`Detector`], plus one variant of
//! [`crate::DetectorSpec`] that names it on the command line (ARCHITECTURE.md lists the steps).

use roep_sim::visibility::ObjectView;
use roep_sim::world::CameraModel;
use roep_sim::{Catalog, Scene};
use serde::{Deserialize, Serialize};

use crate::detection::Detection;
use crate::error::VisionError;
use crate::image::RgbImage;

/// What to look for: the catalog name that detections will carry, and the words an
/// open-vocabulary model reads (by default the name with `_` as spaces: `bank_card` -> "bank card").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Query {
    /// Catalog name that this query's detections are labelled with, e.g. `bank_card`.
    pub label: String,
    /// Words an open-vocabulary model reads for it, e.g. "bank card".
    pub text: String,
}

impl Query {
    /// A query for `label` whose model text is the label with `_` as spaces (`bank_card` -> "bank card").
    pub fn new(label: impl Into<String>) -> Self {
        let label = label.into();
        let text = label.replace('_', " ");
        Query { label, text }
    }

    /// A query whose detections are labelled `label` but whose model text is `text`
    /// (for example the catalog phrase "bank card" for `bank_card`).
    pub fn with_text(label: impl Into<String>, text: impl Into<String>) -> Self {
        Query { label: label.into(), text: text.into() }
    }

    /// Queries from a comma-separated list such as `"mug, laptop,eraser"`; empty items are dropped.
    pub fn parse_list(list: &str) -> Vec<Query> {
        list.split(',').map(str::trim).filter(|s| !s.is_empty()).map(Query::new).collect()
    }

    /// One query per catalog object, with the catalog's phrase as its text.
    pub fn catalog(catalog: &Catalog) -> Vec<Query> {
        catalog.objects().iter().map(|o| Query::with_text(o.name.clone(), o.noun())).collect()
    }
}

/// Where ground truth's per-object visibility comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Visibility {
    /// Surface samples and ray casts (no rendering): fast, the thesis's simulator.
    RayCast,
    /// Rendered instance masks: visible pixels against the pixels the object covers alone.
    Masks,
}

impl std::str::FromStr for Visibility {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "raycast" => Ok(Visibility::RayCast),
            "mask" => Ok(Visibility::Masks),
            other => Err(format!("`{other}`: expected `raycast` (ray-cast visibility) or `mask` (rendered instance masks)")),
        }
    }
}

/// What a detector needs to see of a view, so that the robot renders only what is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Needs {
    /// The rendered RGB image.
    pub image: bool,
    /// The simulator's per-object visibility (ground truth only).
    pub visibility: Option<Visibility>,
}

impl Needs {
    /// Whether the view must be rendered.
    pub fn rendering(&self) -> bool {
        self.image || self.visibility == Some(Visibility::Masks)
    }
}

/// What the simulator knows about a view; only ground truth reads it.
#[derive(Debug, Clone, Copy)]
pub struct Truth<'a> {
    /// The objects placed on the table; `views` is indexed like its `objects`.
    pub scene: &'a Scene,
    /// `views[i]` is how `scene.objects[i]` looks from the camera.
    pub views: &'a [ObjectView],
}

/// One view of the robot's camera, with as much of it as the detector [`Needs`].
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The catalog whose names detections carry.
    pub catalog: &'a Catalog,
    /// The camera that took the view: image width and height in pixels and field of view.
    pub camera: &'a CameraModel,
    /// The rendered RGB image, when the detector needs it (see [`Needs::image`]).
    pub image: Option<&'a RgbImage>,
    /// The simulator's per-object visibility, when the detector needs it (ground truth only).
    pub truth: Option<Truth<'a>>,
    /// Seeds deliberate detector errors (ground truth's corruption); the same seed gives the
    /// same errors.
    pub seed: u64,
}

impl View<'_> {
    /// The image, or the error a detector that reads images gives without one.
    pub fn require_image(&self, detector: &str) -> Result<&RgbImage, VisionError> {
        self.image.ok_or_else(|| VisionError::ViewLacks { detector: detector.into(), what: "the rendered image" })
    }
    /// The simulator's truth, or the error ground truth gives without it.
    pub fn require_truth(&self, detector: &str) -> Result<Truth<'_>, VisionError> {
        self.truth.ok_or_else(|| VisionError::ViewLacks { detector: detector.into(), what: "the simulator's visibility" })
    }
}

/// What one view gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detected {
    /// Detections, left to right.
    pub detections: Vec<Detection>,
    /// A detector's dense evidence for the RL agent's `pixels` input (roep's detector: its
    /// class score maps, max-pooled), when it has some.
    pub features: Option<Vec<f32>>,
}

/// A detector, as the robot calls it: everything it knows in a view, labelled with catalog
/// names. One instance serves one thread (ONNX Runtime sessions run one image at a time).
pub trait Detector: Send {
    /// What the view must carry.
    fn needs(&self) -> Needs;
    /// Everything the detector finds in `view`; fails when the view lacks what it needs or inference fails.
    fn detect(&mut self, view: &View<'_>) -> Result<Detected, VisionError>;
    /// The layout of [`Detected::features`] (`[channels, height, width]`), for detectors whose
    /// features have a fixed shape.
    fn feature_shape(&self) -> Option<[usize; 3]> {
        None
    }
}

/// Builds detectors for worker threads; see [`crate::DetectorPool`].
pub trait DetectorSource<'c>: Send + Sync {
    /// What views must carry for the detectors this source hands out.
    fn needs(&self) -> Needs;
    /// A detector for one thread (a free one, or a new one).
    fn take(&self) -> Result<Box<dyn Detector + 'c>, VisionError>;
}

/// Rejects an empty query list or an empty query, which a detector cannot act on.
pub fn check_queries(queries: &[Query]) -> Result<(), VisionError> {
    if queries.is_empty() {
        return Err(VisionError::EmptyQueries);
    }
    match queries.iter().position(|q| q.label.trim().is_empty() || q.text.trim().is_empty()) {
        Some(index) => Err(VisionError::EmptyQuery { index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_text_replaces_underscores_and_lists_parse() {
        assert_eq!(Query::new("bank_card").text, "bank card");
        let qs = Query::parse_list(" mug,laptop, ,eraser ");
        assert_eq!(qs.iter().map(|q| q.label.as_str()).collect::<Vec<_>>(), ["mug", "laptop", "eraser"]);
    }

    #[test]
    fn empty_queries_are_rejected() {
        assert!(matches!(check_queries(&[]), Err(VisionError::EmptyQueries)));
        let qs = [Query::new("mug"), Query::with_text("x", " ")];
        assert!(matches!(check_queries(&qs), Err(VisionError::EmptyQuery { index: 1 })));
        assert!(check_queries(&[Query::new("mug")]).is_ok());
    }

    #[test]
    fn only_images_and_masks_need_rendering() {
        assert!(Needs { image: true, visibility: None }.rendering());
        assert!(Needs { image: false, visibility: Some(Visibility::Masks) }.rendering());
        assert!(!Needs { image: false, visibility: Some(Visibility::RayCast) }.rendering());
    }
}
