//! The JSON document `roep eval --json` writes, and merging the documents of a sharded run
//! (`roep eval --shard K/N`, then `roep eval merge`) into the one an unsharded run writes.
//!
//! A document holds, per policy, what the run was asked to do ([`RunSpec`]), the per-level
//! table, and one [`EpisodeSummary`] per episode. The table is recomputed from the summaries
//! on merge, so a merged document holds the same records, accuracies and intervals as one run
//! of the whole plan; counters (LLM calls, reasoning checks, size judgements) are added.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use roep_sim::generator::Level;
use serde::{Deserialize, Serialize};

use crate::eval::{median, Consistency, EpisodeRecord, LevelResult, PolicyReport, ScenarioResult, SizeConfusion};
use crate::policy::llm::LlmStatsSnapshot;
use crate::policy::{Answer, PolicySpec};

/// The most shards a run may be split into.
pub const MAX_SHARDS: u64 = 100_000;
/// The largest evaluation document `roep eval merge` reads.
pub const MAX_DOCUMENT_BYTES: u64 = 1 << 30;

/// The `index`-th of `count` disjoint parts of a run: episode `i` of every level (and scenario
/// `i` of the plan) belongs to part `i mod count`. Interleaving keeps every part's share of
/// each level, and of slow LLM episodes, even.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Shard {
    index: u64,
    count: u64,
}

/// A `--shard` value that is not `K/N` with `0 <= K < N`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("shard `{0}`: expected K/N with 0 <= K < N <= {MAX_SHARDS}, e.g. 0/4 (K counts from 0, like a Kubernetes completion index)")]
pub struct ShardError(String);

impl Shard {
    /// The whole run, unsplit.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Part `index` of `count`.
    pub fn new(index: u64, count: u64) -> Result<Shard, ShardError> {
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(ShardError(format!("{index}/{count}")));
        }
        Ok(Shard { index, count })
    }

    /// Which part this is, from 0.
    pub fn index(&self) -> u64 {
        self.index
    }

    /// How many parts the run is split into.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Whether this is the whole run.
    pub fn is_whole(&self) -> bool {
        self.count == 1
    }

    /// Whether episode (or scenario) `i` belongs to this part.
    pub fn holds(&self, i: u64) -> bool {
        i % self.count == self.index
    }

    /// How many of `0..n` belong to this part.
    pub fn size_of(&self, n: u64) -> u64 {
        if n > self.index {
            (n - self.index - 1) / self.count + 1
        } else {
            0
        }
    }
}

impl FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Shard, ShardError> {
        let bad = || ShardError(s.chars().take(40).filter(|c| !c.is_control()).collect());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (k.trim().parse::<u64>().map_err(|_| bad())?, n.trim().parse::<u64>().map_err(|_| bad())?);
        Shard::new(k, n).map_err(|_| bad())
    }
}

impl TryFrom<String> for Shard {
    type Error = ShardError;
    fn try_from(s: String) -> Result<Shard, ShardError> {
        s.parse()
    }
}

impl From<Shard> for String {
    fn from(s: Shard) -> String {
        s.to_string()
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What a run was asked to do: shards merge only when everything here but the shard agrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// The generated levels, in run order.
    pub levels: Vec<Level>,
    /// Episodes per level (of the whole run, not of one shard).
    pub episodes: u64,
    /// The run's seed.
    pub seed: u64,
    /// The scenario files, in run order.
    pub scenarios: Vec<String>,
    /// The rest of the set-up in words (objects, perception, motion), as the table's heading
    /// prints it.
    pub setup: String,
    /// The part of the run this document holds; absent for the whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
}

/// One episode's outcome, as much as the table and a merge need.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// The level it was drawn from.
    pub level: Level,
    /// Its number within the level.
    pub index: u64,
    /// Catalog name of the object asked about.
    pub query: String,
    /// The right answer: whether that object is on the table, or how many of it are.
    pub truth: Answer,
    /// The policy's answer.
    pub answer: Answer,
    /// Whether the answer matched the truth.
    pub correct: bool,
    /// Moves made.
    pub moves: usize,
    /// Whether the runner had to stop an over-long policy.
    pub intervened: bool,
    /// Model time of each decision that called a model, ms (empty for rule policies).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub model_ms: Vec<f64>,
}

