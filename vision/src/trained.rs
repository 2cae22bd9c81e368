//! roep's own detector: a CenterNet-style network trained on roep's renders
//! (vision/train/), run through ONNX Runtime. One heatmap per catalog object; a peak is an
//! object centre, read with its box size and sub-cell offset.
//!
//! A model directory holds `model.onnx` and `config.json` (classes in output order, stride,
//! score threshold, how it was trained); `SHA256SUMS` beside them is checked by setup.

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{TensorElementType, TensorRef};
use roep_sim::catalog::{Catalog, ObjectId};
use serde::Deserialize;

use crate::detection::{BBox, Detection};
use crate::detector::{check_queries, Detected, Detector, Needs, Query, View};
use crate::error::VisionError;
use crate::image::RgbImage;
use crate::runtime::{self, check_outlets, RuntimeOptions, TensorSpec};

/// Names the model directory explicitly.
pub const DETECTOR_ENV: &str = "ROEP_DETECTOR";
/// Where the shipped model lives in the repository.
pub const SHIPPED_DIR: &str = "vision/models/roep-det";
/// The model format this code reads.
const FORMAT: &str = "roep-centernet-1";
/// Boxes of one class overlapping more than this are one object (the better-scored is kept).
const SAME_OBJECT_IOU: f32 = 0.5;

#[derive(Debug, Clone, Deserialize)]
struct ConfigFile {
    format: String,
    classes: Vec<String>,
    stride: u32,
    score_threshold: f32,
    /// Per-class thresholds chosen on validation renders; classes not named use `score_threshold`.
    #[serde(default)]
    class_thresholds: std::collections::BTreeMap<String, f32>,
    input: InputSpec,
}

#[derive(Debug, Clone, Deserialize)]
struct InputSpec {
    shape: [i64; 4],
}

/// The largest square input a detector config may ask for, pixels.
const MAX_INPUT: u32 = 4096;

/// A detector `config.json`, checked: catalog classes without repeats, a square input that is a
/// multiple of the stride, and a threshold in 0..=1 for every class.
#[derive(Debug, Clone, PartialEq)]
struct Config {
    classes: Vec<ObjectId>,
    stride: u32,
    size: u32,
    thresholds: Vec<f32>,
}

impl Config {
    /// Parses and checks `text`; the error says what was expected (and the line for bad JSON).
    fn parse(text: &str, catalog: &Catalog) -> Result<Config, String> {
        let cfg: ConfigFile = serde_json::from_str(text).map_err(|e| format!("line {}: {e}", e.line()))?;
        if cfg.format != FORMAT {
            return Err(format!("format `{}`, expected `{FORMAT}`", cfg.format));
        }
        if cfg.classes.is_empty() || cfg.classes.len() > catalog.len() {
            return Err(format!("{} classes, expected 1 to {} catalog objects", cfg.classes.len(), catalog.len()));
        }
        let mut classes = Vec::with_capacity(cfg.classes.len());
        for n in &cfg.classes {
            let id = catalog.by_name(n).map(|o| o.id).ok_or_else(|| format!("class `{n}` is not a catalog object"))?;
            if classes.contains(&id) {
                return Err(format!("class `{n}` is listed twice"));
            }
            classes.push(id);
        }
        let [batch, channels, h, w] = cfg.input.shape;
        let fits = batch == 1 && channels == 3 && h == w && (1..=MAX_INPUT as i64).contains(&h);
        if !fits || cfg.stride == 0 || h % cfg.stride as i64 != 0 {
            return Err(format!(
                "input shape {:?} with stride {}: expected [1,3,S,S] with S at most {MAX_INPUT} and a multiple of the stride",
                cfg.input.shape, cfg.stride
            ));
        }
        if let Some(n) = cfg.class_thresholds.keys().find(|n| !cfg.classes.contains(n)) {
            return Err(format!("class_thresholds names `{n}`, which is not in classes"));
        }
        let thresholds: Vec<f32> =
            cfg.classes.iter().map(|n| cfg.class_thresholds.get(n).copied().unwrap_or(cfg.score_threshold)).collect();
        if let Some((n, t)) = cfg.classes.iter().zip(&thresholds).find(|(_, t)| !(0.0..=1.0).contains(*t)) {
            return Err(format!("the threshold of `{n}` is {t}: expected a score between 0 and 1"));
        }
        Ok(Config { classes, stride: cfg.stride, size: h as u32, thresholds })
    }
}

