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

pub mod postprocess;
pub mod preprocess;
pub mod tokenizer;

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{Tensor, TensorElementType, TensorRef};

use crate::detection::Detection;
use crate::detector::{check_queries, Detector, Query};
use crate::error::VisionError;
use crate::image::RgbImage;
use crate::runtime::{self, RuntimeOptions, TensorSpec};

pub use tokenizer::ClipTokenizer;

/// The file name optimum gives the exported model inside its output directory.
pub const MODEL_FILE: &str = "model.onnx";
/// Side of `pixel_values` when the graph leaves it dynamic (OWL-ViT B/32 and B/16).
pub const DEFAULT_IMAGE_SIZE: u32 = 768;

const EXPORT_FIX: &str =
    "export OWL-ViT with `optimum-cli export onnx --model google/owlvit-base-patch32 \
     --task zero-shot-object-detection DIR` (see vision/README.md)";

/// How to build and run an [`OwlDetector`].
#[derive(Debug, Clone, PartialEq)]
pub struct OwlConfig {
    /// The ONNX model file.
    pub model: PathBuf,
    /// CLIP's `bpe_simple_vocab_16e6.txt.gz`; found by [`ClipTokenizer::locate`] when `None`.
    pub vocab: Option<PathBuf>,
    pub runtime: RuntimeOptions,
    /// Boxes scoring below this (after the sigmoid) are dropped. OWL-ViT's own default is 0.1.
    pub score_threshold: f32,
    /// Per-label NMS overlap above which the weaker box is dropped.
    pub nms_iou: f32,
    /// The text each query is put into; `{}` is replaced by the query's text.
    pub prompt_template: String,
}

impl OwlConfig {
    pub fn new(model: impl Into<PathBuf>) -> Self {
        OwlConfig {
            model: model.into(),
            vocab: None,
            runtime: RuntimeOptions::default(),
            score_threshold: 0.1,
            nms_iou: 0.3,
            prompt_template: "a photo of a {}".into(),
        }
    }

