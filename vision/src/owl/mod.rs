//! OWL-ViT / OWLv2 open-vocabulary detection (Minderer et al. 2022, 2023) through ONNX Runtime.
//!
//! Expects the joint graph that `optimum-cli export onnx --task zero-shot-object-detection`
//! writes (names and shapes in vision/README.md):
//!
//! | tensor           | type    | shape            |                                       |
//! |------------------|---------|------------------|---------------------------------------|
//! | `input_ids`      | int64   | [Q, 16]          | CLIP BPE ids, 0-padded                |
//! | `attention_mask` | int64   | [Q, 16]          | 1 for real tokens                     |
//! | `pixel_values`   | float32 | [1, 3, S, S]     | S = 768 for OWL-ViT B/32 and B/16     |
//! | `logits`         | float32 | [1, N, Q]        | one row per predicted box             |
//! | `pred_boxes`     | float32 | [1, N, 4]        | (cx, cy, w, h), fractions of the input |
//!
//! `text_embeds` and `image_embeds` may be present and are not read. When the export fixed Q
//! (`--batch_size`), queries are padded up to it or run in chunks of it.
//!
//! Or the same model as two graphs ([`OwlConfig::text_model`]; `text_model.onnx` and
//! `image_model.onnx` in an export directory, written by `vision/export_owl_split.py`):
//!
//! | graph | inputs                                       | outputs                                   |
//! |-------|----------------------------------------------|-------------------------------------------|
//! | text  | `input_ids` [Q, 16], `attention_mask` [Q, 16] | `text_embeds` float32 [Q, D]              |
//! | image | `pixel_values` [1, 3, S, S], `text_embeds` [Q, D] | `logits` [1, N, Q], `pred_boxes` [1, N, 4] |
//!
//! With two graphs each query's text embedding is computed once and kept (keyed by its prompt
//! text), so a robot asking about the same objects view after view runs only the image graph.

pub mod postprocess;
pub mod preprocess;
pub mod tokenizer;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{Tensor, TensorElementType, TensorRef};

use crate::detection::Detection;
use crate::detector::{check_queries, Query};
use crate::error::VisionError;
use crate::image::RgbImage;
use crate::runtime::{self, RuntimeOptions, TensorSpec};

pub use tokenizer::ClipTokenizer;

/// The file name optimum gives the exported model inside its output directory.
pub const MODEL_FILE: &str = "model.onnx";
/// The split export's text graph.
pub const TEXT_MODEL_FILE: &str = "text_model.onnx";
/// The split export's image graph (vision encoder and detection heads).
pub const IMAGE_MODEL_FILE: &str = "image_model.onnx";
/// Side of `pixel_values` when the graph leaves it dynamic (OWL-ViT B/32 and B/16).
pub const DEFAULT_IMAGE_SIZE: u32 = 768;

const EXPORT_FIX: &str = "export OWL-ViT with `optimum-cli export onnx --model google/owlvit-base-patch32 \
     --task zero-shot-object-detection DIR` (see vision/README.md)";

/// How to build and run an [`OwlDetector`].
#[derive(Debug, Clone, PartialEq)]
pub struct OwlConfig {
    /// The ONNX model file: the joint graph, or the image graph when `text_model` is set.
    pub model: PathBuf,
    /// The text graph of a split export; its embeddings are cached per query.
    pub text_model: Option<PathBuf>,
    /// CLIP's `bpe_simple_vocab_16e6.txt.gz`; found by [`ClipTokenizer::locate`] when `None`.
    pub vocab: Option<PathBuf>,
    /// How ONNX Runtime runs the graphs (intra-op threads).
    pub runtime: RuntimeOptions,
    /// Boxes scoring below this (after the sigmoid) are dropped. OWL-ViT's own default is 0.1.
    pub score_threshold: f32,
    /// Per-label NMS overlap above which the weaker box is dropped.
    pub nms_iou: f32,
    /// The text each query is put into; `{}` is replaced by the query's text.
    pub prompt_template: String,
}

impl OwlConfig {
    /// A joint-graph config for `model` with OWL-ViT's defaults: score threshold 0.1, NMS IoU 0.3, prompt "a photo of a {}".
    pub fn new(model: impl Into<PathBuf>) -> Self {
        OwlConfig {
            model: model.into(),
            text_model: None,
            vocab: None,
            runtime: RuntimeOptions::default(),
            score_threshold: 0.1,
            nms_iou: 0.3,
            prompt_template: "a photo of a {}".into(),
        }
    }

