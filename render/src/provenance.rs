//! What a rendered PNG shows, stored inside it: the scene and the exact camera, as JSON in a
//! `tEXt` chunk named [`KEYWORD`]. `roep render` and `roep dataset` write it, and ground-truth
//! detection on a saved image (`roep detect IMAGE --detector gt`) reads it back, so an image
//! file is enough to reproduce its masks.

use std::io::BufReader;
use std::path::{Path, PathBuf};

use roep_sim::scene::{PlacedObject, Scene};
use roep_sim::world::Camera;
use roep_sim::Catalog;
use serde::{Deserialize, Serialize};

/// The `tEXt` keyword.
pub const KEYWORD: &str = "roep-view";

/// One object by catalog name, so the record survives catalog re-ordering.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordedObject {
    /// Catalog name of the object, e.g. `mug`.
    pub name: String,
    /// World x of the footprint's centre on the table, metres.
    pub x: f32,
    /// World y of the footprint's centre on the table, metres.
    pub y: f32,
    /// Rotation about the vertical axis, radians.
    pub yaw: f32,
}

/// The scene and camera of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewRecord {
    /// The objects on the table, in scene order (mask value `i + 1` is object `i`).
    pub objects: Vec<RecordedObject>,
    /// The exact camera the image was rendered from, jitter included.
    pub camera: Camera,
}

/// Why a view record could not be read from an image or turned back into a scene.
#[derive(Debug, thiserror::Error)]
pub enum ProvenanceError {
    /// The file could not be opened or decoded as a PNG.
    #[error("could not read {path}: {reason}")]
    Read {
        /// The image file.
        path: PathBuf,
        /// The I/O or PNG decoder error in words.
        reason: String,
    },
    /// The PNG has no `roep-view` text chunk.
    #[error(
        "{path} carries no roep view record (a PNG tEXt chunk `{KEYWORD}`): ground truth needs the \
         scene and camera, which `roep render --out` and `roep dataset` store in the images they write"
    )]
    Missing {
        /// The image file.
        path: PathBuf,
    },
    /// The record's text is not valid view-record JSON.
    #[error("{path}: the `{KEYWORD}` record is not valid: {reason}")]
    Invalid {
        /// The image file.
        path: PathBuf,
        /// The JSON parse error in words.
        reason: String,
    },
    /// The record names an object the catalog does not have.
    #[error("{path}: the record names object `{name}`, which is not in the catalog")]
    UnknownObject {
        /// The image file.
        path: PathBuf,
        /// The object name found in the record.
        name: String,
    },
}

impl ViewRecord {
    /// The record of `scene` seen from `camera`, naming each object by its name in `catalog`.
    pub fn new(catalog: &Catalog, scene: &Scene, camera: &Camera) -> Self {
        let objects =
            scene.objects.iter().map(|o| RecordedObject { name: catalog.get(o.id).name.clone(), x: o.x, y: o.y, yaw: o.yaw }).collect();
        ViewRecord { objects, camera: *camera }
    }

    /// The record as compact JSON, the text stored in the PNG chunk (empty if serialisation fails).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// The scene, its objects looked up in `catalog`; `path` names the image in errors.
    pub fn scene(&self, catalog: &Catalog, path: &Path) -> Result<Scene, ProvenanceError> {
        let objects = self
            .objects
            .iter()
            .map(|o| {
                let spec = catalog
                    .by_name(&o.name)
                    .ok_or_else(|| ProvenanceError::UnknownObject { path: path.to_path_buf(), name: o.name.clone() })?;
                Ok(PlacedObject { id: spec.id, x: o.x, y: o.y, yaw: o.yaw })
            })
            .collect::<Result<_, _>>()?;
        Ok(Scene { objects })
    }

    /// The record stored in the PNG at `path`.
    pub fn read(path: &Path) -> Result<ViewRecord, ProvenanceError> {
        let read_err = |reason: String| ProvenanceError::Read { path: path.to_path_buf(), reason };
        let file = std::fs::File::open(path).map_err(|e| read_err(e.to_string()))?;
        let mut reader = png::Decoder::new(BufReader::new(file)).read_info().map_err(|e| read_err(format!("not a PNG: {e}")))?;
        let find = |info: &png::Info| info.uncompressed_latin1_text.iter().find(|t| t.keyword == KEYWORD).map(|t| t.text.clone());
        let mut text = find(reader.info());
        if text.is_none() {
            // A writer may put text after the image data: read to the end and look again.
            let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
            reader.next_frame(&mut buf).map_err(|e| read_err(e.to_string()))?;
            reader.finish().map_err(|e| read_err(e.to_string()))?;
            text = find(reader.info());
        }
        let text = text.ok_or_else(|| ProvenanceError::Missing { path: path.to_path_buf() })?;
        serde_json::from_str(&text).map_err(|e| ProvenanceError::Invalid { path: path.to_path_buf(), reason: e.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::world::{CameraModel, PoseIndex};

    #[test]
    fn a_record_survives_a_png_round_trip_and_a_missing_one_is_named() {
        let catalog = Catalog::embedded();
        let scene = Scene { objects: vec![PlacedObject { id: catalog.by_name("mug").unwrap().id, x: 0.1, y: -0.2, yaw: 0.3 }] };
        let camera = Camera::of_pose(PoseIndex::new(4), CameraModel::default());
        let record = ViewRecord::new(catalog, &scene, &camera);
        let dir = std::env::temp_dir().join(format!("roep-provenance-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (with, without) = (dir.join("with.png"), dir.join("without.png"));
        crate::image::write_rgb_view(&with, 2, 1, &[0; 6], &record).unwrap();
        crate::image::write_rgb(&without, 2, 1, &[0; 6]).unwrap();
        let back = ViewRecord::read(&with).unwrap();
        assert_eq!(back, record);
        assert_eq!(back.scene(catalog, &with).unwrap(), scene);
        let e = ViewRecord::read(&without).unwrap_err();
        assert!(matches!(e, ProvenanceError::Missing { .. }) && e.to_string().contains("roep render"), "{e}");
        let mut bad = record.clone();
        bad.objects[0].name = "unicorn".into();
        assert!(bad.scene(catalog, &with).unwrap_err().to_string().contains("unicorn"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
