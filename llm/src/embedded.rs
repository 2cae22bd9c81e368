//! The default backend: a GGUF model (SmolLM2-135M-Instruct, with roep's reasoning adapter)
//! run in-process by llama.cpp, built from source by cargo (`llama-cpp-2`).
//!
//! Each model file is checked by [`crate::gguf`] before llama.cpp reads it, loaded once per
//! process and shared by every backend (each has its own context: its own KV cache). Prompts
//! are read in chunks aligned to absolute positions, and the state after a prompt's aligned
//! chunks is kept, so that the next prompt with the same beginning (the same conversation one
//! turn later, the same instructions another episode) reads only what is new; a chunk is always
//! computed from the same tokens in the same batch, so reuse changes no number (a test checks
//! the logits bit for bit). Generation can be constrained by a [`ReplyGrammar`]: tokens the
//! grammar would not accept are masked out of the logits, and stretches every choice shares are
//! fed in one batch.

use std::collections::HashMap;
use std::num::NonZeroU32;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use llama_cpp_2::context::params::LlamaContextParams;
use llama_cpp_2::context::LlamaContext;
use llama_cpp_2::llama_backend::LlamaBackend;
use llama_cpp_2::llama_batch::LlamaBatch;
use llama_cpp_2::model::params::LlamaModelParams;
use llama_cpp_2::model::{LlamaLoraAdapter, LlamaModel};
use llama_cpp_2::token::LlamaToken;
use rand::{Rng, SeedableRng};
use sha2::{Digest, Sha256};

use crate::gguf::GgufFile;
use crate::grammar::{Matcher, TokenTable};
use crate::stop::StopMatcher;
use crate::tokenizer::Utf8Stream;
use crate::{locate_model, BackendId, ChatTemplate, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Prompt};

/// How to load the embedded model.
#[derive(Clone, Debug, Default)]
pub struct EmbeddedConfig {
    /// A .gguf file; `None` finds the default model ([`locate_model`]).
    pub model_path: Option<PathBuf>,
    /// A LoRA adapter (GGUF) applied to the model at load time; `None` runs the base model.
    pub adapter: Option<PathBuf>,
    /// Threads of the matrix kernels; `None` is 2.
    pub threads: Option<usize>,
    /// Context window in tokens (prompt plus completion); `None` is 2048. At most 8192.
    pub context: Option<usize>,
}

/// Timing of the last embedded call, for reports and benchmarks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EmbeddedTiming {
    /// Tokens of the prompt.
    pub prompt_tokens: usize,
    /// Of those, tokens read this call (the rest came from the kept state).
    pub prompt_tokens_read: usize,
    /// Time to read the prompt.
    pub prompt_time: Duration,
    /// Tokens generated.
    pub generated_tokens: usize,
    /// Time from the end of the prompt to the end of generation.
    pub generation_time: Duration,
}

impl EmbeddedTiming {
    /// Prompt processing speed, tokens read per second.
    pub fn prompt_tps(&self) -> f64 {
        self.prompt_tokens_read as f64 / self.prompt_time.as_secs_f64().max(1e-9)
    }
    /// Generation speed, tokens per second (the first token comes from prompt processing, so
    /// it is not counted).
    pub fn generation_tps(&self) -> f64 {
        self.generated_tokens.saturating_sub(1) as f64 / self.generation_time.as_secs_f64().max(1e-9)
    }
}

/// Prompt tokens are read in chunks of this many, aligned to absolute positions.
const CHUNK: usize = 64;
/// Tokens kept free after a prompt for a grammar's answer line, which `max_tokens` does not bound.
const TAIL_ROOM: usize = 48;

/// What every backend on one model file (and adapter) shares.
struct Shared {
    model: LlamaModel,
    adapter: Option<Mutex<LlamaLoraAdapter>>,
    template: ChatTemplate,
    table: TokenTable,
    /// Tokens that end a turn.
    end: Vec<bool>,
    name: String,
    /// SHA-256 of the model file, and of the adapter's when there is one.
    digest: String,
    path: PathBuf,
}

// SAFETY: `LlamaModel` is Send + Sync in llama-cpp-2; the adapter is only touched under its mutex.
unsafe impl Sync for Shared {}

