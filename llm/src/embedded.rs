//! The default backend: a GGUF model run in-process by candle's quantized llama.

use crate::stop::StopMatcher;
use crate::tokenizer::{GgufTokenizer, Utf8Stream};
use crate::{locate_model, BackendId, ChatTemplate, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Prompt};
use candle_core::quantized::gguf_file;
use candle_core::{Device, Tensor};
use candle_transformers::generation::{LogitsProcessor, Sampling};
use candle_transformers::models::quantized_llama::{ModelWeights, MAX_SEQ_LEN};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// How to load the embedded model.
#[derive(Clone, Debug, Default)]
pub struct EmbeddedConfig {
    /// A .gguf file; `None` finds the default model ([`locate_model`]).
    pub model_path: Option<PathBuf>,
    /// Worker threads for the matrix kernels; `None` uses candle's default (the physical
    /// cores, or `CANDLE_NUM_THREADS`). Process-wide, fixed by the first model loaded.
    /// candle's workers spin while they wait, so on a machine whose cores are busy with other
    /// work fewer threads are faster: measured on 2 loaded cores, 1 thread generated 26.6 tok/s
    /// and 2 threads 3.4 tok/s.
    pub threads: Option<usize>,
    /// Context window in tokens (prompt plus completion); `None` is 2048. At most 4096.
    pub context: Option<usize>,
}

/// Timing of the last embedded call, for reports and benchmarks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EmbeddedTiming {
    pub prompt_tokens: usize,
    pub prompt_time: Duration,
    pub generated_tokens: usize,
    pub generation_time: Duration,
}

impl EmbeddedTiming {
    /// Prompt processing speed, tokens per second.
    pub fn prompt_tps(&self) -> f64 {
        self.prompt_tokens as f64 / self.prompt_time.as_secs_f64().max(1e-9)
    }
    /// Generation speed, tokens per second (the first token comes from prompt processing, so
    /// it is not counted).
    pub fn generation_tps(&self) -> f64 {
        self.generated_tokens.saturating_sub(1) as f64 / self.generation_time.as_secs_f64().max(1e-9)
    }
}

/// SmolLM2 (or any llama-architecture GGUF with a byte-level BPE vocabulary) on the CPU.
pub struct EmbeddedBackend {
    model: ModelWeights,
    tokenizer: GgufTokenizer,
    template: ChatTemplate,
    name: String,
    path: PathBuf,
    /// The model file the config named (`None`: the default was found).
    explicit_path: Option<PathBuf>,
    threads: usize,
    context: usize,
    device: Device,
    last_timing: EmbeddedTiming,
    /// KV-cache snapshots of recent prompts, newest first (see [`EmbeddedBackend::prefill`]).
    prefixes: VecDeque<Prefix>,
}

/// The model's state right after a prompt: its KV cache and the logits of the next token.
struct Prefix {
    ids: Vec<u32>,
    model: ModelWeights,
    logits: Vec<f32>,
}

/// Snapshots kept per backend (each holds about 46 KB per token for SmolLM2-135M).
const PREFIXES: usize = 8;
/// A shared beginning at least this long gets its own snapshot.
const MIN_SHARED: usize = 32;

static THREADS: OnceLock<Option<usize>> = OnceLock::new();

fn set_threads(threads: Option<usize>) {
    let first = *THREADS.get_or_init(|| {
        if let Some(n) = threads.filter(|n| *n > 0) {
            // candle sizes its kernel thread pool from this variable when first used.
            std::env::set_var("CANDLE_NUM_THREADS", n.to_string());
            std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        }
        threads
    });
    if threads.is_some() && threads != first {
        tracing::warn!(?threads, ?first, "thread count is process-wide; keeping the first one");
    }
}

fn inference(e: candle_core::Error) -> LlmError {
    LlmError::Inference(e.to_string())
}

fn common_prefix(a: &[u32], b: &[u32]) -> usize {
    a.iter().zip(b).take_while(|(x, y)| x == y).count()
}

fn log_softmax_at(logits: &[f32], id: u32) -> f64 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&l| (l as f64 - max).exp()).sum();
    logits.get(id as usize).map_or(f64::NEG_INFINITY, |&l| l as f64 - max - sum.ln())
}