    /// `DIR/model.onnx`, with the vocabulary looked for in `DIR` first.
    pub fn from_dir(dir: &Path) -> Self {
        let mut c = OwlConfig::new(dir.join(MODEL_FILE));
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
    pub num_boxes: usize,
    pub letterbox: preprocess::Letterbox,
}

/// An OWL-ViT detector on ONNX Runtime.
pub struct OwlDetector {
    session: Session,
    tokenizer: ClipTokenizer,
    config: OwlConfig,
    image_size: u32,
    /// Query count the graph was exported with, when fixed.
    text_batch: Option<usize>,
}

impl OwlDetector {
    /// Loads the model and checks its inputs and outputs against OWL-ViT's contract.
    pub fn new(config: OwlConfig) -> Result<Self, VisionError> {
        let session = runtime::session(&config.model, config.runtime)?;
        let path = config.model.as_path();
        let inputs = runtime::check_outlets(
            path,
            "input",
            session.inputs(),
            &[
                TensorSpec::new(
                    "input_ids",
                    TensorElementType::Int64,
                    &[None, Some(tokenizer::CONTEXT_LENGTH as i64)],
                ),
                TensorSpec::new(
                    "pixel_values",
                    TensorElementType::Float32,
                    &[Some(1), Some(3), None, None],
                ),
                TensorSpec::new(
                    "attention_mask",
                    TensorElementType::Int64,
                    &[None, Some(tokenizer::CONTEXT_LENGTH as i64)],
                ),
            ],
            EXPORT_FIX,
        )?;
        runtime::check_outlets(
            path,
            "output",
            session.outputs(),
            &[
                TensorSpec::new("logits", TensorElementType::Float32, &[Some(1), None, None]),
                TensorSpec::new(
                    "pred_boxes",
                    TensorElementType::Float32,
                    &[Some(1), None, Some(4)],
                ),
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
        tracing::info!(model = %path.display(), image_size, ?text_batch, "OWL-ViT model loaded");
        Ok(OwlDetector {
            session,
            tokenizer,
            config,
            image_size,
            text_batch,
        })
    }

    /// Side of the square image the model reads.
    pub fn image_size(&self) -> u32 {
        self.image_size
    }

    pub fn config(&self) -> &OwlConfig {
        &self.config
    }

    /// Token ids and attention mask for one query, in the prompt template.
    pub fn tokens(&self, query: &Query) -> (Vec<i64>, Vec<i64>) {
        let text = self.config.prompt_template.replace("{}", &query.text);
        self.tokenizer.tokenize(&text, tokenizer::CONTEXT_LENGTH)
    }

    /// Runs the graph and returns its logits and boxes for `queries`, undecoded.
    pub fn raw(&mut self, image: &RgbImage, queries: &[Query]) -> Result<RawOutputs, VisionError> {
        check_queries(queries)?;
        let (pixels, letterbox) = preprocess::pixel_values(image, self.image_size);
        let tokens: Vec<(Vec<i64>, Vec<i64>)> = queries.iter().map(|q| self.tokens(q)).collect();
        let chunk = self.text_batch.unwrap_or(queries.len());
        let mut per_chunk = Vec::new();
        for part in tokens.chunks(chunk) {
            per_chunk.push((part.len(), self.run(&pixels, part, chunk)?));
        }
        // Stitch the chunks' [N, chunk] logits into [N, Q].
        let num_boxes = per_chunk[0].1 .2;
        let q = queries.len();
        let mut logits = vec![0f32; num_boxes * q];
        let mut col = 0;
        for (used, (l, _, n, width)) in &per_chunk {
            if *n != num_boxes {
                return Err(self.inference_error(format!(
                    "box count changed between runs ({num_boxes} then {n})"
                )));
            }
            for i in 0..num_boxes {
                logits[i * q + col..i * q + col + used]
                    .copy_from_slice(&l[i * width..i * width + used]);
            }
            col += used;
        }
        let pred_boxes = per_chunk.swap_remove(0).1 .1;
        Ok(RawOutputs {
            logits,
            pred_boxes,
            num_boxes,
            letterbox,
        })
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
        let fail = |reason: String| VisionError::Inference {
            path: path.clone(),
            reason,
        };
        let outputs = self
            .session
            .run(ort::inputs! {"input_ids" => ids_t, "pixel_values" => px_t, "attention_mask" => mask_t})
            .map_err(|e| fail(e.to_string()))?;
        let (lshape, logits) = outputs["logits"]
            .try_extract_tensor::<f32>()
            .map_err(|e| fail(format!("`logits`: {e}")))?;
        let (bshape, boxes) = outputs["pred_boxes"]
            .try_extract_tensor::<f32>()
            .map_err(|e| fail(format!("`pred_boxes`: {e}")))?;
        let n = bshape.get(1).copied().unwrap_or(0).max(0) as usize;
        if **lshape != [1, n as i64, width as i64] || **bshape != [1, n as i64, 4] {
            return Err(fail(format!(
                "outputs have shapes logits {:?} and pred_boxes {:?}; expected [1, N, {width}] and [1, N, 4]",
                &**lshape, &**bshape
            )));
        }
        Ok((logits.to_vec(), boxes.to_vec(), n, width))
    }

    fn inference_error(&self, reason: String) -> VisionError {
        VisionError::Inference {
            path: self.config.model.clone(),
            reason,
        }
    }
}

impl Detector for OwlDetector {
    fn detect(
        &mut self,
        image: &RgbImage,
        queries: &[Query],
    ) -> Result<Vec<Detection>, VisionError> {
        let raw = self.raw(image, queries)?;
        Ok(postprocess::decode(
            &raw.logits,
            &raw.pred_boxes,
            queries,
            &raw.letterbox,
            self.config.score_threshold,
            self.config.nms_iou,
        ))
    }
}
