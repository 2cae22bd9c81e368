//! The LLM policies of appendix A: the `paper` chain (the initial prompt, free reasoning and one
//! action per turn) and the `structured` chain for small models (the target and each size
//! comparison chosen by log-probability, then table 5.2's rule).

pub mod dialogues;
pub mod paper;
pub mod parse;
pub mod prompts;
pub mod roep_prompt;
pub mod structured;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use roep_llm::{BackendSpec, Completion, CompletionRequest, LlmBackend, Message, ModelCall, Prompt};
use roep_sim::Catalog;
use serde::{Deserialize, Serialize};

use crate::policy::{EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};
pub use parse::{parse_action, ParseError};
pub use prompts::PromptSet;
pub use structured::{Relation, SizeJudgement};

/// Which prompt chain decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Chain {
    /// Appendix A's loop: free reasoning, then one action per reply ([`paper`]).
    Paper,
    /// Choices scored by log-probability, then table 5.2's rule ([`structured`]).
    Structured,
}

/// Which prompt the paper chain opens with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PromptStyle {
    /// Appendix A's initial prompt (task, actions, three examples, constraints): for capable
    /// models over HTTP.
    #[default]
    AppendixA,
    /// roep's short format ([`roep_prompt`]), the one its adapter for SmolLM2 was trained on.
    Roep,
}

/// Where the structured chain's size comparisons come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sizes {
    /// Ask the model, with no size information in the prompt (roep's prompt: each object's
    /// size category; appendix A's: the relation, in one word).
    Ask,
    /// Ask the model, with the catalog's heights and categories written in the prompt.
    Hint,
    /// Use the catalog's size categories; the model is not asked.
    Catalog,
}

/// The settings of an LLM policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LlmConfig {
    /// Which prompt chain decides.
    pub chain: Chain,
    /// Where the structured chain's size comparisons come from.
    pub sizes: Sizes,
    /// Re-asks after a reply without a readable action, before the fallback (paper chain).
    pub max_retries: usize,
    /// Generated tokens per reply (paper chain).
    pub max_tokens: usize,
    /// Objects the task can put on the table, when known (as [`crate::policy::Ideal`]).
    pub max_objects: Option<usize>,
    /// Moves after which the space behind an occluder counts as looked into (structured
    /// chain; the ideal policy's default).
    pub reveal_moves: usize,
    /// Sampling temperature of the paper chain's replies; 0 is greedy. Above 0 each episode
    /// samples with its own seed, so seeds give different but reproducible episodes.
    #[serde(default)]
    pub temperature: f32,
    /// The paper chain's prompt.
    #[serde(default)]
    pub prompt: PromptStyle,
    /// Send the reply grammar (reasoning, then one action line) with every paper-chain request,
    /// so that replies are valid by construction; the strict parser still checks them.
    #[serde(default)]
    pub constrained: bool,
}

impl LlmConfig {
    /// `chain` with sizes asked, two retries, 96 tokens, greedy replies, appendix A's prompt and
    /// no grammar.
    pub fn new(chain: Chain) -> Self {
        LlmConfig {
            chain,
            sizes: Sizes::Ask,
            max_retries: 2,
            max_tokens: 96,
            max_objects: None,
            reveal_moves: 2,
            temperature: 0.0,
            prompt: PromptStyle::AppendixA,
            constrained: false,
        }
    }
    /// What `--policy llm` means on the embedded default: the paper chain on roep's prompt (the
    /// one its reasoning adapter was trained on), every reply under the action grammar, so that
    /// each action is the model's.
    pub fn embedded_default() -> Self {
        LlmConfig { prompt: PromptStyle::Roep, constrained: true, ..LlmConfig::new(Chain::Paper) }
    }
    /// This config with `sizes`.
    pub fn sizes(mut self, sizes: Sizes) -> Self {
        self.sizes = sizes;
        self
    }
    /// This config with the table's capacity `m` (`None`: unknown).
    pub fn max_objects(mut self, m: Option<usize>) -> Self {
        self.max_objects = m;
        self
    }