impl EmbeddedBackend {
    /// Loads the model (about 0.2 s for SmolLM2-135M).
    pub fn load(config: &EmbeddedConfig) -> Result<Self, LlmError> {
        set_threads(config.threads);
        let path = match &config.model_path {
            Some(p) => p.clone(),
            None => locate_model()?,
        };
        let io = |source| LlmError::ModelIo { path: path.clone(), source };
        let format = |reason: String| LlmError::ModelFormat { path: path.clone(), reason };
        let mut file = std::fs::File::open(&path).map_err(io)?;
        let content = gguf_file::Content::read(&mut file).map_err(|e| format(e.to_string()))?;
        let arch = content.metadata.get("general.architecture").and_then(|v| v.to_string().ok()).cloned().unwrap_or_default();
        if arch != "llama" {
            return Err(format(format!("architecture `{arch}`, only `llama` is supported")));
        }
        let tokenizer = GgufTokenizer::from_gguf_metadata(&content.metadata)?;
        let bos = tokenizer.bos_token().unwrap_or_default().to_string();
        let eos = tokenizer.eos_token().unwrap_or_default().to_string();
        let template = match content.metadata.get("tokenizer.chat_template").map(|v| v.to_string()) {
            Some(Ok(src)) => ChatTemplate::new(src.clone(), bos, eos)?,
            _ => {
                tracing::warn!(model = %path.display(), "GGUF has no tokenizer.chat_template; using ChatML");
                ChatTemplate::chatml()
            }
        };
        let device = Device::Cpu;
        let model = ModelWeights::from_gguf(content, &mut file, &device).map_err(|e| format(e.to_string()))?;
        let name = Path::new(&path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
        let context = config.context.unwrap_or(2048).clamp(16, MAX_SEQ_LEN);
        Ok(Self {
            model,
            tokenizer,
            template,
            name,
            path,
            explicit_path: config.model_path.clone(),
            threads: config.threads.unwrap_or(1),
            context,
            device,
            last_timing: EmbeddedTiming::default(),
            prefixes: VecDeque::new(),
        })
    }

    pub fn tokenizer(&self) -> &GgufTokenizer {
        &self.tokenizer
    }

    pub fn template(&self) -> &ChatTemplate {
        &self.template
    }

    pub fn model_path(&self) -> &Path {
        &self.path
    }

    /// Drops the kept prompt states, so the next call reads its whole prompt.
    pub fn forget_prefixes(&mut self) {
        self.prefixes.clear();
    }

    /// Timing of the last `complete` call.
    pub fn last_timing(&self) -> EmbeddedTiming {
        self.last_timing
    }

    /// The exact text the model sees for a prompt.
    pub fn render(&self, prompt: &Prompt) -> Result<String, LlmError> {
        match prompt {
            Prompt::Chat(messages) => self.template.render(messages, true),
            Prompt::Raw(text) => Ok(text.clone()),
        }
    }

    fn prompt_ids(&self, prompt: &Prompt) -> Result<Vec<u32>, LlmError> {
        let ids = self.tokenizer.encode_prompt(&self.render(prompt)?)?;
        if ids.is_empty() {
            return Err(LlmError::InvalidRequest("the prompt is empty".into()));
        }
        if ids.len() >= self.context {
            return Err(LlmError::PromptTooLong { prompt: ids.len(), context: self.context });
        }
        Ok(ids)
    }

    /// The model after reading `ids`, and the logits of the next token. Agent prompts repeat
    /// long beginnings (the same instructions every episode, the same conversation every
    /// turn), so the state after earlier prompts is kept and only the new tokens are read.
    /// When a prompt shares a beginning with an earlier one, that beginning is read as a
    /// separate chunk and kept too, so the next prompt with it starts from there. Row by row
    /// the model computes the same numbers in one chunk or two (a test checks the logits bit
    /// for bit), so reuse never changes an answer.
    fn prefill(&mut self, ids: &[u32]) -> Result<(ModelWeights, Vec<f32>), LlmError> {
        let best = (0..self.prefixes.len()).filter(|&k| ids.starts_with(&self.prefixes[k].ids)).max_by_key(|&k| self.prefixes[k].ids.len());
        if let Some(k) = best {
            let p = self.prefixes.remove(k).expect("index in range");
            let found = (p.ids.len() == ids.len()).then(|| (p.model.clone(), p.logits.clone()));
            self.prefixes.push_front(p);
            if let Some(hit) = found {
                return Ok(hit);
            }
        }
        let (mut model, mut pos) = match best {
            Some(_) => (self.prefixes[0].model.clone(), self.prefixes[0].ids.len()),
            None => {
                let mut m = self.model.clone();
                m.clear_kv_cache();
                (m, 0)
            }
        };
        let shared = self.prefixes.iter().map(|p| common_prefix(&p.ids, ids)).max().unwrap_or(0);
        if shared >= pos + MIN_SHARED && shared < ids.len() {
            let logits = Self::forward(&mut model, &self.device, &ids[pos..shared], pos)?;
            self.remember(ids[..shared].to_vec(), &model, logits);
            pos = shared;
        }
        let logits = Self::forward(&mut model, &self.device, &ids[pos..], pos)?;
        self.remember(ids.to_vec(), &model, logits.clone());
        Ok((model, logits))
    }

    fn remember(&mut self, ids: Vec<u32>, model: &ModelWeights, logits: Vec<f32>) {
        self.prefixes.retain(|p| p.ids != ids);
        self.prefixes.push_front(Prefix { ids, model: model.clone(), logits });
        self.prefixes.truncate(PREFIXES);
    }

    /// Logits of the token after `ids`, which start at position `pos` of the KV cache.
    fn forward(model: &mut ModelWeights, device: &Device, ids: &[u32], pos: usize) -> Result<Vec<f32>, LlmError> {
        let input = Tensor::new(ids, device).and_then(|t| t.unsqueeze(0)).map_err(inference)?;
        let logits = model.forward(&input, pos).map_err(inference)?;
        logits.squeeze(0).and_then(|l| l.to_vec1::<f32>()).map_err(inference)
    }
}

impl LlmBackend for EmbeddedBackend {
    fn id(&self) -> BackendId {
        BackendId { kind: "embedded".into(), model: self.name.clone() }
    }
    fn spec(&self) -> crate::BackendSpec {
        crate::BackendSpec::Embedded { model: self.explicit_path.clone(), threads: self.threads }
    }

    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        if !(req.temperature >= 0.0 && req.temperature.is_finite()) {
            return Err(LlmError::InvalidRequest(format!("temperature {} must be >= 0", req.temperature)));
        }
        let start = Instant::now();
        let ids = self.prompt_ids(&req.prompt)?;
        let budget = req.max_tokens.min(self.context - ids.len());
        let sampling = if req.temperature == 0.0 { Sampling::ArgMax } else { Sampling::All { temperature: req.temperature as f64 } };
        let mut sampler = LogitsProcessor::from_sampling(req.seed, sampling);
        let mut stops = StopMatcher::new(&req.stop);
        let mut utf8 = Utf8Stream::default();
        let mut text = String::new();
        let mut emit = |piece: String, text: &mut String| {
            if !piece.is_empty() {
                on_token(&piece);
                text.push_str(&piece);
            }
        };