/// One object the network found, before it is named for a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Found {
    /// The catalog object whose heatmap the peak is on.
    pub object: ObjectId,
    /// Peak score in 0..1 (the class heatmap after its sigmoid).
    pub score: f32,
    /// The object's box in pixels of the square input image.
    pub bbox: BBox,
}

/// roep's trained detector on ONNX Runtime: a square image of [`Self::input_size`] pixels in, objects above their class thresholds out.
pub struct TrainedDetector<'c> {
    catalog: &'c Catalog,
    session: Session,
    path: PathBuf,
    classes: Vec<ObjectId>,
    stride: u32,
    size: u32,
    /// Score each class needs, in class order.
    thresholds: Vec<f32>,
    /// `features`' shape without the batch: [channels, height, width].
    feature_shape: [usize; 3],
}

impl<'c> TrainedDetector<'c> {
    /// `$ROEP_DETECTOR`, else the shipped model in the repository found from the executable
    /// ([`roep_locate::roots`]).
    pub fn locate() -> Result<PathBuf, VisionError> {
        runtime::locate_dir(DETECTOR_ENV, Path::new(SHIPPED_DIR), "model.onnx").map_err(|_| VisionError::DetectorConfig {
            path: PathBuf::from(SHIPPED_DIR),
            reason: "not found in the repository this roep runs from (the model is committed there); set ROEP_DETECTOR to its directory"
                .into(),
        })
    }

    /// Loads `dir/model.onnx` with `dir/config.json`; every class must be a catalog object.
    pub fn load(dir: &Path, catalog: &'c Catalog, options: RuntimeOptions) -> Result<Self, VisionError> {
        verify_checksums(dir)?;
        let cfg_path = dir.join("config.json");
        let bad = |reason: String| VisionError::DetectorConfig { path: cfg_path.clone(), reason };
        if std::fs::metadata(&cfg_path).map(|m| m.len() > MAX_CONFIG_BYTES).unwrap_or(false) {
            return Err(bad(format!("larger than {MAX_CONFIG_BYTES} bytes; a detector config is a few hundred")));
        }
        let text = std::fs::read_to_string(&cfg_path)
            .map_err(|e| bad(format!("cannot read it: {e} (a detector directory holds model.onnx and config.json)")))?;
        let cfg = Config::parse(&text, catalog).map_err(bad)?;
        let path = dir.join("model.onnx");
        let session = runtime::session(&path, options)?;
        let (s, c, cells) = (cfg.size as i64, cfg.classes.len() as i64, (cfg.size / cfg.stride) as i64);
        let fix = "re-export it with vision/train/train.py";
        check_outlets(
            &path,
            "input",
            session.inputs(),
            &[TensorSpec::new("image", TensorElementType::Float32, &[Some(1), Some(3), Some(s), Some(s)])],
            fix,
        )?;
        let out = check_outlets(
            &path,
            "output",
            session.outputs(),
            &[
                TensorSpec::new("peaks", TensorElementType::Float32, &[Some(1), Some(c), Some(cells), Some(cells)]),
                TensorSpec::new("size", TensorElementType::Float32, &[Some(1), Some(2), Some(cells), Some(cells)]),
                TensorSpec::new("offset", TensorElementType::Float32, &[Some(1), Some(2), Some(cells), Some(cells)]),
                TensorSpec::new("features", TensorElementType::Float32, &[Some(1), None, None, None]),
            ],
            fix,
        )?;
        let dims = &out[3][1..];
        if dims.iter().any(|&d| d <= 0) {
            return Err(VisionError::DetectorConfig {
                path: path.clone(),
                reason: format!("output `features` has shape {:?}: it needs fixed sizes ({fix})", out[3]),
            });
        }
        let feature_shape = [dims[0] as usize, dims[1] as usize, dims[2] as usize];
        let Config { classes, stride, size, thresholds } = cfg;
        Ok(TrainedDetector { catalog, session, path, classes, stride, size, thresholds, feature_shape })
    }