    /// The text and image graphs of a split export.
    pub fn split(text: impl Into<PathBuf>, image: impl Into<PathBuf>) -> Self {
        let mut c = OwlConfig::new(image);
        c.text_model = Some(text.into());
        c
    }

    /// `DIR/text_model.onnx` + `DIR/image_model.onnx` when both are there, else `DIR/model.onnx`;
    /// the vocabulary is looked for in `DIR` first.
    pub fn from_dir(dir: &Path) -> Self {
        let (text, image) = (dir.join(TEXT_MODEL_FILE), dir.join(IMAGE_MODEL_FILE));
        let mut c = if text.is_file() && image.is_file() { OwlConfig::split(text, image) } else { OwlConfig::new(dir.join(MODEL_FILE)) };
        let v = dir.join(tokenizer::VOCAB_FILE);
        c.vocab = v.is_file().then_some(v);
        c
    }
}

/// Raw outputs of one run, before decoding.
#[derive(Debug, Clone, PartialEq)]
pub struct RawOutputs {
    /// [N, Q] row-major, Q = number of queries given.
    pub logits: Vec<f32>,
    /// [N, 4] (cx, cy, w, h).
    pub pred_boxes: Vec<f32>,
    /// N, the number of boxes the model predicted.
    pub num_boxes: usize,
    /// How the image was padded into the model's square input, to map boxes back to pixels.
    pub letterbox: preprocess::Letterbox,
}

/// The text graph of a split export and its cache.
struct TextGraph {
    session: Session,
    path: PathBuf,
    /// Query count the text graph was exported with, when fixed.
    batch: Option<usize>,
    /// Embedding width D.
    dim: usize,
    /// Prompt text -> embedding: each query is encoded once.
    cache: HashMap<String, Vec<f32>>,
    runs: u64,
}

/// An OWL-ViT detector on ONNX Runtime.
pub struct OwlDetector {
    /// The joint graph, or the image graph of a split export.
    session: Session,
    text: Option<TextGraph>,
    tokenizer: ClipTokenizer,
    config: OwlConfig,
    image_size: u32,
    /// Query count the (joint or image) graph was exported with, when fixed.
    text_batch: Option<usize>,
}

impl OwlDetector {
    /// Loads the model and checks its inputs and outputs against OWL-ViT's contract.
    pub fn new(config: OwlConfig) -> Result<Self, VisionError> {
        let session = runtime::session(&config.model, config.runtime)?;
        let path = config.model.as_path();
        let text = match &config.text_model {
            Some(t) => Some(TextGraph::load(t, config.runtime)?),
            None => None,
        };
        let queries_input = if text.is_some() {
            let dim = text.as_ref().map(|t| t.dim as i64);
            TensorSpec::new("text_embeds", TensorElementType::Float32, &[None, dim])
        } else {
            TensorSpec::new("input_ids", TensorElementType::Int64, &[None, Some(tokenizer::CONTEXT_LENGTH as i64)])
        };
        let mut input_specs =
            vec![queries_input, TensorSpec::new("pixel_values", TensorElementType::Float32, &[Some(1), Some(3), None, None])];
        if text.is_none() {
            input_specs.push(TensorSpec::new("attention_mask", TensorElementType::Int64, &[None, Some(tokenizer::CONTEXT_LENGTH as i64)]));
        }
        let inputs = runtime::check_outlets(path, "input", session.inputs(), &input_specs, EXPORT_FIX)?;
        runtime::check_outlets(
            path,
            "output",
            session.outputs(),
            &[
                TensorSpec::new("logits", TensorElementType::Float32, &[Some(1), None, None]),
                TensorSpec::new("pred_boxes", TensorElementType::Float32, &[Some(1), None, Some(4)]),
            ],
            EXPORT_FIX,
        )?;
        let (ids, pixels) = (&inputs[0], &inputs[1]);
        let image_size = match (pixels[2], pixels[3]) {
            (h, w) if h > 0 && w > 0 && h != w => {
                return Err(VisionError::ModelSignature {
                    path: path.into(),
                    what: "input `pixel_values`".into(),
                    expected: "a square image (S x S)".into(),
                    found: format!("{h} x {w}"),
                    fix: EXPORT_FIX.into(),
                })
            }
            (h, _) if h > 0 => h as u32,
            (_, w) if w > 0 => w as u32,
            _ => DEFAULT_IMAGE_SIZE,
        };
        let text_batch = (ids[0] > 0).then_some(ids[0] as usize);
        let vocab = match &config.vocab {
            Some(v) => v.clone(),
            None => ClipTokenizer::locate(config.model.parent())?,
        };
        let tokenizer = ClipTokenizer::from_file(&vocab)?;
        tracing::info!(model = %path.display(), image_size, ?text_batch, split = text.is_some(), "OWL-ViT model loaded");
        Ok(OwlDetector { session, text, tokenizer, config, image_size, text_batch })
    }

