//! LLM backends behind one trait, for the agent's prompt chains.
//!
//! * [`EmbeddedBackend`]: an in-process GGUF model (SmolLM2-135M-Instruct by default, with
//!   roep's reasoning adapter) run by llama.cpp on the CPU. The default: no server,
//!   deterministic, replies constrained by a [`ReplyGrammar`] when asked.
//! * [`HttpBackend`]: any OpenAI-compatible server (llama.cpp's `llama-server`, Ollama, vLLM,
//!   OpenAI itself), streaming over server-sent events, with timeouts and bounded retries.
//! * [`Cached`]: wraps any backend with an on-disk response cache so that re-runs of an
//!   evaluation are reproducible and free.
//!
//! Every call is synchronous: the agent's loop is synchronous, and the HTTP backend owns a
//! small tokio runtime internally.
//!
//! ```no_run
//! use roep_llm::{Cached, CompletionRequest, EmbeddedBackend, EmbeddedConfig, LlmBackend, Message, Prompt};
//! let backend = EmbeddedBackend::load(&EmbeddedConfig::default())?;
//! let mut llm = Cached::new(backend, roep_llm::default_cache_dir())?;
//! let req = CompletionRequest::new(Prompt::Chat(vec![
//!     Message::system("You answer in one word."),
//!     Message::user("Is a mug a kind of cup? yes or no"),
//! ]))
//! .max_tokens(8);
//! let out = llm.complete(&req, &mut |tok| print!("{tok}"))?;
//! println!("\n{} tokens in {:?}", out.completion_tokens, out.elapsed);
//! # Ok::<(), roep_llm::LlmError>(())
//! ```

#![warn(missing_docs)]

mod cache;
mod embedded;
mod error;
pub mod gguf;
pub mod grammar;
mod http;
mod locate;
mod record;
mod spec;
pub mod sse;
mod stop;
mod template;
mod tokenizer;

pub use cache::{default_cache_dir, CacheStats, Cached};
pub use embedded::{EmbeddedBackend, EmbeddedConfig, EmbeddedTiming, Tokenizer};
pub use error::LlmError;
pub use grammar::{Parsed, ReplyGrammar};
pub use http::{redact_url, ApiKey, Constrain, HttpBackend, HttpConfig, RetryPolicy, ServerTiming};
pub use locate::{locate_adapter, locate_model, ADAPTER_ENV, MODEL_ENV, MODEL_FILE_NAME};
pub use record::{first_difference, ModelCall, ReplayBackend};
pub use spec::{Adapter, BackendSpec};
pub use stop::StopMatcher;
pub use template::ChatTemplate;

use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Duration;

/// Who speaks a chat message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Instructions that frame the conversation.
    System,
    /// The asking side.
    User,
    /// The model.
    Assistant,
}

impl Role {
    /// The role's name as chat templates and the OpenAI API spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::System => "system",
            Role::User => "user",
            Role::Assistant => "assistant",
        }
    }
}

/// One turn of a chat conversation.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Message {
    /// Who speaks it.
    pub role: Role,
    /// What is said, as plain text.
    pub content: String,
}

impl Message {
    /// A message from `role`.
    pub fn new(role: Role, content: impl Into<String>) -> Self {
        Self { role, content: content.into() }
    }
    /// A [`Role::System`] message.
    pub fn system(content: impl Into<String>) -> Self {
        Self::new(Role::System, content)
    }
    /// A [`Role::User`] message.
    pub fn user(content: impl Into<String>) -> Self {
        Self::new(Role::User, content)
    }
    /// A [`Role::Assistant`] message.
    pub fn assistant(content: impl Into<String>) -> Self {
        Self::new(Role::Assistant, content)
    }
}

/// What the model continues.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Prompt {
    /// A conversation, rendered with the model's chat template and an assistant turn opened.
    Chat(Vec<Message>),
    /// Plain text completion: the text is fed to the model as is, with no template.
    Raw(String),
}

/// Why generation ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FinishReason {
    /// The model produced an end-of-turn token, or a stop sequence was met.
    Stop,
    /// `max_tokens` was reached.
    Length,
}