    /// The shipped model (or `$ROEP_DETECTOR`).
    pub fn shipped(catalog: &'c Catalog, options: RuntimeOptions) -> Result<Self, VisionError> {
        Self::load(&Self::locate()?, catalog, options)
    }

    /// The `model.onnx` file the session was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The side of the square image the network reads.
    pub fn input_size(&self) -> u32 {
        self.size
    }

    /// The catalog objects the model detects, in the order of its `peaks` channels.
    pub fn classes(&self) -> &[ObjectId] {
        &self.classes
    }

    /// The score `object` needs to be reported.
    pub fn threshold(&self, object: ObjectId) -> Option<f32> {
        self.classes.iter().position(|&c| c == object).map(|i| self.thresholds[i])
    }

    /// One threshold for every class instead of the calibrated ones.
    pub fn set_threshold(&mut self, t: f32) {
        self.thresholds.iter_mut().for_each(|x| *x = t);
    }

    /// Everything at or above its class's threshold.
    fn confident(&mut self, image: &RgbImage) -> Result<Vec<Found>, VisionError> {
        Ok(self.confident_run(image, false)?.0)
    }

    /// [`Self::confident`], and the features too when `features` is set, from one run.
    fn confident_run(&mut self, image: &RgbImage, features: bool) -> Result<(Vec<Found>, Vec<f32>), VisionError> {
        let lowest = self.thresholds.iter().copied().fold(f32::INFINITY, f32::min);
        let (mut found, feats) = self.run(image, lowest, features)?;
        found.retain(|f| self.threshold(f.object).is_some_and(|t| f.score >= t));
        Ok((found, feats))
    }

    /// Found objects as detections labelled with catalog names.
    fn labelled(&self, found: Vec<Found>) -> Vec<Detection> {
        found
            .into_iter()
            .map(|f| Detection { label: self.catalog.get(f.object).name.clone(), score: f.score, bbox: Some(f.bbox) })
            .collect()
    }

    /// Length of [`Self::features`]' vector.
    pub fn feature_len(&self) -> usize {
        self.feature_shape.iter().product()
    }

    /// [`Self::features`]' layout: `[channels, height, width]`, channel-major.
    pub fn feature_shape(&self) -> [usize; 3] {
        self.feature_shape
    }

    /// Every object scoring at least `min_score`, best first, one box per object.
    pub fn find(&mut self, image: &RgbImage, min_score: f32) -> Result<Vec<Found>, VisionError> {
        Ok(self.run(image, min_score, false)?.0)
    }

    /// The detector's dense class evidence for `image`: its per-class score maps before peak
    /// suppression, max-pooled to 4x4 (what the RL agent's pixel observation reads).
    pub fn features(&mut self, image: &RgbImage) -> Result<Vec<f32>, VisionError> {
        Ok(self.run(image, f32::INFINITY, true)?.1)
    }