    /// Side of the square image the model reads.
    pub fn image_size(&self) -> u32 {
        self.image_size
    }

    /// The settings the detector was built with.
    pub fn config(&self) -> &OwlConfig {
        &self.config
    }

    /// Token ids and attention mask for one query, in the prompt template.
    pub fn tokens(&self, query: &Query) -> (Vec<i64>, Vec<i64>) {
        let text = self.config.prompt_template.replace("{}", &query.text);
        self.tokenizer.tokenize(&text, tokenizer::CONTEXT_LENGTH)
    }

    /// With a split export: how many queries have had their text embedding computed, and in
    /// how many runs of the text graph. `None` for a joint graph.
    pub fn text_encodings(&self) -> Option<(usize, u64)> {
        self.text.as_ref().map(|t| (t.cache.len(), t.runs))
    }

    /// Runs the graph and returns its logits and boxes for `queries`, undecoded.
    pub fn raw(&mut self, image: &RgbImage, queries: &[Query]) -> Result<RawOutputs, VisionError> {
        check_queries(queries)?;
        let (pixels, letterbox) = preprocess::pixel_values(image, self.image_size);
        let tokens: Vec<(Vec<i64>, Vec<i64>)> = queries.iter().map(|q| self.tokens(q)).collect();
        let chunk = self.text_batch.unwrap_or(queries.len());
        let mut per_chunk = Vec::new();
        if self.text.is_some() {
            let prompts: Vec<String> = queries.iter().map(|q| self.config.prompt_template.replace("{}", &q.text)).collect();
            let empty = self.tokenizer.tokenize("", tokenizer::CONTEXT_LENGTH);
            let text = self.text.as_mut().expect("checked above");
            text.encode(&prompts, &tokens, &empty)?;
            let dim = text.dim;
            let rows: Vec<Vec<f32>> = prompts.iter().map(|p| text.cache[p].clone()).collect();
            let zero = vec![0.0; dim];
            for part in rows.chunks(chunk) {
                let mut embeds = Vec::with_capacity(chunk * dim);
                for k in 0..chunk {
                    // Padding queries are zero vectors; their columns are dropped below.
                    embeds.extend_from_slice(part.get(k).unwrap_or(&zero));
                }
                per_chunk.push((part.len(), self.run_image(&pixels, embeds, chunk, dim)?));
            }
        } else {
            for part in tokens.chunks(chunk) {
                per_chunk.push((part.len(), self.run(&pixels, part, chunk)?));
            }
        }
        // Stitch the chunks' [N, chunk] logits into [N, Q].
        let num_boxes = per_chunk[0].1 .2;
        let q = queries.len();
        let mut logits = vec![0f32; num_boxes * q];
        let mut col = 0;
        for (used, (l, _, n, width)) in &per_chunk {
            if *n != num_boxes {
                return Err(self.inference_error(format!("box count changed between runs ({num_boxes} then {n})")));
            }
            for i in 0..num_boxes {
                logits[i * q + col..i * q + col + used].copy_from_slice(&l[i * width..i * width + used]);
            }
            col += used;
        }
        let pred_boxes = per_chunk.swap_remove(0).1 .1;
        Ok(RawOutputs { logits, pred_boxes, num_boxes, letterbox })
    }

