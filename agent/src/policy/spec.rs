//! Which policy decides, as one typed value: parsed from `--policy`, written into every trace,
//! and built by one fallible [`PolicySpec::prepare`] that every caller uses (evaluation,
//! ask/chat, the ROS 2 agent, replay, training's evaluation).

use std::path::PathBuf;
use std::sync::Arc;

use roep_llm::{BackendSpec, LlmBackend, LlmError};
use roep_sim::Catalog;
use serde::{Deserialize, Serialize};

use super::llm::{LlmConfig, LlmPolicy, LlmStats};
use super::rules::{Rule, RuleOptions, Rules};
use super::Policy;
use crate::rl::{RlError, RlModel, RlPolicy};

/// A policy and its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PolicySpec {
    /// A rule baseline registered in [`Rules`] (`passive`, `random`, `exhaustive`, `ideal`).
    Rule {
        /// The rule's registered name.
        name: String,
        /// What the rule is told about the task.
        #[serde(default)]
        options: RuleOptions,
    },
    /// The RL agent of a checkpoint directory.
    Rl {
        /// The checkpoint directory.
        checkpoint: PathBuf,
        /// A second checkpoint, with a count head, that answers the "how many" questions
        /// `checkpoint`'s head cannot (plain `rl`: the shipped agent/models/rl-count). Traces
        /// written before counting have none.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        counting: Option<PathBuf>,
    },
    /// An LLM prompt chain and the backend that runs it.
    Llm {
        /// The chain and its settings.
        config: LlmConfig,
        /// How to build the backend.
        backend: BackendSpec,
    },
}

/// Why a policy could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// No rule is registered under this name, and it is not `rl` or `llm`.
    #[error("unknown policy `{name}`: expected one of {known}, rl, llm")]
    UnknownPolicy {
        /// The name asked for.
        name: String,
        /// The registered rule names, comma-separated.
        known: String,
    },
    /// The RL checkpoint could not be loaded, or was trained on another detector than the one
    /// perceiving.
    #[error("loading the RL checkpoint {}", dir.display())]
    Checkpoint {
        /// The checkpoint directory.
        dir: PathBuf,
        /// What went wrong.
        #[source]
        source: RlError,
    },
    /// A `pixels` RL checkpoint, but no trained detector perceives to give it features.
    #[error("{} reads the trained detector's features of rendered views; it cannot run with --detector {detector}", dir.display())]
    PixelsWithoutDetector {
        /// The checkpoint directory.
        dir: PathBuf,
        /// The `--detector` perceiving.
        detector: String,
    },
    /// The LLM backend could not be built (a missing model file, a bad URL, ...).
    #[error("setting up the LLM backend (scripts/setup.sh installs the embedded model)")]
    Backend(#[source] LlmError),
}

impl std::str::FromStr for PolicySpec {
    type Err = SpecError;
    /// A rule baseline's name, `rl` (the shipped checkpoint) or `llm` (the structured chain
    /// with catalog hints on the embedded backend); flags then refine the settings.
    fn from_str(s: &str) -> Result<Self, SpecError> {
        Self::parse(s.trim(), &Rules::default())
    }
}

impl PolicySpec {
    /// A rule baseline by name, with no task options.
    pub fn rule(name: &str) -> Self {
        PolicySpec::Rule { name: name.into(), options: RuleOptions::default() }
    }

    /// `name` against the rules of `rules` (see [`str::parse`]).
    pub fn parse(name: &str, rules: &Rules) -> Result<Self, SpecError> {
        match name {
            "rl" => Ok(PolicySpec::Rl {
                checkpoint: crate::rl::default_checkpoint_dir(),
                counting: Some(crate::rl::checkpoint::default_counting_dir()),
            }),
            "llm" => Ok(PolicySpec::Llm { config: LlmConfig::embedded_default(), backend: BackendSpec::default() }),
            n if rules.get(n).is_some() => Ok(PolicySpec::rule(n)),
            n => Err(SpecError::UnknownPolicy { name: n.into(), known: rules.names().join(", ") }),
        }
    }

    /// The `--policy` name that selects this kind: a rule's name, `rl` or `llm`.
    pub fn kind_name(&self) -> &str {
        match self {
            PolicySpec::Rule { name, .. } => name,
            PolicySpec::Rl { .. } => "rl",
            PolicySpec::Llm { .. } => "llm",
        }
    }