    fn run(&mut self, image: &RgbImage, min_score: f32, features: bool) -> Result<(Vec<Found>, Vec<f32>), VisionError> {
        let s = self.size;
        if image.width() != s || image.height() != s {
            return Err(VisionError::Image {
                what: format!("size for the detector {}", self.path.display()),
                expected: format!("{s}x{s} (render at that size: roep render --size {s}x{s})"),
                found: format!("{}x{}", image.width(), image.height()),
            });
        }
        // NCHW float 0..255: the graph normalises.
        let plane = (s * s) as usize;
        let mut pixels = vec![0f32; 3 * plane];
        for (i, px) in image.data().chunks_exact(3).enumerate() {
            pixels[i] = px[0] as f32;
            pixels[plane + i] = px[1] as f32;
            pixels[2 * plane + i] = px[2] as f32;
        }
        let path = self.path.clone();
        let fail = |reason: String| VisionError::Inference { path: path.clone(), reason };
        let input = TensorRef::from_array_view(([1i64, 3, s as i64, s as i64], pixels.as_slice())).map_err(|e| fail(e.to_string()))?;
        let outputs = self.session.run(ort::inputs! {"image" => input}).map_err(|e| fail(e.to_string()))?;
        let read = |name: &str| -> Result<Vec<f32>, VisionError> {
            let (_, data) = outputs[name].try_extract_tensor::<f32>().map_err(|e| fail(format!("`{name}`: {e}")))?;
            Ok(data.to_vec())
        };
        let feats = if features { read("features")? } else { Vec::new() };
        if !min_score.is_finite() {
            return Ok((Vec::new(), feats));
        }
        let (peaks, size, offset) = (read("peaks")?, read("size")?, read("offset")?);
        drop(outputs);
        Ok((decode(&peaks, &size, &offset, &self.classes, self.stride, min_score), feats))
    }

    /// Everything the detector sees at its own threshold, labelled with catalog names.
    pub fn detect_all(&mut self, image: &RgbImage) -> Result<Vec<Detection>, VisionError> {
        let found = self.confident(image)?;
        Ok(self.labelled(found))
    }

    /// [`Self::detect_all`] and [`Self::features`] from one run of the network.
    pub fn detect_with_features(&mut self, image: &RgbImage) -> Result<(Vec<Detection>, Vec<f32>), VisionError> {
        let (found, feats) = self.confident_run(image, true)?;
        Ok((self.labelled(found), feats))
    }
}

/// Boxes from the network's outputs: every peak scoring at least `min_score`, best first, one
/// box per object (overlapping boxes of a class are merged into the better-scored one).
/// `peaks` is [C, cells, cells], `size` and `offset` [2, cells, cells].
fn decode(peaks: &[f32], size: &[f32], offset: &[f32], classes: &[ObjectId], stride: u32, min_score: f32) -> Vec<Found> {
    let plane = size.len() / 2;
    let cells = (plane as f64).sqrt() as usize;
    let stride = stride as f32;
    let mut found: Vec<Found> = Vec::new();
    for (k, &score) in peaks.iter().enumerate() {
        if score < min_score || score <= 0.0 {
            continue;
        }
        let (class, cell) = (k / plane, k % plane);
        let (iy, ix) = (cell / cells, cell % cells);
        let cx = (ix as f32 + offset[cell]) * stride;
        let cy = (iy as f32 + offset[plane + cell]) * stride;
        let (w, h) = (size[cell], size[plane + cell]);
        let bbox = BBox::from_corners(cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0);
        found.push(Found { object: classes[class], score, bbox });
    }
    found.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Found> = Vec::with_capacity(found.len());
    for f in found {
        if !kept.iter().any(|k| k.object == f.object && k.bbox.iou(&f.bbox) > SAME_OBJECT_IOU) {
            kept.push(f);
        }
    }
    kept
}

impl TrainedDetector<'_> {
    /// Detections of the queried classes; a query's label must be a catalog object the model
    /// knows (map free words first with [`crate::text::Vocabulary`]).
    pub fn detect_image(&mut self, image: &RgbImage, queries: &[Query]) -> Result<Vec<Detection>, VisionError> {
        check_queries(queries)?;
        let mut wanted = Vec::with_capacity(queries.len());
        for q in queries {
            match self.catalog.by_name(&q.label).map(|o| o.id).filter(|id| self.classes.contains(id)) {
                Some(id) => wanted.push((id, q.label.clone())),
                None => {
                    let classes: Vec<&str> = self.classes.iter().map(|&c| self.catalog.get(c).name.as_str()).collect();
                    return Err(VisionError::NotAClass { label: q.label.clone(), classes: classes.join(", ") });
                }
            }
        }
        Ok(self
            .confident(image)?
            .into_iter()
            .filter_map(|f| {
                wanted.iter().find(|(id, _)| *id == f.object).map(|(_, label)| Detection {
                    label: label.clone(),
                    score: f.score,
                    bbox: Some(f.bbox),
                })
            })
            .collect())
    }
}