    /// One inference: `part` padded with empty prompts to `width` queries. Returns
    /// (logits [N, width], boxes [N, 4], N, width).
    fn run(
        &mut self,
        pixels: &[f32],
        part: &[(Vec<i64>, Vec<i64>)],
        width: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, usize, usize), VisionError> {
        let ctx = tokenizer::CONTEXT_LENGTH;
        let empty = self.tokenizer.tokenize("", ctx);
        let mut ids = Vec::with_capacity(width * ctx);
        let mut mask = Vec::with_capacity(width * ctx);
        for k in 0..width {
            let (i, m) = part.get(k).unwrap_or(&empty);
            ids.extend_from_slice(i);
            mask.extend_from_slice(m);
        }
        let s = self.image_size as i64;
        let err = |e: ort::Error| e.to_string();
        let ids_t = Tensor::from_array((vec![width as i64, ctx as i64], ids)).map_err(err);
        let mask_t = Tensor::from_array((vec![width as i64, ctx as i64], mask)).map_err(err);
        let px_t = TensorRef::from_array_view(([1, 3, s, s], pixels)).map_err(err);
        let (ids_t, mask_t, px_t) = match (ids_t, mask_t, px_t) {
            (Ok(a), Ok(b), Ok(c)) => (a, b, c),
            (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => return Err(self.inference_error(e)),
        };
        let path = self.config.model.clone();
        let fail = |reason: String| VisionError::Inference { path: path.clone(), reason };
        let outputs = self
            .session
            .run(ort::inputs! {"input_ids" => ids_t, "pixel_values" => px_t, "attention_mask" => mask_t})
            .map_err(|e| fail(e.to_string()))?;
        read_heads(&path, &outputs, width)
    }

    /// One run of a split export's image graph on `width` text embeddings of width `dim`.
    fn run_image(
        &mut self,
        pixels: &[f32],
        embeds: Vec<f32>,
        width: usize,
        dim: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, usize, usize), VisionError> {
        let s = self.image_size as i64;
        let err = |e: ort::Error| e.to_string();
        let emb_t = Tensor::from_array((vec![width as i64, dim as i64], embeds)).map_err(err);
        let px_t = TensorRef::from_array_view(([1, 3, s, s], pixels)).map_err(err);
        let (emb_t, px_t) = match (emb_t, px_t) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => return Err(self.inference_error(e)),
        };
        let path = self.config.model.clone();
        let outputs = self
            .session
            .run(ort::inputs! {"pixel_values" => px_t, "text_embeds" => emb_t})
            .map_err(|e| VisionError::Inference { path: path.clone(), reason: e.to_string() })?;
        read_heads(&path, &outputs, width)
    }

    fn inference_error(&self, reason: String) -> VisionError {
        VisionError::Inference { path: self.config.model.clone(), reason }
    }
}

/// `logits` [1, N, width] and `pred_boxes` [1, N, 4] of one run.
fn read_heads(
    path: &Path,
    outputs: &ort::session::SessionOutputs,
    width: usize,
) -> Result<(Vec<f32>, Vec<f32>, usize, usize), VisionError> {
    let fail = |reason: String| VisionError::Inference { path: path.to_path_buf(), reason };
    let (lshape, logits) = outputs["logits"].try_extract_tensor::<f32>().map_err(|e| fail(format!("`logits`: {e}")))?;
    let (bshape, boxes) = outputs["pred_boxes"].try_extract_tensor::<f32>().map_err(|e| fail(format!("`pred_boxes`: {e}")))?;
    let n = bshape.get(1).copied().unwrap_or(0).max(0) as usize;
    if **lshape != [1, n as i64, width as i64] || **bshape != [1, n as i64, 4] {
        return Err(fail(format!(
            "outputs have shapes logits {:?} and pred_boxes {:?}; expected [1, N, {width}] and [1, N, 4]",
            &**lshape, &**bshape
        )));
    }
    Ok((logits.to_vec(), boxes.to_vec(), n, width))
}