impl EpisodeSummary {
    /// The summary of a scored episode.
    pub fn of(r: &EpisodeRecord) -> EpisodeSummary {
        EpisodeSummary {
            level: r.level,
            index: r.index,
            query: r.query.clone(),
            truth: r.truth,
            answer: r.trace.answer,
            correct: r.correct,
            moves: r.trace.moves,
            intervened: !r.trace.interventions.is_empty(),
            model_ms: r
                .trace
                .steps
                .iter()
                .filter(|s| !s.output.calls.is_empty())
                .map(|s| s.output.calls.iter().map(|c| c.ms()).sum())
                .collect(),
        }
    }
}

/// A scenario's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioSummary {
    /// The scenario file.
    pub file: String,
    /// Whether the answer matched the truth.
    pub correct: bool,
    /// Moves made.
    pub moves: usize,
    /// The answer, `yes`, `no` or a count.
    pub answer: String,
    /// The truth, `yes`, `no` or a count.
    pub truth: String,
    /// The question asked.
    pub question: String,
    /// The actions taken, in order.
    pub actions: Vec<String>,
}

impl ScenarioSummary {
    /// The summary of a scenario's result.
    pub fn of(r: &ScenarioResult) -> ScenarioSummary {
        ScenarioSummary {
            file: r.file.clone(),
            correct: r.correct,
            moves: r.moves,
            answer: r.answer.to_string(),
            truth: r.truth.to_string(),
            question: r.question.clone(),
            actions: r.trace.steps.iter().map(|s| s.output.decision.action_name().to_string()).collect(),
        }
    }
}

/// One policy's part of an evaluation document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyDocument {
    /// The policy's name, as the table's column says it.
    pub policy: String,
    /// The policy, as `roep replay` and a merge read it.
    pub spec: PolicySpec,
    /// What the run was asked to do.
    pub run: RunSpec,
    /// The run was interrupted: some levels hold fewer episodes than asked for.
    pub partial: bool,
    /// Accuracy and moves per level.
    pub levels: Vec<LevelResult>,
    /// Each scenario's outcome, in run order.
    pub scenarios: Vec<ScenarioSummary>,
    /// LLM counters per level (and `scenarios`), for `--policy llm`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub llm: Vec<(String, LlmStatsSnapshot)>,
    /// Decisions whose reasoning supported the action (roep's prompt), per level.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reasoning: Vec<(String, Consistency)>,
    /// Median model time per decision, ms, per level.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub decision_ms: Vec<(String, f64)>,
    /// The structured chain's size judgements against the catalog, per level.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sizes: Vec<(String, SizeConfusion)>,
    /// Every episode, by level in run order, then by index.
    pub episodes: Vec<EpisodeSummary>,
}

impl PolicyDocument {
    /// The document of `report`, from a run asked to do `run`.
    pub fn of(report: &PolicyReport, run: &RunSpec, partial: bool) -> PolicyDocument {
        PolicyDocument {
            policy: report.name.clone(),
            spec: report.spec.clone(),
            run: run.clone(),
            partial,
            levels: report.levels.clone(),
            scenarios: report.scenarios.iter().map(ScenarioSummary::of).collect(),
            llm: report.llm.clone(),
            reasoning: report.reasoning.clone(),
            decision_ms: report.decision_ms.clone(),
            sizes: report.sizes.clone(),
            episodes: report.episodes.clone(),
        }
    }
}

/// Reads an evaluation document: one policy's object, or an array of them.
pub fn read_document(path: &Path) -> Result<Vec<PolicyDocument>, MergeError> {
    let io = |e: std::io::Error| MergeError::Read { path: path.to_path_buf(), reason: e.to_string() };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_DOCUMENT_BYTES {
        return Err(MergeError::Read { path: path.to_path_buf(), reason: format!("{len} bytes, more than {MAX_DOCUMENT_BYTES}") });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        Many(Vec<PolicyDocument>),
        One(Box<PolicyDocument>),
    }
    let doc: OneOrMany = serde_json::from_str(&text).map_err(|e| MergeError::Read {
        path: path.to_path_buf(),
        reason: format!("not a `roep eval --json` document of this version (line {}: {e})", e.line()),
    })?;
    Ok(match doc {
        OneOrMany::Many(v) => v,
        OneOrMany::One(d) => vec![*d],
    })
}