    /// The name in reports, e.g. `ideal`, `rl`, `llm-paper`.
    pub fn name(&self) -> String {
        match self {
            PolicySpec::Rule { name, .. } => name.clone(),
            PolicySpec::Rl { .. } => "rl".into(),
            PolicySpec::Llm { config, .. } => config.policy_name(),
        }
    }

    /// This spec told how many objects the task's tables hold (`None`: unknown, as for
    /// hand-written scenarios). Rule and LLM policies use it; the RL agent learnt it.
    pub fn with_max_objects(mut self, max_objects: Option<usize>) -> Self {
        match &mut self {
            PolicySpec::Rule { options, .. } => options.max_objects = max_objects,
            PolicySpec::Llm { config, .. } => config.max_objects = max_objects,
            PolicySpec::Rl { .. } => {}
        }
        self
    }

    /// Checks the spec and loads what every instance shares (a checkpoint's weights, a model
    /// file's first load), so that a bad setting is one error here, not one per worker.
    pub fn prepare<'c>(&self, ctx: &BuildContext<'c>) -> Result<PolicyMaker<'c>, SpecError> {
        self.prepare_checked(ctx, true)
    }

    /// [`Self::prepare`] for a replay: the recorded observations and model outputs stand in for
    /// the detector and the backend, so neither is checked or loaded.
    pub fn prepare_for_replay<'c>(&self, ctx: &BuildContext<'c>) -> Result<PolicyMaker<'c>, SpecError> {
        self.prepare_checked(ctx, false)
    }

    fn prepare_checked<'c>(&self, ctx: &BuildContext<'c>, live: bool) -> Result<PolicyMaker<'c>, SpecError> {
        let kind = match self {
            PolicySpec::Rule { name, options } => match ctx.rules.get(name) {
                Some(rule) => Kind::Rule(*rule, *options),
                None => return Err(SpecError::UnknownPolicy { name: name.clone(), known: ctx.rules.names().join(", ") }),
            },
            PolicySpec::Rl { checkpoint, counting } => {
                let load = |dir: &PathBuf| -> Result<(RlModel, PathBuf), SpecError> {
                    let (model, ck) = crate::rl::checkpoint::load(dir, ctx.catalog)
                        .map_err(|source| SpecError::Checkpoint { dir: dir.clone(), source })?;
                    if live && ck.obs == crate::rl::ObsKind::Pixels {
                        match &ctx.detector_dir {
                            Some(det) => ck.check_detector(det).map_err(|source| SpecError::Checkpoint { dir: dir.clone(), source })?,
                            None => return Err(SpecError::PixelsWithoutDetector { dir: dir.clone(), detector: ctx.detector.clone() }),
                        }
                    }
                    Ok((model, dir.clone()))
                };
                Kind::Rl(Box::new(load(checkpoint)?), counting.as_ref().map(load).transpose()?.map(Box::new))
            }
            PolicySpec::Llm { config, backend } => {
                if live && config.needs_model() {
                    // One load up front: a missing model or a bad URL is reported once.
                    drop(backend.build(None).map_err(SpecError::Backend)?);
                }
                Kind::Llm(config.clone(), backend.clone())
            }
        };
        Ok(PolicyMaker { catalog: ctx.catalog, kind, cache: ctx.llm_cache.clone(), stats: ctx.stats.clone() })
    }
}

/// What building a policy may need besides its spec.
#[derive(Clone)]
pub struct BuildContext<'c> {
    /// The catalog policies find objects in.
    pub catalog: &'c Catalog,
    /// The rule baselines a [`PolicySpec::Rule`] name is looked up in.
    pub rules: Rules,
    /// The trained detector perceiving, if any (a `pixels` RL checkpoint must match it).
    pub detector_dir: Option<PathBuf>,
    /// The `--detector` perceiving, for messages.
    pub detector: String,
    /// The LLM response cache directory (`None`: ask the model every time).
    pub llm_cache: Option<PathBuf>,
    /// Where LLM policies count their calls.
    pub stats: Arc<LlmStats>,
}