impl TextGraph {
    fn load(path: &Path, options: RuntimeOptions) -> Result<Self, VisionError> {
        let session = runtime::session(path, options)?;
        let ctx = Some(tokenizer::CONTEXT_LENGTH as i64);
        let inputs = runtime::check_outlets(
            path,
            "input",
            session.inputs(),
            &[
                TensorSpec::new("input_ids", TensorElementType::Int64, &[None, ctx]),
                TensorSpec::new("attention_mask", TensorElementType::Int64, &[None, ctx]),
            ],
            EXPORT_FIX,
        )?;
        let outputs = runtime::check_outlets(
            path,
            "output",
            session.outputs(),
            &[TensorSpec::new("text_embeds", TensorElementType::Float32, &[None, None])],
            EXPORT_FIX,
        )?;
        let dim = outputs[0][1];
        if dim <= 0 {
            return Err(VisionError::ModelSignature {
                path: path.into(),
                what: "output `text_embeds`".into(),
                expected: "a fixed embedding width D ([Q, D])".into(),
                found: format!("{:?}", outputs[0]),
                fix: EXPORT_FIX.into(),
            });
        }
        let batch = (inputs[0][0] > 0).then_some(inputs[0][0] as usize);
        Ok(TextGraph { session, path: path.to_path_buf(), batch, dim: dim as usize, cache: HashMap::new(), runs: 0 })
    }

    /// Embeds the prompts not yet in the cache (`tokens[i]` belongs to `prompts[i]`).
    fn encode(&mut self, prompts: &[String], tokens: &[(Vec<i64>, Vec<i64>)], empty: &(Vec<i64>, Vec<i64>)) -> Result<(), VisionError> {
        let mut missing: Vec<usize> = Vec::new();
        for (i, p) in prompts.iter().enumerate() {
            if !self.cache.contains_key(p) && !missing.iter().any(|&j| prompts[j] == *p) {
                missing.push(i);
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        let ctx = tokenizer::CONTEXT_LENGTH;
        let width = self.batch.unwrap_or(missing.len());
        let fail = |reason: String| VisionError::Inference { path: self.path.clone(), reason };
        for part in missing.chunks(width) {
            let (mut ids, mut mask) = (Vec::with_capacity(width * ctx), Vec::with_capacity(width * ctx));
            for k in 0..width {
                let (i, m) = part.get(k).map(|&j| &tokens[j]).unwrap_or(empty);
                ids.extend_from_slice(i);
                mask.extend_from_slice(m);
            }
            let ids_t = Tensor::from_array((vec![width as i64, ctx as i64], ids)).map_err(|e| fail(e.to_string()))?;
            let mask_t = Tensor::from_array((vec![width as i64, ctx as i64], mask)).map_err(|e| fail(e.to_string()))?;
            let outputs =
                self.session.run(ort::inputs! {"input_ids" => ids_t, "attention_mask" => mask_t}).map_err(|e| fail(e.to_string()))?;
            let (shape, emb) = outputs["text_embeds"].try_extract_tensor::<f32>().map_err(|e| fail(format!("`text_embeds`: {e}")))?;
            if **shape != [width as i64, self.dim as i64] {
                return Err(fail(format!("`text_embeds` has shape {:?}; expected [{width}, {}]", &**shape, self.dim)));
            }
            for (k, &j) in part.iter().enumerate() {
                self.cache.insert(prompts[j].clone(), emb[k * self.dim..(k + 1) * self.dim].to_vec());
            }
            self.runs += 1;
        }
        Ok(())
    }
}

impl OwlDetector {
    /// Boxes for `queries` in `image`, best first per query.
    pub fn detect_image(&mut self, image: &RgbImage, queries: &[Query]) -> Result<Vec<Detection>, VisionError> {
        let raw = self.raw(image, queries)?;
        Ok(postprocess::decode(&raw.logits, &raw.pred_boxes, queries, &raw.letterbox, self.config.score_threshold, self.config.nms_iou))
    }
}

/// OWL-ViT as the robot's detector: every catalog object is a query.
pub struct OwlCatalogDetector {
    /// The OWL-ViT model that runs the queries.
    pub detector: OwlDetector,
    /// One query per catalog object, each with the catalog phrase as its text.
    pub queries: Vec<Query>,
}

impl crate::detector::Detector for OwlCatalogDetector {
    fn needs(&self) -> crate::detector::Needs {
        crate::detector::Needs { image: true, visibility: None }
    }
    fn detect(&mut self, view: &crate::detector::View<'_>) -> Result<crate::detector::Detected, VisionError> {
        let mut detections = self.detector.detect_image(view.require_image("owl")?, &self.queries)?;
        crate::ground_truth::sort_left_to_right(&mut detections);
        Ok(crate::detector::Detected { detections, features: None })
    }
}