impl Detector for TrainedDetector<'_> {
    fn needs(&self) -> Needs {
        Needs { image: true, visibility: None }
    }

    /// Every class at its calibrated threshold, and the pooled class score maps.
    fn detect(&mut self, view: &View<'_>) -> Result<Detected, VisionError> {
        let (detections, features) = self.detect_with_features(view.require_image("trained")?)?;
        Ok(Detected { detections, features: Some(features) })
    }

    fn feature_shape(&self) -> Option<[usize; 3]> {
        Some(self.feature_shape)
    }
}

/// The largest detector `config.json` read.
const MAX_CONFIG_BYTES: u64 = 1 << 20;

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks every file `dir/SHA256SUMS` lists (`sha256sum` format) against its contents, at load
/// time: a model changed after setup verified it is refused instead of seeing nothing. A
/// directory without the file (a model being trained) is not checked.
pub fn verify_checksums(dir: &Path) -> Result<(), VisionError> {
    let sums = dir.join("SHA256SUMS");
    let Ok(text) = std::fs::read_to_string(&sums) else { return Ok(()) };
    let bad = |line: usize, reason: String| VisionError::DetectorConfig { path: sums.clone(), reason: format!("line {line}: {reason}") };
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (sum, name) = line.split_once("  ").ok_or_else(|| bad(i + 1, "expected `<sha256>  <file>`".into()))?;
        let name = name.trim_start_matches('*');
        if sum.len() != 64 || !sum.bytes().all(|b| b.is_ascii_hexdigit()) || name.contains('/') || name.starts_with('.') {
            return Err(bad(i + 1, "expected 64 hexadecimal digits, two spaces and a file name in this directory".into()));
        }
        let path = dir.join(name);
        let bytes = std::fs::read(&path).map_err(|e| bad(i + 1, format!("cannot read {}: {e}", path.display())))?;
        let got = sha256_hex(&bytes);
        if !got.eq_ignore_ascii_case(sum) {
            return Err(VisionError::DetectorConfig {
                path,
                reason: format!(
                    "its SHA-256 is {}..., SHA256SUMS expects {}...: the file was changed; restore it (git checkout) or retrain",
                    &got[..12],
                    &sum[..12]
                ),
            });
        }
    }
    Ok(())
}