        let mut finish = FinishReason::Length;
        let mut generated = 0usize;
        let mut prompt_time = Duration::ZERO;
        let gen_start;
        if budget == 0 {
            gen_start = Instant::now();
        } else {
            let (mut model, mut logits) = self.prefill(&ids)?;
            prompt_time = start.elapsed();
            gen_start = Instant::now();
            loop {
                let logits_t = Tensor::new(logits.as_slice(), &self.device).map_err(inference)?;
                let next = sampler.sample(&logits_t).map_err(inference)?;
                if self.tokenizer.is_end_of_generation(next) {
                    finish = FinishReason::Stop;
                    break;
                }
                generated += 1;
                let piece = utf8.push(self.tokenizer.token_bytes(next));
                emit(stops.push(&piece), &mut text);
                if stops.stopped() {
                    finish = FinishReason::Stop;
                    break;
                }
                if generated >= budget {
                    break;
                }
                logits = Self::forward(&mut model, &self.device, &[next], ids.len() + generated - 1)?;
            }
        }
        if !stops.stopped() {
            let rest = utf8.finish();
            let mut tail = stops.push(&rest);
            if !stops.stopped() {
                tail.push_str(&stops.finish());
            } else {
                finish = FinishReason::Stop;
            }
            emit(tail, &mut text);
        }
        self.last_timing =
            EmbeddedTiming { prompt_tokens: ids.len(), prompt_time, generated_tokens: generated, generation_time: gen_start.elapsed() };
        tracing::debug!(
            prompt_tokens = ids.len(),
            generated,
            prompt_tps = self.last_timing.prompt_tps(),
            gen_tps = self.last_timing.generation_tps(),
            "embedded completion"
        );
        Ok(Completion { text, prompt_tokens: ids.len(), completion_tokens: generated, finish, elapsed: start.elapsed(), cached: false })
    }

    /// Each choice is tokenized on its own and appended to the prompt's tokens; the score is
    /// the sum of the model's log-softmax at each of the choice's tokens.
    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        let ids = self.prompt_ids(prompt)?;
        let (after_prompt, first_logits) = self.prefill(&ids)?;
        let mut scores = Vec::with_capacity(choices.len());
        for choice in choices {
            let c = self.tokenizer.encode(choice)?;
            if c.is_empty() {
                return Err(LlmError::InvalidRequest("score_choices: an empty choice has no tokens".into()));
            }
            if ids.len() + c.len() > self.context {
                return Err(LlmError::PromptTooLong { prompt: ids.len() + c.len(), context: self.context });
            }
            let mut model = after_prompt.clone();
            let mut logp = log_softmax_at(&first_logits, c[0]);
            for k in 1..c.len() {
                let logits = Self::forward(&mut model, &self.device, &c[k - 1..k], ids.len() + k - 1)?;
                logp += log_softmax_at(&logits, c[k]);
            }
            scores.push(logp);
        }
        Ok(scores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_softmax_matches_a_hand_computation() {
        let l = [0.0f32, (2.0f32).ln()];
        // p = [1/3, 2/3]
        assert!((log_softmax_at(&l, 0) - (1.0f64 / 3.0).ln()).abs() < 1e-6);
        assert!((log_softmax_at(&l, 1) - (2.0f64 / 3.0).ln()).abs() < 1e-6);
        assert_eq!(log_softmax_at(&l, 5), f64::NEG_INFINITY);
    }

    #[test]
    fn timing_rates() {
        let t = EmbeddedTiming {
            prompt_tokens: 100,
            prompt_time: Duration::from_millis(500),
            generated_tokens: 11,
            generation_time: Duration::from_secs(1),
        };
        assert!((t.prompt_tps() - 200.0).abs() < 1e-9);
        assert!((t.generation_tps() - 10.0).abs() < 1e-9);
    }
}