static BACKEND: OnceLock<Result<LlamaBackend, String>> = OnceLock::new();
/// Every model loaded by this process, by (model file, adapter file); loaded once, kept for good.
static MODELS: Mutex<Option<HashMap<ModelKey, &'static Shared>>> = Mutex::new(None);
/// A loaded model: its file and its adapter's.
type ModelKey = (PathBuf, Option<PathBuf>);
/// llama.cpp's context creation is not safe to run in parallel on one model.
static CONTEXTS: Mutex<()> = Mutex::new(());

fn backend() -> Result<&'static LlamaBackend, LlmError> {
    BACKEND
        .get_or_init(|| {
            let mut b = LlamaBackend::init().map_err(|e| e.to_string())?;
            // llama.cpp's own logging goes to stderr; roep's goes through tracing.
            b.void_logs();
            Ok(b)
        })
        .as_ref()
        .map_err(|e| LlmError::Inference(format!("starting llama.cpp: {e}")))
}

fn sha256_hex(path: &Path) -> Result<String, LlmError> {
    let mut file = std::fs::File::open(path).map_err(|source| LlmError::ModelIo { path: path.into(), source })?;
    let mut h = Sha256::new();
    std::io::copy(&mut file, &mut h).map_err(|source| LlmError::ModelIo { path: path.into(), source })?;
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn load_shared(path: &Path, adapter: Option<&Path>) -> Result<&'static Shared, LlmError> {
    let key = (path.to_path_buf(), adapter.map(Path::to_path_buf));
    let mut models = MODELS.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(s) = models.get_or_insert_with(HashMap::new).get(&key) {
        return Ok(s);
    }
    let format = |p: &Path, reason: String| LlmError::ModelFormat { path: p.into(), reason };
    if !path.is_file() {
        let source = std::fs::metadata(path).err().unwrap_or_else(|| std::io::Error::other("not a regular file"));
        return Err(LlmError::ModelIo { path: path.into(), source });
    }
    let gguf = GgufFile::read(path).map_err(|e| format(path, e.to_string()))?;
    if gguf.string("general.type") == Some("adapter") {
        return Err(format(path, "this is an adapter, not a model; give it with --adapter".into()));
    }
    if let Some(a) = adapter {
        if !a.is_file() {
            let source = std::fs::metadata(a).err().unwrap_or_else(|| std::io::Error::other("not a regular file"));
            return Err(LlmError::AdapterIo { path: a.into(), source });
        }
        let ag = GgufFile::read(a).map_err(|e| LlmError::AdapterFormat { path: a.into(), reason: e.to_string() })?;
        if ag.string("general.type") != Some("adapter") {
            return Err(LlmError::AdapterFormat { path: a.into(), reason: "not a LoRA adapter (general.type is not `adapter`)".into() });
        }
        ag.check_adapter_fits(&gguf).map_err(|e| LlmError::AdapterFormat { path: a.into(), reason: e.to_string() })?;
    }
    let b = backend()?;
    let mut model = LlamaModel::load_from_file(b, path, &LlamaModelParams::default())
        .map_err(|e| format(path, format!("llama.cpp could not load it: {e}")))?;
    let adapter_handle = match adapter {
        Some(a) => Some(Mutex::new(
            model
                .lora_adapter_init(a)
                .map_err(|e| LlmError::AdapterFormat { path: a.into(), reason: format!("llama.cpp could not load it: {e}") })?,
        )),
        None => None,
    };
    let vocab = model.vocab();
    let n = vocab.n_tokens().max(0) as usize;
    let mut pieces = Vec::with_capacity(n);
    let mut special = Vec::with_capacity(n);
    let mut end = Vec::with_capacity(n);
    for t in 0..n as i32 {
        let tok = LlamaToken(t);
        pieces.push(vocab.token_to_piece(tok, false, None));
        special.push(vocab.is_control(tok) || vocab.is_eog(tok));
        end.push(vocab.is_eog(tok));
    }
    let piece = |t: LlamaToken| String::from_utf8_lossy(&vocab.token_to_piece(t, true, None)).into_owned();
    let (bos, eos) = (piece(vocab.bos()), piece(vocab.eos()));
    let template = match gguf.string("tokenizer.chat_template") {
        Some(src) => ChatTemplate::new(src, bos, eos)?,
        None => {
            tracing::warn!(model = %path.display(), "GGUF has no tokenizer.chat_template; using ChatML");
            ChatTemplate::chatml()
        }
    };
    let mut digest = sha256_hex(path)?;
    if let Some(a) = adapter {
        digest = format!("{digest}+{}", sha256_hex(a)?);
    }
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
    let name = match adapter {
        Some(a) => format!("{name}+{}", a.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "adapter".into())),
        None => name,
    };
    let shared: &'static Shared = Box::leak(Box::new(Shared {
        model,
        adapter: adapter_handle,
        template,
        table: TokenTable::new(pieces, special),
        end,
        name,
        digest,
        path: path.to_path_buf(),
    }));
    models.get_or_insert_with(HashMap::new).insert(key, shared);
    Ok(shared)
}