/// One completion call. Every field is part of the cache key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompletionRequest {
    /// What the model continues.
    pub prompt: Prompt,
    /// Upper bound on generated tokens.
    pub max_tokens: usize,
    /// 0 means greedy (argmax) decoding; above 0, seeded sampling at that temperature.
    pub temperature: f32,
    /// Seed of the sampler; with the same seed and request a backend gives the same text.
    pub seed: u64,
    /// Generation stops before the first occurrence of any of these strings, which is not
    /// part of the returned text (ignored when `grammar` is set: the grammar ends the reply).
    pub stop: Vec<String>,
    /// The shape the reply must take; `None` is free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grammar: Option<ReplyGrammar>,
}

impl CompletionRequest {
    /// Greedy, 256 tokens at most, seed 0, no stop sequences.
    pub fn new(prompt: Prompt) -> Self {
        Self { prompt, max_tokens: 256, temperature: 0.0, seed: 0, stop: Vec::new(), grammar: None }
    }
    /// Sets [`CompletionRequest::max_tokens`].
    pub fn max_tokens(mut self, n: usize) -> Self {
        self.max_tokens = n;
        self
    }
    /// Sets [`CompletionRequest::temperature`] (0 is greedy).
    pub fn temperature(mut self, t: f32) -> Self {
        self.temperature = t;
        self
    }
    /// Sets the sampler's seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Replaces the stop sequences.
    pub fn stop(mut self, stop: impl IntoIterator<Item = impl Into<String>>) -> Self {
        self.stop = stop.into_iter().map(Into::into).collect();
        self
    }
    /// The reply must follow `grammar`.
    pub fn grammar(mut self, grammar: ReplyGrammar) -> Self {
        self.grammar = Some(grammar);
        self
    }
}

/// The result of [`LlmBackend::complete`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Completion {
    /// Generated text, without the end-of-turn token and without the stop sequence.
    pub text: String,
    /// Prompt length in tokens (0 when an HTTP server reports no usage).
    pub prompt_tokens: usize,
    /// Generated tokens, as the backend counts them: the embedded backend leaves out the
    /// end-of-turn token, llama.cpp's server counts it.
    pub completion_tokens: usize,
    /// Why generation ended.
    pub finish: FinishReason,
    /// Wall time of this call (for a cache hit: the time to read and replay the entry).
    pub elapsed: Duration,
    /// True when the answer came from a [`Cached`] store rather than the model.
    pub cached: bool,
    /// With a grammar: the reply taken apart by it (`None` when it did not end complete).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parsed: Option<Parsed>,
}

/// Which backend and model answered: part of every cache key and every report.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct BackendId {
    /// `embedded` or `http`.
    pub kind: String,
    /// Model name: the GGUF file's stem, or the model the server was asked for.
    pub model: String,
    /// What identifies the weights beyond their name: the SHA-256 of the embedded model file
    /// (and adapter), or the server's base URL (credentials removed) for HTTP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digest: Option<String>,
}

impl fmt::Display for BackendId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind, self.model)
    }
}

/// An LLM. Implementations are synchronous and may be moved across threads.
pub trait LlmBackend: Send {
    /// Backend kind and model name, used in cache keys and reports.
    fn id(&self) -> BackendId;

    /// How to build this backend again (for traces and `roep replay`).
    fn spec(&self) -> BackendSpec;

    /// Generates a continuation of `req.prompt`, passing each piece of text to `on_token` as it
    /// is produced. The pieces concatenate to exactly [`Completion::text`].
    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError>;

    /// Log-probability (natural log, summed over the continuation's tokens) of each candidate
    /// continuation of the prompt, in the order given. For a chat prompt the candidates
    /// continue the opened assistant turn. Backends that cannot score return
    /// [`LlmError::Unsupported`].
    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError>;
}

impl<B: LlmBackend + ?Sized> LlmBackend for Box<B> {
    fn id(&self) -> BackendId {
        (**self).id()
    }
    fn spec(&self) -> BackendSpec {
        (**self).spec()
    }
    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        (**self).complete(req, on_token)
    }
    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        (**self).score_choices(prompt, choices)
    }
}