/// The SHA-256 (hex) of `dir/model.onnx`: what a `pixels` RL checkpoint records of the
/// detector whose features it was trained on.
pub fn model_checksum(dir: &Path) -> Result<String, VisionError> {
    let path = dir.join("model.onnx");
    let bytes =
        std::fs::read(&path).map_err(|e| VisionError::DetectorConfig { path: path.clone(), reason: format!("cannot read it: {e}") })?;
    Ok(sha256_hex(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_decode_to_boxes_best_first_with_duplicates_merged() {
        let c = Catalog::embedded();
        let classes = [c.by_name("mug").unwrap().id, c.by_name("eraser").unwrap().id];
        let cells = 4;
        let plane = cells * cells;
        let mut peaks = vec![0.0; 2 * plane];
        let mut size = vec![0.0; 2 * plane];
        let mut offset = vec![0.0; 2 * plane];
        let mut put = |class: usize, iy: usize, ix: usize, score: f32, wh: (f32, f32), off: (f32, f32)| {
            let cell = iy * cells + ix;
            peaks[class * plane + cell] = score;
            (size[cell], size[plane + cell]) = wh;
            (offset[cell], offset[plane + cell]) = off;
        };
        put(0, 1, 2, 0.9, (8.0, 4.0), (0.5, 0.25)); // mug centred at (10, 5) in pixels, stride 4
        put(0, 1, 1, 0.6, (8.0, 4.0), (1.5, 0.25)); // the same mug again: merged
        put(1, 3, 0, 0.7, (2.0, 2.0), (0.0, 0.0)); // an eraser at (0, 12)
        put(1, 0, 0, 0.2, (2.0, 2.0), (0.0, 0.0)); // below the score asked for
        let found = decode(&peaks, &size, &offset, &classes, 4, 0.3);
        assert_eq!(found.len(), 2, "{found:?}");
        assert_eq!(found[0].object, classes[0]);
        assert_eq!(found[0].bbox, BBox::from_corners(6.0, 3.0, 14.0, 7.0));
        assert_eq!(found[1].object, classes[1]);
        assert_eq!(found[1].bbox, BBox::from_corners(-1.0, 11.0, 1.0, 13.0));
    }

    const SHIPPED_CONFIG: &str = include_str!("../models/roep-det/config.json");

    #[test]
    fn the_shipped_config_parses() {
        let cfg = Config::parse(SHIPPED_CONFIG, Catalog::embedded()).unwrap();
        assert_eq!((cfg.size, cfg.classes.len()), (256, Catalog::embedded().len()));
    }

    #[test]
    fn repeated_classes_huge_inputs_and_out_of_range_thresholds_are_refused() {
        let c = Catalog::embedded();
        let cfg = |classes: &str, side: i64, threshold: f32| {
            format!(
                r#"{{"format": "{FORMAT}", "classes": [{classes}], "stride": 4, "score_threshold": {threshold}, "input": {{"shape": [1, 3, {side}, {side}]}}}}"#
            )
        };
        assert!(Config::parse(&cfg(r#""mug""#, 256, 0.3), c).is_ok());
        assert!(Config::parse(&cfg(r#""mug", "mug""#, 256, 0.3), c).unwrap_err().contains("listed twice"));
        // 2^32 + 256 used to pass the checks and truncate to a 256-pixel input.
        assert!(Config::parse(&cfg(r#""mug""#, (1 << 32) + 256, 0.3), c).unwrap_err().contains("at most 4096"));
        assert!(Config::parse(&cfg(r#""mug""#, 256, -0.5), c).unwrap_err().contains("between 0 and 1"));
        assert!(Config::parse(&cfg("", 256, 0.3), c).unwrap_err().contains("0 classes"));
    }

    /// A JSON value of any kind, small enough to print when a case fails.
    fn any_json() -> impl proptest::strategy::Strategy<Value = serde_json::Value> {
        use proptest::prelude::*;
        let leaf = prop_oneof![
            Just(serde_json::Value::Null),
            any::<bool>().prop_map(serde_json::Value::from),
            any::<i64>().prop_map(serde_json::Value::from),
            any::<f64>().prop_filter("finite", |f| f.is_finite()).prop_map(serde_json::Value::from),
            prop_oneof![Just(0.0), Just(-1.0), Just(1.5), Just(1e39)].prop_map(serde_json::Value::from),
            "[a-z_]{0,12}".prop_map(serde_json::Value::from),
        ];
        leaf.prop_recursive(2, 8, 4, |inner| prop::collection::vec(inner, 0..5).prop_map(serde_json::Value::from))
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

        /// Any text at all: an error or a config, never a panic.
        #[test]
        fn any_text_is_a_config_or_an_error(text in "\\PC{0,300}") {
            let _ = Config::parse(&text, Catalog::embedded());
        }

        /// The shipped config with one field replaced by anything: when it parses, every class
        /// is a distinct catalog object, the input is a multiple of the stride and each
        /// threshold is a score.
        #[test]
        fn a_config_that_parses_is_one_the_detector_can_run(
            field in proptest::sample::select(vec!["format", "classes", "stride", "score_threshold", "class_thresholds", "input"]),
            value in any_json(),
            shape in proptest::collection::vec(-2i64..70_000, 4),
        ) {
            let mut v: serde_json::Value = serde_json::from_str(SHIPPED_CONFIG).unwrap();
            v[field] = if field == "input" { serde_json::json!({ "shape": shape }) } else { value };
            if let Ok(cfg) = Config::parse(&v.to_string(), Catalog::embedded()) {
                let mut seen = cfg.classes.clone();
                seen.sort();
                seen.dedup();
                proptest::prop_assert_eq!(seen.len(), cfg.classes.len());
                proptest::prop_assert!(cfg.stride > 0 && cfg.size % cfg.stride == 0 && cfg.size <= MAX_INPUT);
                proptest::prop_assert_eq!(cfg.thresholds.len(), cfg.classes.len());
                proptest::prop_assert!(cfg.thresholds.iter().all(|t| (0.0..=1.0).contains(t)));
            }
        }
    }

    fn model_dir(name: &str, config: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("roep-trained-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.json"), config).unwrap();
        dir
    }

    #[test]
    fn bad_model_directories_are_errors_that_say_what_is_wrong() {
        let c = Catalog::embedded();
        let opts = RuntimeOptions { threads: 1 };
        let err = |dir: &Path| TrainedDetector::load(dir, c, opts).err().expect("must fail").to_string();
        let missing = err(Path::new("/nonexistent/roep-det"));
        assert!(missing.contains("/nonexistent/roep-det/config.json") && missing.contains("cannot read"), "{missing}");
        let cfg = |classes: &str, format: &str| {
            format!(
                r#"{{"format": "{format}", "classes": [{classes}], "stride": 4, "score_threshold": 0.3, "input": {{"shape": [1, 3, 256, 256]}}}}"#
            )
        };
        let d = model_dir("format", &cfg(r#""mug""#, "yolo-9"));
        assert!(err(&d).contains("expected `roep-centernet-1`"));
        let d = model_dir("class", &cfg(r#""mug", "unicorn""#, FORMAT));
        assert!(err(&d).contains("class `unicorn` is not a catalog object"));
        let d = model_dir("syntax", "{\n  \"format\": ");
        assert!(err(&d).contains("line 2"), "{}", err(&d));
        let d = model_dir("nomodel", &cfg(r#""mug""#, FORMAT));
        assert!(err(&d).contains("model.onnx") && err(&d).contains("no such file"), "{}", err(&d));
    }

    #[test]
    fn the_shipped_model_loads_with_a_class_per_catalog_object() {
        let c = Catalog::embedded();
        let mut d = TrainedDetector::shipped(c, RuntimeOptions { threads: 1 }).expect("the model is committed");
        assert_eq!(d.classes().len(), c.len());
        assert_eq!(d.input_size(), 256);
        assert!(d.feature_len() > 0);
        // An empty grey room has nothing to find; a wrong size is refused.
        let grey = RgbImage::filled(256, 256, [128, 128, 128]).unwrap();
        assert!(d.detect_all(&grey).unwrap().is_empty());
        assert_eq!(d.features(&grey).unwrap().len(), d.feature_len());
        let (none, feats) = d.detect_with_features(&grey).unwrap();
        assert!(none.is_empty());
        assert_eq!(feats, d.features(&grey).unwrap(), "one run gives the same features");
        let small = RgbImage::filled(64, 64, [0, 0, 0]).unwrap();
        assert!(d.detect_all(&small).unwrap_err().to_string().contains("256x256"));
        let err = d.detect_image(&grey, &[Query::new("giraffe")]).unwrap_err().to_string();
        assert!(err.contains("`giraffe` is not one of the detector's classes"), "{err}");
    }

    #[test]
    fn a_changed_model_file_is_refused_at_load() {
        let dir = std::env::temp_dir().join(format!("roep-sums-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("model.onnx"), b"weights").unwrap();
        std::fs::write(dir.join("SHA256SUMS"), format!("{}  model.onnx\n", sha256_hex(b"weights"))).unwrap();
        verify_checksums(&dir).unwrap();
        std::fs::write(dir.join("model.onnx"), b"weightz").unwrap();
        let e = verify_checksums(&dir).unwrap_err().to_string();
        assert!(e.contains("model.onnx") && e.contains("was changed"), "{e}");
        std::fs::write(dir.join("SHA256SUMS"), "zz  ../etc/passwd\n").unwrap();
        let e = verify_checksums(&dir).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
        // The shipped detector passes.
        verify_checksums(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models/roep-det")).unwrap();
    }
}