/// A llama-architecture GGUF model on the CPU, through llama.cpp.
pub struct EmbeddedBackend {
    shared: &'static Shared,
    ctx: LlamaContext<'static>,
    batch: LlamaBatch<'static>,
    /// Prompt tokens whose state the context holds (always whole aligned chunks).
    kept: Vec<LlamaToken>,
    explicit_model: Option<PathBuf>,
    adapter: Option<PathBuf>,
    threads: usize,
    context: usize,
    last_timing: EmbeddedTiming,
}

// SAFETY: a llama.cpp context is not tied to the thread that made it; it is used by one thread
// at a time (every method takes `&mut self`).
unsafe impl Send for EmbeddedBackend {}

fn inference(what: &str, e: impl std::fmt::Display) -> LlmError {
    LlmError::Inference(format!("{what}: {e}"))
}

fn log_softmax_at(logits: &[f32], id: usize) -> f64 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&l| (l as f64 - max).exp()).sum();
    logits.get(id).map_or(f64::NEG_INFINITY, |&l| l as f64 - max - sum.ln())
}

impl EmbeddedBackend {
    /// Loads the model (once per process) and makes a context for it.
    pub fn load(config: &EmbeddedConfig) -> Result<Self, LlmError> {
        let path = match &config.model_path {
            Some(p) => p.clone(),
            None => locate_model()?,
        };
        let shared = load_shared(&path, config.adapter.as_deref())?;
        let threads = config.threads.unwrap_or(2).clamp(1, 64);
        let context = config.context.unwrap_or(2048).clamp(CHUNK * 2, 8192);
        let params = LlamaContextParams::default()
            .with_n_ctx(NonZeroU32::new(context as u32))
            .with_n_batch(CHUNK as u32)
            .with_n_ubatch(CHUNK as u32)
            .with_n_threads(threads as i32)
            .with_n_threads_batch(threads as i32);
        let b = backend()?;
        let mut ctx = {
            let _one = CONTEXTS.lock().unwrap_or_else(|p| p.into_inner());
            shared.model.new_context(b, params).map_err(|e| inference("creating a llama.cpp context", e))?
        };
        if let Some(a) = &shared.adapter {
            let mut a = a.lock().unwrap_or_else(|p| p.into_inner());
            ctx.lora_adapter_set(&mut a, 1.0).map_err(|e| inference("applying the adapter", e))?;
        }
        Ok(EmbeddedBackend {
            shared,
            ctx,
            batch: LlamaBatch::new(CHUNK, 1),
            kept: Vec::new(),
            explicit_model: config.model_path.clone(),
            adapter: config.adapter.clone(),
            threads,
            context,
            last_timing: EmbeddedTiming::default(),
        })
    }

    /// The chat template from the GGUF.
    pub fn template(&self) -> &ChatTemplate {
        &self.shared.template
    }

    /// The model file.
    pub fn model_path(&self) -> &Path {
        &self.shared.path
    }