impl<'c> BuildContext<'c> {
    /// The built-in rules, no detector, no cache.
    pub fn new(catalog: &'c Catalog) -> Self {
        BuildContext {
            catalog,
            rules: Rules::default(),
            detector_dir: None,
            detector: "gt".into(),
            llm_cache: None,
            stats: Arc::new(LlmStats::default()),
        }
    }
}

enum Kind {
    Rule(Rule, RuleOptions),
    /// The model and its checkpoint, and the counting one if any (boxed: two models are large).
    Rl(Box<(RlModel, PathBuf)>, Option<Box<(RlModel, PathBuf)>>),
    Llm(LlmConfig, BackendSpec),
}

/// A checked spec that builds policies: one per worker thread, each with its own state (and
/// its own LLM backend).
pub struct PolicyMaker<'c> {
    catalog: &'c Catalog,
    kind: Kind,
    cache: Option<PathBuf>,
    stats: Arc<LlmStats>,
}

impl<'c> PolicyMaker<'c> {
    /// A new policy with its own state; an LLM policy that needs a model gets its own backend,
    /// built from the spec with the context's response cache.
    pub fn build(&self) -> Result<Box<dyn Policy + Send + 'c>, SpecError> {
        match &self.kind {
            Kind::Llm(config, spec) if config.needs_model() => {
                let backend = spec.build(self.cache.as_deref()).map_err(SpecError::Backend)?;
                self.build_llm(Some(backend))
            }
            _ => self.build_llm(None),
        }
    }

    /// An LLM policy answered by `backend` (a replay of recorded calls, say) instead of the
    /// spec's own; other policies ignore it.
    pub fn build_with_backend(&self, backend: Box<dyn LlmBackend>) -> Result<Box<dyn Policy + Send + 'c>, SpecError> {
        self.build_llm(Some(backend))
    }

    fn build_llm(&self, backend: Option<Box<dyn LlmBackend>>) -> Result<Box<dyn Policy + Send + 'c>, SpecError> {
        Ok(match &self.kind {
            Kind::Rule(rule, options) => (rule.build)(self.catalog, *options),
            Kind::Rl(own, counting) => {
                let p = RlPolicy::new(self.catalog, own.0.clone(), own.1.clone());
                Box::new(match counting {
                    Some(c) => p.with_counting(c.0.clone(), c.1.clone()),
                    None => p,
                })
            }
            Kind::Llm(config, spec) => {
                let backend = backend.map(|b| b as Box<dyn LlmBackend + 'c>);
                Box::new(
                    LlmPolicy::new(self.catalog, backend, config.clone()).with_backend_spec(spec.clone()).with_stats(self.stats.clone()),
                )
            }
        })
    }

    /// The LLM calls counted by every policy this maker built.
    pub fn stats(&self) -> &Arc<LlmStats> {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::llm::{Chain, Sizes};

    #[test]
    fn names_parse_to_specs_that_round_trip_through_json() {
        for name in ["passive", "random", "exhaustive", "ideal", "rl", "llm"] {
            let spec: PolicySpec = name.parse().unwrap();
            let back: PolicySpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
            assert_eq!(back, spec);
        }
        let e = "greedy".parse::<PolicySpec>().unwrap_err().to_string();
        assert!(e.contains("greedy") && e.contains("ideal") && e.contains("llm"), "{e}");
    }

    #[test]
    fn prepared_specs_build_the_policy_they_name() {
        let c = Catalog::embedded();
        let ctx = BuildContext::new(c);
        for name in ["passive", "ideal", "rl"] {
            let spec: PolicySpec = name.parse().unwrap();
            let p = spec.prepare(&ctx).unwrap().build().unwrap();
            assert_eq!(p.name(), name);
            assert_eq!(p.spec(), spec);
        }
        let structured =
            PolicySpec::Llm { config: LlmConfig::new(Chain::Structured).sizes(Sizes::Catalog), backend: BackendSpec::default() };
        let p = structured.prepare(&ctx).unwrap().build().unwrap();
        assert_eq!(p.spec(), structured);
        let missing = PolicySpec::Rl { checkpoint: "/no/such/checkpoint".into(), counting: None };
        let e = missing.prepare(&ctx).err().unwrap().to_string();
        assert!(e.contains("/no/such/checkpoint"), "{e}");
    }
}
