//! The LLM policies of appendix A: the `paper` chain (the initial prompt, free reasoning and one
//! action per turn) and the `structured` chain for small models (the target and each size
//! comparison chosen by log-probability, then table 5.2's rule).

pub mod parse;
pub mod prompts;
mod paper;
mod structured;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use roep_llm::{LlmBackend, Message};
use roep_sim::Catalog;
use serde::Serialize;

use crate::policy::{EpisodeView, Policy, PolicyError, PolicyOutput};
pub use parse::{parse_action, ParseError};
pub use prompts::PromptSet;
pub use structured::{Relation, SizeJudgement};

/// Which prompt chain decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Chain {
    Paper,
    Structured,
}

/// Where the structured chain's size comparisons come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sizes {
    /// Ask the model, with no size information in the prompt.
    Ask,
    /// Ask the model, with the catalog's heights and categories written in the prompt.
    Hint,
    /// Use the catalog's size categories; the model is not asked.
    Catalog,
}

#[derive(Debug, Clone)]
pub struct LlmConfig {
    pub chain: Chain,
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
}

impl LlmConfig {
    pub fn new(chain: Chain) -> Self {
        LlmConfig { chain, sizes: Sizes::Ask, max_retries: 2, max_tokens: 96, max_objects: None, reveal_moves: 2 }
    }
    pub fn sizes(mut self, sizes: Sizes) -> Self {
        self.sizes = sizes;
        self
    }
    pub fn max_objects(mut self, m: Option<usize>) -> Self {
        self.max_objects = m;
        self
    }
}

/// Counters over every episode a policy (and its clones sharing the same [`Arc`]) decided.
#[derive(Debug, Default)]
pub struct LlmStats {
    pub decisions: AtomicU64,
    pub completions: AtomicU64,
    pub scorings: AtomicU64,
    /// Replies the parser rejected (each one led to a re-ask or the fallback).
    pub invalid_replies: AtomicU64,
    /// Decisions taken by the fallback after `max_retries` re-asks failed.
    pub fallbacks: AtomicU64,
    /// Targets found by asking the model because the catalog lookup found none.
    pub model_targets: AtomicU64,
}

/// A copy of [`LlmStats`] for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct LlmStatsSnapshot {
    pub decisions: u64,
    pub completions: u64,
    pub scorings: u64,
    pub invalid_replies: u64,
    pub fallbacks: u64,
    pub model_targets: u64,
}

impl LlmStats {
    pub fn snapshot(&self) -> LlmStatsSnapshot {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LlmStatsSnapshot {
            decisions: g(&self.decisions),
            completions: g(&self.completions),
            scorings: g(&self.scorings),
            invalid_replies: g(&self.invalid_replies),
            fallbacks: g(&self.fallbacks),
            model_targets: g(&self.model_targets),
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
}

impl<'c> LlmPolicy<'c> {
    pub fn new(catalog: &'c Catalog, backend: Option<Box<dyn LlmBackend + 'c>>, config: LlmConfig) -> Self {
        let name = match config.chain {
            Chain::Paper => "llm-paper".to_string(),
            Chain::Structured => format!("llm-structured-{}", match config.sizes {
                Sizes::Ask => "ask",
                Sizes::Hint => "hint",
                Sizes::Catalog => "catalog",
            }),
        };
        LlmPolicy {
            catalog,
            backend,
            prompts: PromptSet::load(),
            config,
            stats: Arc::new(LlmStats::default()),
            name,
            messages: Vec::new(),
            reported: 0,
            memory: structured::Memory::default(),
        }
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

    pub fn stats(&self) -> &Arc<LlmStats> {
        &self.stats
    }

    pub fn config(&self) -> &LlmConfig {
        &self.config
    }

    /// The paper chain's conversation in the current episode, for traces.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    fn backend(&mut self) -> Result<&mut (dyn LlmBackend + 'c), PolicyError> {
        self.backend
            .as_deref_mut()
            .ok_or_else(|| PolicyError::Backend("this policy has no LLM backend, and this step needs one".into()))
    }
}

impl Policy for LlmPolicy<'_> {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _seed: u64) {
        self.messages.clear();
        self.reported = 0;
        self.memory = structured::Memory::default();
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        LlmStats::bump(&self.stats.decisions);
        match self.config.chain {
            Chain::Paper => self.decide_paper(view),
            Chain::Structured => self.decide_structured(view),
        }
    }
}