    /// The tokenizer (llama.cpp's, from the GGUF).
    pub fn tokenizer(&self) -> Tokenizer<'_> {
        Tokenizer { backend: self }
    }

    /// Drops the kept prompt state, so the next call reads its whole prompt.
    pub fn forget_prefixes(&mut self) {
        self.ctx.clear_kv_cache();
        self.kept.clear();
    }

    /// Timing of the last `complete` call.
    pub fn last_timing(&self) -> EmbeddedTiming {
        self.last_timing
    }

    /// The exact text the model sees for a prompt.
    pub fn render(&self, prompt: &Prompt) -> Result<String, LlmError> {
        match prompt {
            Prompt::Chat(messages) => self.shared.template.render(messages, true),
            Prompt::Raw(text) => Ok(text.clone()),
        }
    }

    /// A conversation as training data: its token ids through the chat template, and which of
    /// them the model should learn to write (every assistant turn's text and its end-of-turn
    /// token). Fails when the template's tokens do not split cleanly at a turn.
    pub fn training_tokens(&self, messages: &[crate::Message]) -> Result<(Vec<u32>, Vec<bool>), LlmError> {
        let t = &self.shared.template;
        let full = self.tokenize(&t.render(messages, false)?, true);
        let mut train = vec![false; full.len()];
        for (k, _) in messages.iter().enumerate().filter(|(_, m)| m.role == crate::Role::Assistant) {
            let before = self.tokenize(&t.render(&messages[..k], true)?, true);
            let through = self.tokenize(&t.render(&messages[..=k], false)?, true);
            if !full.starts_with(&before) || !full.starts_with(&through) || through.len() <= before.len() {
                return Err(LlmError::Template(format!("turn {k} does not start on a token boundary")));
            }
            // The turn's text and its end token; the template's newline after it is not the model's.
            let end = through
                .iter()
                .rposition(|id| self.shared.end[id.0 as usize])
                .filter(|&e| e >= before.len())
                .map_or(through.len(), |e| e + 1);
            train[before.len()..end].iter_mut().for_each(|x| *x = true);
        }
        Ok((full.into_iter().map(|t| t.0 as u32).collect(), train))
    }

    /// The token ids of a conversation through the chat template, without the generation
    /// prompt: where [`Self::training_tokens`] starts and ends a turn, for callers that weight
    /// a part of one (the tokens a shortened turn shares with the whole).
    pub fn chat_tokens(&self, messages: &[crate::Message]) -> Result<Vec<u32>, LlmError> {
        Ok(self.tokenize(&self.shared.template.render(messages, false)?, true).into_iter().map(|t| t.0 as u32).collect())
    }

    fn tokenize(&self, text: &str, special: bool) -> Vec<LlamaToken> {
        self.shared.model.vocab().tokenize(text.as_bytes(), false, special)
    }

    fn prompt_ids(&self, prompt: &Prompt) -> Result<Vec<LlamaToken>, LlmError> {
        let ids = self.tokenize(&self.render(prompt)?, true);
        if ids.is_empty() {
            return Err(LlmError::InvalidRequest("the prompt is empty".into()));
        }
        if ids.len() + TAIL_ROOM >= self.context {
            return Err(LlmError::PromptTooLong { prompt: ids.len(), context: self.context - TAIL_ROOM });
        }
        Ok(ids)
    }

    /// Reads `ids` from the first position the kept state does not cover and returns the
    /// logits after the last one. Only whole aligned chunks are kept afterwards.
    fn prefill(&mut self, ids: &[LlamaToken]) -> Result<(Vec<f32>, usize), LlmError> {
        let shared = self.kept.iter().zip(ids).take_while(|(a, b)| a == b).count();
        // The last prompt token is always read again: its logits are not kept.
        let start = shared.min(ids.len() - 1) / CHUNK * CHUNK;
        self.ctx.clear_kv_cache_seq(Some(0), Some(start as u32), None).map_err(|e| inference("trimming the kept state", e))?;
        self.kept.truncate(start);
        let mut logits = Vec::new();
        for chunk_start in (start..ids.len()).step_by(CHUNK) {
            let chunk = &ids[chunk_start..(chunk_start + CHUNK).min(ids.len())];
            self.batch.clear();
            for (k, &t) in chunk.iter().enumerate() {
                let pos = chunk_start + k;
                self.batch.add(t, pos as i32, &[0], pos + 1 == ids.len()).map_err(|e| inference("batching the prompt", e))?;
            }
            self.ctx.decode(&mut self.batch).map_err(|e| inference("reading the prompt", e))?;
            if chunk_start + chunk.len() == ids.len() {
                logits = self.ctx.get_logits_ith(chunk.len() as i32 - 1).to_vec();
            }
            self.kept.extend_from_slice(chunk);
        }
        Ok((logits, ids.len() - start))
    }

    /// Forgets every state beyond the last whole chunk of the prompt (generated tokens were
    /// read one at a time, not in chunks).
    fn settle(&mut self) {
        let aligned = self.kept.len() / CHUNK * CHUNK;
        if self.ctx.clear_kv_cache_seq(Some(0), Some(aligned as u32), None).is_err() {
            self.forget_prefixes();
            return;
        }
        self.kept.truncate(aligned);
    }

    /// Feeds `tokens` at positions from `pos`; returns the logits after the last one.
    fn feed(&mut self, tokens: &[LlamaToken], pos: usize) -> Result<Vec<f32>, LlmError> {
        for (i, part) in tokens.chunks(CHUNK).enumerate() {
            self.batch.clear();
            for (k, &t) in part.iter().enumerate() {
                let last = i * CHUNK + k + 1 == tokens.len();
                self.batch.add(t, (pos + i * CHUNK + k) as i32, &[0], last).map_err(|e| inference("batching", e))?;
            }
            self.ctx.decode(&mut self.batch).map_err(|e| inference("generating", e))?;
        }
        let n = tokens.len() % CHUNK;
        let last = if n == 0 { CHUNK } else { n };
        Ok(self.ctx.get_logits_ith(last as i32 - 1).to_vec())
    }

    /// Picks the next token: argmax at temperature 0, else a seeded sample; only tokens
    /// `allowed` (when given) may be picked.
    fn pick(logits: &[f32], allowed: Option<&[bool]>, temperature: f32, rng: &mut rand_chacha::ChaCha8Rng) -> Option<usize> {
        let ok = |i: usize| allowed.is_none_or(|a| a.get(i).copied().unwrap_or(false));
        if temperature == 0.0 {
            return (0..logits.len()).filter(|&i| ok(i)).max_by(|&a, &b| logits[a].total_cmp(&logits[b]).then(b.cmp(&a)));
        }
        let max = (0..logits.len()).filter(|&i| ok(i)).map(|i| logits[i]).fold(f32::NEG_INFINITY, f32::max);
        if !max.is_finite() {
            return None;
        }
        let weights: Vec<f64> =
            (0..logits.len()).map(|i| if ok(i) { (((logits[i] - max) / temperature) as f64).exp() } else { 0.0 }).collect();
        let total: f64 = weights.iter().sum();
        let mut x = rng.gen::<f64>() * total;
        for (i, w) in weights.iter().enumerate() {
            if *w > 0.0 {
                if x < *w {
                    return Some(i);
                }
                x -= w;
            }
        }
        (0..logits.len()).rev().find(|&i| ok(i))
    }
}