    /// Whether the chain needs a model at all: the structured chain with catalog sizes asks one
    /// only about questions that name no catalog object.
    pub fn needs_model(&self) -> bool {
        !(self.chain == Chain::Structured && self.sizes == Sizes::Catalog)
    }

    /// The name of a policy with this config in reports and traces, e.g. `llm-structured-hint`.
    pub fn policy_name(&self) -> String {
        match self.chain {
            Chain::Paper => match self.prompt {
                PromptStyle::AppendixA => "llm-paper".to_string(),
                PromptStyle::Roep => "llm-paper-roep".to_string(),
            },
            // With catalog sizes the chain is table 5.2's rule and asks no model about a question
            // that names a catalog object: its name does not say `llm`.
            Chain::Structured => match self.sizes {
                Sizes::Ask => "llm-structured-ask".to_string(),
                Sizes::Hint => "llm-structured-hint".to_string(),
                Sizes::Catalog => "structured-catalog".to_string(),
            },
        }
    }
}

/// Counters over every episode a policy (and its clones sharing the same [`Arc`]) decided.
#[derive(Debug, Default)]
pub struct LlmStats {
    /// Decisions asked for.
    pub decisions: AtomicU64,
    /// Completions the backend returned, cached ones included (paper chain).
    pub completions: AtomicU64,
    /// Choice scorings the backend returned (structured chain).
    pub scorings: AtomicU64,
    /// Replies the parser rejected (each one led to a re-ask or the fallback).
    pub invalid_replies: AtomicU64,
    /// Decisions taken by the fallback after `max_retries` re-asks failed.
    pub fallbacks: AtomicU64,
    /// Targets found by asking the model because the catalog lookup found none.
    pub model_targets: AtomicU64,
    /// Completions answered from the response cache instead of the model.
    pub cached: AtomicU64,
    /// Prompt tokens read over every completion.
    pub prompt_tokens: AtomicU64,
    /// Tokens generated over every completion.
    pub completion_tokens: AtomicU64,
    /// Time spent in the backend, microseconds.
    pub model_micros: AtomicU64,
}

/// A copy of [`LlmStats`] for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
pub struct LlmStatsSnapshot {
    /// Decisions asked for.
    pub decisions: u64,
    /// Completions, cached ones included.
    pub completions: u64,
    /// Choice scorings.
    pub scorings: u64,
    /// Replies the parser rejected.
    pub invalid_replies: u64,
    /// Decisions taken by the fallback.
    pub fallbacks: u64,
    /// Targets found by asking the model.
    pub model_targets: u64,
    /// Completions answered from the response cache.
    pub cached: u64,
    /// Prompt tokens read.
    pub prompt_tokens: u64,
    /// Tokens generated.
    pub completion_tokens: u64,
    /// Time spent in the backend, microseconds.
    pub model_micros: u64,
}

impl std::ops::Add for LlmStatsSnapshot {
    type Output = LlmStatsSnapshot;
    /// The counts of two runs together (the shards of one evaluation).
    fn add(self, o: LlmStatsSnapshot) -> LlmStatsSnapshot {
        LlmStatsSnapshot {
            decisions: self.decisions + o.decisions,
            completions: self.completions + o.completions,
            scorings: self.scorings + o.scorings,
            invalid_replies: self.invalid_replies + o.invalid_replies,
            fallbacks: self.fallbacks + o.fallbacks,
            model_targets: self.model_targets + o.model_targets,
            cached: self.cached + o.cached,
            prompt_tokens: self.prompt_tokens + o.prompt_tokens,
            completion_tokens: self.completion_tokens + o.completion_tokens,
            model_micros: self.model_micros + o.model_micros,
        }
    }
}