/// Why shards could not be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A document could not be read.
    #[error("{}: {reason}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// Nothing to merge.
    #[error("no documents to merge")]
    Empty,
    /// A document is not a shard, or is a partial one.
    #[error("{}: {reason}", path.display())]
    NotAShard {
        /// The file.
        path: PathBuf,
        /// What it is instead.
        reason: String,
    },
    /// Two documents come from runs asked to do different things.
    #[error("{} and {} are shards of different runs: {what} differs", first.display(), other.display())]
    Different {
        /// The first document.
        first: PathBuf,
        /// The one that differs from it.
        other: PathBuf,
        /// What differs.
        what: String,
    },
    /// Two documents hold the same part.
    #[error("{} and {} both hold shard {shard}", first.display(), other.display())]
    Overlap {
        /// One file.
        first: PathBuf,
        /// The other.
        other: PathBuf,
        /// The part both hold.
        shard: Shard,
    },
    /// Parts of the run are missing.
    #[error("shards {missing} of {count} are missing")]
    Missing {
        /// The missing parts, comma-separated.
        missing: String,
        /// How many parts the run has.
        count: u64,
    },
}

/// Merges the documents of every shard of one run into the document the whole run writes.
/// Refuses documents of different runs, partial ones, overlapping parts and missing ones,
/// naming the files.
pub fn merge(docs: &[(PathBuf, Vec<PolicyDocument>)]) -> Result<Vec<PolicyDocument>, MergeError> {
    let (first_path, first) = docs.first().ok_or(MergeError::Empty)?;
    let mut by_shard: BTreeMap<u64, &PathBuf> = BTreeMap::new();
    let mut count = None;
    for (path, doc) in docs {
        let not = |reason: &str| MergeError::NotAShard { path: path.clone(), reason: reason.into() };
        let head = doc.first().ok_or_else(|| not("holds no policy"))?;
        let shard = head.run.shard.ok_or_else(|| not("is a whole run, not a shard (run with --shard K/N)"))?;
        if doc.iter().any(|d| d.partial) {
            return Err(not("is partial (its run was interrupted): finish it with --resume first"));
        }
        if doc.iter().any(|d| d.run.shard != Some(shard)) {
            return Err(not("mixes shards"));
        }
        let names = |d: &[PolicyDocument]| d.iter().map(|p| p.policy.clone()).collect::<Vec<_>>().join(",");
        if doc.len() != first.len() || doc.iter().zip(first).any(|(a, b)| a.policy != b.policy) {
            return Err(MergeError::Different {
                first: first_path.clone(),
                other: path.clone(),
                what: format!("the policies ({} vs {})", names(first), names(doc)),
            });
        }
        for (a, b) in first.iter().zip(doc) {
            let unsharded = |r: &RunSpec| RunSpec { shard: None, ..r.clone() };
            let what = if a.spec != b.spec {
                Some(format!("policy {}'s configuration", a.policy))
            } else if unsharded(&a.run) != unsharded(&b.run) {
                Some(describe_difference(&a.run, &b.run))
            } else if a.run.shard.map(|s| s.count) != b.run.shard.map(|s| s.count) {
                Some(format!("the shard count ({} vs {})", a.run.shard.map_or(1, |s| s.count), b.run.shard.map_or(1, |s| s.count)))
            } else {
                None
            };
            if let Some(what) = what {
                return Err(MergeError::Different { first: first_path.clone(), other: path.clone(), what });
            }
        }
        count = Some(shard.count);
        if let Some(other) = by_shard.insert(shard.index, path) {
            return Err(MergeError::Overlap { first: other.clone(), other: path.clone(), shard });
        }
    }
    let count = count.unwrap_or(1);
    let missing: Vec<String> = (0..count).filter(|k| !by_shard.contains_key(k)).map(|k| k.to_string()).collect();
    if !missing.is_empty() {
        return Err(MergeError::Missing { missing: missing.join(", "), count });
    }
    Ok((0..first.len()).map(|i| merge_policy(docs.iter().map(|(_, d)| &d[i]))).collect())
}

/// Names the first field in which two runs differ.
fn describe_difference(a: &RunSpec, b: &RunSpec) -> String {
    if a.levels != b.levels {
        format!("the levels ({:?} vs {:?})", a.levels, b.levels)
    } else if a.episodes != b.episodes {
        format!("the episodes per level ({} vs {})", a.episodes, b.episodes)
    } else if a.seed != b.seed {
        format!("the seed ({} vs {})", a.seed, b.seed)
    } else if a.scenarios != b.scenarios {
        "the scenarios".into()
    } else {
        format!("the set-up (\"{}\" vs \"{}\")", a.setup, b.setup)
    }
}