/// The embedded model's tokenizer.
pub struct Tokenizer<'a> {
    backend: &'a EmbeddedBackend,
}

impl Tokenizer<'_> {
    /// Token ids of `text` (special tokens such as `<|im_start|>` are read as such).
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LlmError> {
        Ok(self.backend.tokenize(text, true).into_iter().map(|t| t.0 as u32).collect())
    }
    /// The text of `ids` (special tokens written out).
    pub fn decode(&self, ids: &[u32]) -> String {
        let vocab = self.backend.shared.model.vocab();
        let mut bytes = Vec::new();
        for &id in ids {
            bytes.extend(vocab.token_to_piece(LlamaToken(id as i32), true, None));
        }
        String::from_utf8_lossy(&bytes).into_owned()
    }
    /// Tokens in the vocabulary.
    pub fn vocab_size(&self) -> usize {
        self.backend.shared.table.len()
    }
    /// Whether `id` ends a turn.
    pub fn is_end_of_generation(&self, id: u32) -> bool {
        self.backend.shared.end.get(id as usize).copied().unwrap_or(false)
    }
}

impl LlmBackend for EmbeddedBackend {
    fn id(&self) -> BackendId {
        BackendId { kind: "embedded".into(), model: self.shared.name.clone(), digest: Some(self.shared.digest.clone()) }
    }