impl std::ops::Sub for LlmStatsSnapshot {
    type Output = LlmStatsSnapshot;
    /// The counts of `self` since `before` (saturating, so a reset never underflows).
    fn sub(self, before: LlmStatsSnapshot) -> LlmStatsSnapshot {
        LlmStatsSnapshot {
            decisions: self.decisions.saturating_sub(before.decisions),
            completions: self.completions.saturating_sub(before.completions),
            scorings: self.scorings.saturating_sub(before.scorings),
            invalid_replies: self.invalid_replies.saturating_sub(before.invalid_replies),
            fallbacks: self.fallbacks.saturating_sub(before.fallbacks),
            model_targets: self.model_targets.saturating_sub(before.model_targets),
            cached: self.cached.saturating_sub(before.cached),
            prompt_tokens: self.prompt_tokens.saturating_sub(before.prompt_tokens),
            completion_tokens: self.completion_tokens.saturating_sub(before.completion_tokens),
            model_micros: self.model_micros.saturating_sub(before.model_micros),
        }
    }
}

impl LlmStatsSnapshot {
    /// Replies the parser rejected, per completion.
    pub fn invalid_rate(&self) -> f64 {
        self.invalid_replies as f64 / self.completions.max(1) as f64
    }
    /// Mean time in the model per decision, milliseconds.
    pub fn ms_per_decision(&self) -> f64 {
        self.model_micros as f64 / 1000.0 / self.decisions.max(1) as f64
    }
    /// Tokens read and written (prompt plus completion) per second of model time; scorings
    /// count no tokens.
    pub fn tokens_per_second(&self) -> f64 {
        (self.prompt_tokens + self.completion_tokens) as f64 / (self.model_micros as f64 / 1e6).max(1e-9)
    }
}

impl LlmStats {
    /// The counters' current values.
    pub fn snapshot(&self) -> LlmStatsSnapshot {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LlmStatsSnapshot {
            decisions: g(&self.decisions),
            completions: g(&self.completions),
            scorings: g(&self.scorings),
            invalid_replies: g(&self.invalid_replies),
            fallbacks: g(&self.fallbacks),
            model_targets: g(&self.model_targets),
            cached: g(&self.cached),
            prompt_tokens: g(&self.prompt_tokens),
            completion_tokens: g(&self.completion_tokens),
            model_micros: g(&self.model_micros),
        }
    }
    fn bump(a: &AtomicU64) {
        a.fetch_add(1, Ordering::Relaxed);
    }
}

/// An LLM-driven policy. The backend is optional: without one, the structured chain still
/// decides when sizes come from the catalog and the question names a catalog object, and
/// any call that needs the model returns [`PolicyError::Backend`].
pub struct LlmPolicy<'c> {
    catalog: &'c Catalog,
    backend: Option<Box<dyn LlmBackend + 'c>>,
    /// How the backend was built, for [`Policy::spec`].
    backend_spec: BackendSpec,
    prompts: PromptSet,
    config: LlmConfig,
    stats: Arc<LlmStats>,
    name: String,
    /// The paper chain's conversation so far in this episode.
    messages: Vec<Message>,
    /// Observations already written into `messages`.
    reported: usize,
    /// The structured chain's per-episode memory.
    memory: structured::Memory,
    /// Model calls of the decision being taken.
    calls: Vec<ModelCall>,
    /// The current episode's seed.
    seed: u64,
}

impl<'c> LlmPolicy<'c> {
    /// A policy finding objects in `catalog`, with its own counters, the templates of
    /// [`PromptSet::load`], and `backend`'s own spec (the default spec without one).
    pub fn new(catalog: &'c Catalog, backend: Option<Box<dyn LlmBackend + 'c>>, config: LlmConfig) -> Self {
        let name = config.policy_name();
        let backend_spec = backend.as_ref().map(|b| b.spec()).unwrap_or_default();
        LlmPolicy {
            catalog,
            backend,
            backend_spec,
            prompts: PromptSet::load(),
            config,
            stats: Arc::new(LlmStats::default()),
            name,
            messages: Vec::new(),
            reported: 0,
            memory: structured::Memory::default(),
            calls: Vec::new(),
            seed: 0,
        }
    }