/// One policy's shards, already checked to be the parts of one run.
fn merge_policy<'d>(parts: impl Iterator<Item = &'d PolicyDocument>) -> PolicyDocument {
    let parts: Vec<&PolicyDocument> = parts.collect();
    let head = parts[0];
    let run = RunSpec { shard: None, ..head.run.clone() };
    let level_order = |l: &Level| run.levels.iter().position(|x| x == l).unwrap_or(usize::MAX);
    let mut episodes: Vec<EpisodeSummary> = parts.iter().flat_map(|p| p.episodes.iter().cloned()).collect();
    episodes.sort_by_key(|e| (level_order(&e.level), e.index));
    let levels = run
        .levels
        .iter()
        .map(|&l| {
            let of_level: Vec<&EpisodeSummary> = episodes.iter().filter(|e| e.level == l).collect();
            LevelResult::from_summaries(l, of_level.iter().copied())
        })
        .collect();
    let scenario_order = |f: &str| run.scenarios.iter().position(|x| x == f).unwrap_or(usize::MAX);
    let mut scenarios: Vec<ScenarioSummary> = parts.iter().flat_map(|p| p.scenarios.iter().cloned()).collect();
    scenarios.sort_by_key(|s| scenario_order(&s.file));
    // Counters add up set by set, in the order of the first part that reports each set.
    fn add_up<T: Copy>(
        parts: &[&PolicyDocument],
        get: impl Fn(&PolicyDocument) -> &[(String, T)],
        add: impl Fn(T, T) -> T,
    ) -> Vec<(String, T)> {
        let mut out: Vec<(String, T)> = Vec::new();
        for p in parts {
            for (set, v) in get(p) {
                match out.iter_mut().find(|(s, _)| s == set) {
                    Some((_, acc)) => *acc = add(*acc, *v),
                    None => out.push((set.clone(), *v)),
                }
            }
        }
        out
    }
    let llm = add_up(&parts, |p| &p.llm, |a: LlmStatsSnapshot, b| a + b);
    let reasoning = add_up(
        &parts,
        |p| &p.reasoning,
        |a: Consistency, b| Consistency { decisions: a.decisions + b.decisions, consistent: a.consistent + b.consistent },
    );
    let sizes = add_up(&parts, |p| &p.sizes, |a: SizeConfusion, b| a + b);
    // Medians do not add: they are taken again over every decision of the level.
    let decision_ms = add_up(&parts, |p| &p.decision_ms, |a: f64, _| a)
        .into_iter()
        .map(|(set, _)| {
            let ms: Vec<f64> = episodes.iter().filter(|e| e.level.name() == set).flat_map(|e| e.model_ms.iter().copied()).collect();
            (set, median(ms))
        })
        .collect();
    PolicyDocument {
        policy: head.policy.clone(),
        spec: head.spec.clone(),
        run,
        partial: false,
        levels,
        scenarios,
        llm,
        reasoning,
        decision_ms,
        sizes,
        episodes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_disjoint_and_cover_every_index() {
        for n in 1..6 {
            let shards: Vec<Shard> = (0..n).map(|k| Shard::new(k, n).unwrap()).collect();
            for i in 0..50 {
                assert_eq!(shards.iter().filter(|s| s.holds(i)).count(), 1);
            }
            for total in 0..20 {
                assert_eq!(shards.iter().map(|s| s.size_of(total)).sum::<u64>(), total);
                for s in &shards {
                    assert_eq!(s.size_of(total), (0..total).filter(|&i| s.holds(i)).count() as u64);
                }
            }
        }
    }

    #[test]
    fn shard_flags_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!("2/3".parse::<Shard>().unwrap(), Shard::new(2, 3).unwrap());
        assert_eq!(Shard::new(2, 3).unwrap().to_string(), "2/3");
        for bad in ["3/3", "0/0", "1", "a/b", "-1/2", "1/200000", "1/2/3", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("expected K/N"), "{bad}: {e}");
        }
        let json = serde_json::to_string(&Shard::new(1, 4).unwrap()).unwrap();
        assert_eq!(json, "\"1/4\"");
        assert!(serde_json::from_str::<Shard>("\"5/4\"").is_err());
    }
}