    fn spec(&self) -> crate::BackendSpec {
        crate::BackendSpec::Embedded {
            model: self.explicit_model.clone(),
            adapter: match &self.adapter {
                Some(p) => crate::spec::Adapter::File(p.clone()),
                None => crate::spec::Adapter::None,
            },
            threads: self.threads,
        }
    }

    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        if !(req.temperature >= 0.0 && req.temperature.is_finite()) {
            return Err(LlmError::InvalidRequest(format!("temperature {} must be >= 0", req.temperature)));
        }
        if let Some(g) = &req.grammar {
            g.validate().map_err(|e| LlmError::InvalidRequest(format!("grammar: {e}")))?;
        }
        let start = Instant::now();
        let ids = self.prompt_ids(&req.prompt)?;
        let budget = req.max_tokens.min(self.context - TAIL_ROOM - ids.len());
        let (mut logits, read) = self.prefill(&ids)?;
        let prompt_time = start.elapsed();
        let gen_start = Instant::now();
        let shared = self.shared;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(req.seed);
        let mut matcher = req.grammar.as_ref().map(Matcher::new);
        let mut allowed = vec![false; shared.table.len()];
        let mut stops = StopMatcher::new(if matcher.is_some() { &[] } else { &req.stop });
        let mut utf8 = Utf8Stream::default();
        let mut text = String::new();
        let mut emit = |piece: String, text: &mut String| {
            if !piece.is_empty() {
                on_token(&piece);
                text.push_str(&piece);
            }
        };
        let mut finish = FinishReason::Length;
        let (mut generated, mut pos) = (0usize, ids.len());
        let outcome = (|| -> Result<(), LlmError> {
            loop {
                if let Some(m) = &matcher {
                    if m.closed() {
                        finish = FinishReason::Stop;
                        return Ok(());
                    }
                    // The reasoning ends when the budget does; the answer line always follows.
                    let forced = if m.in_reasoning() && generated >= budget {
                        b"\n".to_vec()
                    } else {
                        // A trailing space is left to the model: BPE joins it to the next word
                        // (" yes"), and a lone space token is one the model never saw there.
                        let mut f = m.forced();
                        while f.last() == Some(&b' ') {
                            f.pop();
                        }
                        f
                    };
                    if !forced.is_empty() {
                        let text_forced = String::from_utf8(forced.clone()).map_err(|e| inference("grammar", e))?;
                        let toks = self.tokenize(&text_forced, false);
                        if pos + toks.len() >= self.context {
                            return Ok(());
                        }
                        matcher.as_mut().expect("present").push(&forced);
                        emit(utf8.push(&forced), &mut text);
                        logits = self.feed(&toks, pos)?;
                        pos += toks.len();
                        generated += toks.len();
                        continue;
                    }
                } else if generated >= budget {
                    return Ok(());
                }
                if pos + 1 >= self.context {
                    return Ok(());
                }
                let mask = match &matcher {
                    Some(m) => {
                        shared.table.mask(m, &mut allowed);
                        if m.complete() {
                            for (a, e) in allowed.iter_mut().zip(&shared.end) {
                                *a |= *e;
                            }
                        }
                        Some(allowed.as_slice())
                    }
                    None => None,
                };
                let Some(next) = Self::pick(&logits, mask, req.temperature, &mut rng) else {
                    return Err(inference("grammar", "no token the grammar allows has a finite logit"));
                };
                if shared.end[next] {
                    finish = FinishReason::Stop;
                    return Ok(());
                }
                generated += 1;
                let bytes = shared.table.bytes(next).to_vec();
                if let Some(m) = matcher.as_mut() {
                    if !m.push(&bytes) {
                        return Err(inference("grammar", "the mask let through a token the grammar rejects"));
                    }
                }
                emit(stops.push(&crate::http::sanitize(&utf8.push(&bytes))), &mut text);
                if stops.stopped() {
                    finish = FinishReason::Stop;
                    return Ok(());
                }
                logits = self.feed(&[LlamaToken(next as i32)], pos)?;
                pos += 1;
            }
        })();
        self.settle();
        outcome?;
        if !stops.stopped() {
            let rest = utf8.finish();
            let mut tail = stops.push(&rest);
            if stops.stopped() {
                finish = FinishReason::Stop;
            } else {
                tail.push_str(&stops.finish());
            }
            emit(tail, &mut text);
        }
        let parsed = matcher.as_ref().and_then(|m| m.parsed());
        self.last_timing = EmbeddedTiming {
            prompt_tokens: ids.len(),
            prompt_tokens_read: read,
            prompt_time,
            generated_tokens: generated,
            generation_time: gen_start.elapsed(),
        };
        tracing::debug!(
            prompt_tokens = ids.len(),
            read,
            generated,
            prompt_tps = self.last_timing.prompt_tps(),
            gen_tps = self.last_timing.generation_tps(),
            "embedded completion"
        );
        Ok(Completion {
            text,
            prompt_tokens: ids.len(),
            completion_tokens: generated,
            finish,
            elapsed: start.elapsed(),
            cached: false,
            parsed,
        })
    }

    /// Each choice is tokenized on its own and appended to the prompt's tokens; the score is
    /// the sum of the model's log-softmax at each of the choice's tokens.
    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        let ids = self.prompt_ids(prompt)?;
        let (first, _) = self.prefill(&ids)?;
        let mut scores = Vec::with_capacity(choices.len());
        let outcome = (|| -> Result<(), LlmError> {
            for choice in choices {
                let c = self.tokenize(choice, false);
                if c.is_empty() {
                    return Err(LlmError::InvalidRequest("score_choices: an empty choice has no tokens".into()));
                }
                if ids.len() + c.len() >= self.context {
                    return Err(LlmError::PromptTooLong { prompt: ids.len() + c.len(), context: self.context });
                }
                let mut logp = log_softmax_at(&first, c[0].0 as usize);
                if c.len() > 1 {
                    self.batch.clear();
                    for (k, &t) in c[..c.len() - 1].iter().enumerate() {
                        self.batch.add(t, (ids.len() + k) as i32, &[0], true).map_err(|e| inference("batching a choice", e))?;
                    }
                    self.ctx.decode(&mut self.batch).map_err(|e| inference("scoring", e))?;
                    for (k, tok) in c.iter().enumerate().skip(1) {
                        logp += log_softmax_at(self.ctx.get_logits_ith(k as i32 - 1), tok.0 as usize);
                    }
                    self.ctx.clear_kv_cache_seq(Some(0), Some(ids.len() as u32), None).map_err(|e| inference("scoring", e))?;
                }
                scores.push(logp);
            }
            Ok(())
        })();
        self.settle();
        outcome.map(|()| scores)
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
    fn picking_respects_the_mask_and_the_seed() {
        let logits = [3.0f32, 1.0, 2.0];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        assert_eq!(EmbeddedBackend::pick(&logits, None, 0.0, &mut rng), Some(0));
        assert_eq!(EmbeddedBackend::pick(&logits, Some(&[false, true, true]), 0.0, &mut rng), Some(2));
        let draw = |seed| {
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            (0..20).map(|_| EmbeddedBackend::pick(&logits, Some(&[false, true, true]), 1.0, &mut r).unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(draw(5), draw(5));
        assert!(draw(5).iter().all(|&t| t != 0), "a masked token is never drawn");
        assert_eq!(EmbeddedBackend::pick(&logits, Some(&[false, false, false]), 1.0, &mut rng), None);
    }

    #[test]
    fn timing_rates() {
        let t = EmbeddedTiming {
            prompt_tokens: 100,
            prompt_tokens_read: 100,
            prompt_time: Duration::from_millis(500),
            generated_tokens: 11,
            generation_time: Duration::from_secs(1),
        };
        assert!((t.prompt_tps() - 200.0).abs() < 1e-9);
        assert!((t.generation_tps() - 10.0).abs() < 1e-9);
    }
}