    /// Records `spec` as the backend's in [`Policy::spec`] (for a policy built without a
    /// backend, or with one standing in for the recorded one).
    pub fn with_backend_spec(mut self, spec: BackendSpec) -> Self {
        self.backend_spec = spec;
        self
    }

    /// Uses these templates instead of [`PromptSet::load`].
    pub fn with_prompts(mut self, prompts: PromptSet) -> Self {
        self.prompts = prompts;
        self
    }

    /// Counts into `stats`, so that policies built per worker thread add up in one place.
    pub fn with_stats(mut self, stats: Arc<LlmStats>) -> Self {
        self.stats = stats;
        self
    }

    /// The counters this policy adds to.
    pub fn stats(&self) -> &Arc<LlmStats> {
        &self.stats
    }

    /// The settings it decides with.
    pub fn config(&self) -> &LlmConfig {
        &self.config
    }

    /// The paper chain's conversation in the current episode, for traces.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    fn backend(&mut self) -> Result<&mut (dyn LlmBackend + 'c), PolicyError> {
        self.backend.as_deref_mut().ok_or(PolicyError::NoBackend)
    }

    /// A completion, counted and recorded; `on_token` sees the text as it streams.
    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, PolicyError> {
        let c = self.backend()?.complete(req, on_token).map_err(PolicyError::Backend)?;
        LlmStats::bump(&self.stats.completions);
        if c.cached {
            LlmStats::bump(&self.stats.cached);
        }
        self.stats.prompt_tokens.fetch_add(c.prompt_tokens as u64, Ordering::Relaxed);
        self.stats.completion_tokens.fetch_add(c.completion_tokens as u64, Ordering::Relaxed);
        self.stats.model_micros.fetch_add(c.elapsed.as_micros() as u64, Ordering::Relaxed);
        self.calls.push(ModelCall::Complete {
            request: req.clone(),
            text: c.text.clone(),
            prompt_tokens: c.prompt_tokens,
            completion_tokens: c.completion_tokens,
            finish: c.finish,
            ms: c.elapsed.as_secs_f64() * 1e3,
            cached: c.cached,
        });
        Ok(c)
    }

    /// Log-probabilities of `choices`, counted and recorded.
    fn score(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, PolicyError> {
        let t = std::time::Instant::now();
        let s = self.backend()?.score_choices(prompt, choices).map_err(PolicyError::Backend)?;
        let elapsed = t.elapsed();
        LlmStats::bump(&self.stats.scorings);
        self.stats.model_micros.fetch_add(elapsed.as_micros() as u64, Ordering::Relaxed);
        if s.len() != choices.len() {
            return Err(PolicyError::ScoreCount { scores: s.len(), choices: choices.len() });
        }
        self.calls.push(ModelCall::Score {
            prompt: prompt.clone(),
            choices: choices.to_vec(),
            scores: s.clone(),
            ms: elapsed.as_secs_f64() * 1e3,
        });
        Ok(s)
    }
}

impl Policy for LlmPolicy<'_> {
    fn name(&self) -> &str {
        &self.name
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::Llm { config: self.config.clone(), backend: self.backend_spec.clone() }
    }

    fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.messages.clear();
        self.reported = 0;
        self.memory = structured::Memory::default();
        self.calls.clear();
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        self.decide_streaming(view, &mut |_| {})
    }

    fn decide_streaming(&mut self, view: &EpisodeView, text: &mut dyn FnMut(&str)) -> Result<PolicyOutput, PolicyError> {
        LlmStats::bump(&self.stats.decisions);
        self.calls.clear();
        let mut out = match self.config.chain {
            Chain::Paper => self.decide_paper(view, text),
            Chain::Structured => self.decide_structured(view),
        }?;
        out.calls = std::mem::take(&mut self.calls);
        Ok(out)
    }
}
