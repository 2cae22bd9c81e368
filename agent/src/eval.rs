//! Evaluation: many seeded episodes per level on all cores, scored against the ground truth,
//! and hand-written scenarios; [`evaluate`] runs a whole plan of policies and sets.

use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

use roep_sim::generator::{mix, Generator, Level, SceneType};
use roep_sim::scene::Scenario;
use roep_sim::world::MAX_MOVES;
use roep_sim::{Catalog, Scene};

use crate::episode::{run_episode, EpisodeError, Trace};
use crate::perception::Perception;
use crate::policy::llm::LlmStatsSnapshot;
use crate::policy::{Answer, Ask, BuildContext, Policy, PolicyMaker, PolicySpec, Question, SpecError};
use crate::report::{EpisodeSummary, Shard};
use crate::robot::{Robot, RobotError};
use crate::sim_robot::SimRobot;

/// Builds a fresh policy for a worker thread (the factory may borrow for `'f`, its policies
/// for `'a`).
pub type PolicyFactory<'f, 'a> = dyn Fn() -> Result<Box<dyn Policy + Send + 'a>, SpecError> + Sync + 'f;
/// Builds the robot for one scene.
pub type RobotFactory<'a> = dyn Fn(Scene) -> Result<Box<dyn Robot + 'a>, RobotError> + Sync + 'a;

/// One scored episode.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct EpisodeRecord {
    /// The level the episode was drawn from.
    pub level: Level,
    /// The episode's number within its level (with the run's seed, it fixes the scene).
    pub index: u64,
    /// What kind of scene the generator drew.
    pub scene_type: SceneType,
    /// Catalog name of the object asked about.
    pub query: String,
    /// The right answer: whether that object is on the table, or on a counting level how many
    /// of it are (`true`/`false` or a number in the file).
    pub truth: Answer,
    /// Whether the answer matched `truth`.
    pub correct: bool,
    /// The episode as the robot lived it.
    pub trace: Trace,
    /// The scene, in memory only (a recording draws it); traces files leave it out, as the seed,
    /// level and index regenerate it (`roep scene`).
    #[serde(skip)]
    pub scene: Option<Scene>,
}

/// Accuracy and moves on one level.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct LevelResult {
    /// The level scored.
    pub level: Level,
    /// Episodes scored.
    pub episodes: usize,
    /// Episodes answered correctly.
    pub correct: usize,
    /// `correct / episodes` (0 without episodes).
    pub accuracy: f64,
    /// Wilson 95% interval of the accuracy.
    pub ci95: [f64; 2],
    /// Mean moves per episode.
    pub mean_moves: f64,
    /// Episodes where the runner had to stop an over-long policy.
    pub interventions: usize,
    /// On a counting level, the mean absolute error of the counts given (`accuracy` is then
    /// exact-count accuracy); `None` on the existence levels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count_mae: Option<f64>,
}

impl LevelResult {
    /// Scores `records`, all of `level`.
    pub fn from_records(level: Level, records: &[EpisodeRecord]) -> Self {
        let summaries: Vec<EpisodeSummary> = records.iter().map(EpisodeSummary::of).collect();
        Self::from_summaries(level, summaries.iter())
    }

    /// Scores `episodes`, all of `level`: what [`Self::from_records`] gives for their records,
    /// so a merge of shards scores as one run does.
    pub fn from_summaries<'e>(level: Level, episodes: impl Iterator<Item = &'e EpisodeSummary>) -> Self {
        let (mut n, mut correct, mut moves, mut interventions) = (0, 0, 0, 0);
        let (mut counted, mut abs_error) = (0usize, 0u64);
        for e in episodes {
            n += 1;
            correct += e.correct as usize;
            moves += e.moves;
            interventions += e.intervened as usize;
            if let Answer::Count(t) = e.truth {
                counted += 1;
                // An answer that is no count at all (the runner stops those) is off by the truth.
                abs_error += e.answer.count_error(e.truth).unwrap_or(t as u32) as u64;
            }
        }
        LevelResult {
            level,
            episodes: n,
            correct,
            accuracy: if n == 0 { 0.0 } else { correct as f64 / n as f64 },
            ci95: wilson(correct, n),
            mean_moves: if n == 0 { 0.0 } else { moves as f64 / n as f64 },
            interventions,
            count_mae: (counted > 0).then(|| abs_error as f64 / counted as f64),
        }
    }
}

/// Wilson score interval at 95% of `k` successes in `n` trials, as `[low, high]` (`[0, 1]`
/// for `n = 0`).
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n_f, p) = (1.959_964, n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n_f;
    let c = (p + z * z / (2.0 * n_f)) / d;
    let h = z * ((p * (1.0 - p) / n_f) + z * z / (4.0 * n_f * n_f)).sqrt() / d;
    [(c - h).max(0.0), (c + h).min(1.0)]
}

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A policy could not be built from its spec.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// An episode failed (robot or policy).
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// An error while evaluating one policy on one set, with both named.
    #[error("policy {policy} on {set}")]
    In {
        /// The policy's kind name.
        policy: String,
        /// A level's name or `scenario FILE`.
        set: String,
        /// What went wrong there.
        #[source]
        source: Box<EvalError>,
    },
    /// The observer could not write a record (the traces file, say).
    #[error("writing the records")]
    Records(#[source] std::io::Error),
    /// A policy that built on the calling thread failed to build on a worker thread.
    #[error("building the policy on a worker thread: {0}")]
    Worker(String),
    /// The run was stopped before the plan was done; the reports hold what finished.
    #[error("interrupted: {done} of {planned} episodes finished")]
    Interrupted {
        /// Episodes and scenarios finished (reused ones included).
        done: u64,
        /// Episodes and scenarios this run planned ([`Plan::total`]).
        planned: u64,
    },
    /// The traces file of an earlier run could not be read back, or does not belong to this
    /// plan.
    #[error("resuming: {0}")]
    Resume(String),
}

/// Runs episodes `0..n` of a level in parallel, one policy per worker thread. `tick` is called
/// once per finished episode.
pub fn run_level<'a>(
    generator: &Generator,
    level: Level,
    n: u64,
    seed: u64,
    policy: &PolicyFactory<'_, 'a>,
    robot: &RobotFactory<'a>,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let on_record = |_: &EpisodeRecord| {
        tick();
        Ok(())
    };
    let stop = AtomicBool::new(false);
    let control = LevelControl { stop: &stop, done: &HashMap::new(), on_record: &on_record, shard: Shard::WHOLE, ahead: None };
    run_level_with(generator, level, n, seed, policy, robot, &control)
}

/// How a level run is steered: a stop flag (episodes not yet started are skipped once it is
/// set), episodes finished by an earlier run (reused, not rerun), and a callback for each newly
/// finished record (called on the worker thread, as soon as the episode ends).
pub struct LevelControl<'s> {
    /// Once set, episodes not yet started are skipped.
    pub stop: &'s AtomicBool,
    /// Episodes finished by an earlier run, by index: reused, not rerun.
    pub done: &'s HashMap<u64, EpisodeRecord>,
    /// Called on the worker thread with each newly finished record; an error ends the level.
    pub on_record: &'s (dyn Fn(&EpisodeRecord) -> std::io::Result<()> + Sync),
    /// The part of the level's episodes to run ([`Shard::WHOLE`] for all of them).
    pub shard: Shard,
    /// When set, no episode starts `ahead` or more places after the oldest unfinished one:
    /// a worker waits instead. A recording that writes episodes in order then never holds more
    /// than `ahead` of them, and never has to write a straggler out of order.
    pub ahead: Option<usize>,
}

/// Holds workers back for [`LevelControl::ahead`]: positions (in the order workers take them)
/// finish in any order; `oldest` is the first unfinished one. An episode must not run rayon work
/// of its own (none does): waiting for it, its thread could take up another worker's loop,
/// which would then wait here for the episode beneath it on the same stack.
struct Gate {
    ahead: Option<usize>,
    state: Mutex<GateState>,
    moved: Condvar,
}

struct GateState {
    oldest: usize,
    finished: Vec<bool>,
    /// A worker failed or panicked: nobody waits any more.
    open: bool,
}

impl Gate {
    fn new(ahead: Option<usize>, n: usize) -> Self {
        Gate { ahead, state: Mutex::new(GateState { oldest: 0, finished: vec![false; n], open: false }), moved: Condvar::new() }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, GateState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Waits until position `k` may start.
    fn enter(&self, k: usize) {
        let Some(ahead) = self.ahead else { return };
        let mut s = self.lock();
        while !s.open && k >= s.oldest + ahead.max(1) {
            s = self.moved.wait(s).unwrap_or_else(|p| p.into_inner());
        }
    }

    /// Position `k` finished.
    fn leave(&self, k: usize) {
        if self.ahead.is_none() {
            return;
        }
        let mut s = self.lock();
        s.finished[k] = true;
        while s.oldest < s.finished.len() && s.finished[s.oldest] {
            s.oldest += 1;
        }
        self.moved.notify_all();
    }

    /// Lets every waiting worker go (after a failure, so that none waits for an episode that
    /// will never finish).
    fn open(&self) {
        self.lock().open = true;
        self.moved.notify_all();
    }
}

/// Opens the gate when its worker unwinds from a panic.
struct OpenOnPanic<'g>(&'g Gate);

impl Drop for OpenOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.open();
        }
    }
}

/// [`run_level`] under `control`. The records come back in episode order; after a stop they
/// are the finished ones only.
pub fn run_level_with<'a>(
    generator: &Generator,
    level: Level,
    n: u64,
    seed: u64,
    policy: &PolicyFactory<'_, 'a>,
    robot: &RobotFactory<'a>,
    control: &LevelControl<'_>,
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let catalog = generator.catalog();
    // Built once here first, so that a policy that cannot be built is reported as such.
    drop(policy()?);
    let shard = control.shard;
    let indices: Vec<u64> = (0..n).filter(|&i| shard.holds(i)).collect();
    // Workers take the next episode from one counter, so episodes finish close to their order
    // (a recording that writes them in sequence buffers only a few), and each worker builds
    // its policy once.
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<EpisodeRecord>>> = indices.iter().map(|_| Mutex::new(None)).collect();
    let workers = rayon::current_num_threads().clamp(1, indices.len().max(1));
    let gate = Gate::new(control.ahead, indices.len());
    let run_one = |pol: &mut Result<Box<dyn Policy + Send + 'a>, SpecError>, index: u64| -> Result<Option<EpisodeRecord>, EvalError> {
        if let Some(r) = control.done.get(&index) {
            return Ok(Some(r.clone()));
        }
        if control.stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let pol = pol.as_mut().map_err(|e| EvalError::Worker(e.to_string()))?;
        let sample = generator.sample(seed, level, index);
        let (question, truth) = question_and_truth(catalog, &sample);
        let mut bot = robot(sample.scene.clone()).map_err(EpisodeError::from)?;
        let trace = run_episode(bot.as_mut(), pol.as_mut(), &question, catalog, episode_seed(seed, index))?;
        let mut record = EpisodeRecord {
            level,
            index,
            scene_type: sample.scene_type,
            query: catalog.get(sample.query).name.clone(),
            truth,
            correct: trace.answer == truth,
            trace,
            scene: Some(sample.scene),
        };
        (control.on_record)(&record).map_err(EvalError::Records)?;
        record.trace.drop_recorded_data();
        record.scene = None;
        Ok(Some(record))
    };
    (0..workers).into_par_iter().try_for_each(|_| {
        let _guard = OpenOnPanic(&gate);
        let mut pol = policy();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            if k >= indices.len() || failed.load(Ordering::Relaxed) {
                return Ok(());
            }
            gate.enter(k);
            if failed.load(Ordering::Relaxed) {
                return Ok(());
            }
            match run_one(&mut pol, indices[k]) {
                Ok(r) => {
                    *slots[k].lock().unwrap_or_else(|p| p.into_inner()) = r;
                    gate.leave(k);
                }
                Err(e) => {
                    failed.store(true, Ordering::Relaxed);
                    gate.open();
                    return Err(e);
                }
            }
        }
    })?;
    Ok(slots.into_iter().filter_map(|m| m.into_inner().unwrap_or_else(|p| p.into_inner())).collect())
}

/// The question a generated sample asks (how many on a counting level, else whether) and its
/// right answer.
pub fn question_and_truth(catalog: &Catalog, sample: &roep_sim::Sample) -> (Question, Answer) {
    let spec = catalog.get(sample.query);
    match sample.count {
        Some(n) => (Question::how_many(spec), Answer::Count(n.min(u8::MAX as usize) as u8)),
        None => (Question::about(spec), Answer::Exists(sample.truth)),
    }
}

/// The seed episode `index` of a run seeded `seed` gives its policy.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    mix(seed ^ 0x5eed, index)
}

/// A policy factory from a prepared spec.
pub fn factory<'a, 'm>(maker: &'m PolicyMaker<'a>) -> impl Fn() -> Result<Box<dyn Policy + Send + 'a>, SpecError> + Sync + 'm {
    move || maker.build()
}

/// The teleporting simulator with `perception`.
pub fn sim_robot<'c>(
    catalog: &'c Catalog,
    perception: Perception<'c>,
) -> impl Fn(Scene) -> Result<Box<dyn Robot + 'c>, RobotError> + Sync + Send + 'c {
    move |scene| SimRobot::new(catalog, scene, &perception).map(|r| Box::new(r) as Box<dyn Robot + 'c>)
}

/// The result of one hand-written scenario.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ScenarioResult {
    /// The scenario's file.
    pub file: String,
    /// The scenario's title.
    pub title: String,
    /// The question as the scenario asks it.
    pub question: String,
    /// The right answer.
    pub truth: Answer,
    /// The policy's answer.
    pub answer: Answer,
    /// Whether `answer` is `truth`.
    pub correct: bool,
    /// Moves made before answering.
    pub moves: usize,
    /// The episode as the robot lived it.
    pub trace: Trace,
    /// The scene, in memory only (a recording draws it); the scenario's file holds it.
    #[serde(skip)]
    pub scene: Option<Scene>,
}

/// Runs one scenario's scene and question with `policy` on a robot from `robot`.
pub fn run_scenario<'a>(
    catalog: &Catalog,
    scenario: &Scenario,
    policy: &mut dyn Policy,
    robot: &RobotFactory<'a>,
    seed: u64,
) -> Result<ScenarioResult, EpisodeError> {
    let mut bot = robot(scenario.scene.clone())?;
    let question = Question::new(scenario.question.clone());
    let truth = match question.asks() {
        Ask::Exists => Answer::Exists(scenario.truth),
        Ask::Count => Answer::from_sightings(Ask::Count, scenario.scene.objects.iter().filter(|o| o.id == scenario.query).count()),
    };
    let trace = run_episode(bot.as_mut(), policy, &question, catalog, seed)?;
    debug_assert!(trace.moves <= MAX_MOVES);
    Ok(ScenarioResult {
        file: scenario.file.clone(),
        title: scenario.title.clone(),
        question: scenario.question.clone(),
        truth,
        answer: trace.answer,
        correct: trace.answer == truth,
        moves: trace.moves,
        trace,
        scene: Some(scenario.scene.clone()),
    })
}

/// What to evaluate: every policy on every level (episodes `0..episodes` from `seed`) and every
/// scenario.
pub struct Plan {
    /// The policies, evaluated in this order.
    pub policies: Vec<PolicySpec>,
    /// The generated levels, in this order.
    pub levels: Vec<Level>,
    /// Episodes per level, `0..episodes` before any sharding.
    pub episodes: u64,
    /// Seeds the generated scenes and the episodes' policies.
    pub seed: u64,
    /// Hand-written scenarios, run after the levels.
    pub scenarios: Vec<Scenario>,
    /// The part of the episodes and scenarios to run ([`Shard::WHOLE`] for all).
    pub shard: Shard,
}

impl Plan {
    /// Episodes in the whole plan, for a progress bar.
    pub fn total(&self) -> u64 {
        (self.level_episodes() * self.levels.len() as u64 + self.shard.size_of(self.scenarios.len() as u64)) * self.policies.len() as u64
    }

    /// Episodes of each level this plan's shard runs.
    pub fn level_episodes(&self) -> u64 {
        self.shard.size_of(self.episodes)
    }
}

/// One policy's results.
#[derive(Debug, Clone)]
pub struct PolicyReport {
    /// The policy's name in reports.
    pub name: String,
    /// The spec it was built from.
    pub spec: PolicySpec,
    /// One result per level run, in plan order.
    pub levels: Vec<LevelResult>,
    /// One result per scenario run, in plan order.
    pub scenarios: Vec<ScenarioResult>,
    /// LLM counters per level (and `scenarios`), for LLM policies.
    pub llm: Vec<(String, LlmStatsSnapshot)>,
    /// How often the reasoning supported the action, per level, for LLM policies on roep's
    /// prompt (whose replies have a checkable form).
    pub reasoning: Vec<(String, Consistency)>,
    /// Median model time per decision, ms, per level (LLM policies).
    pub decision_ms: Vec<(String, f64)>,
    /// The structured chain's size judgements against the catalog's categories, per level
    /// (when the model was asked).
    pub sizes: Vec<(String, SizeConfusion)>,
    /// Every episode run, by level in plan order, then by index.
    pub episodes: Vec<EpisodeSummary>,
}

/// Size judgements by the model (rows: the catalog's answer, columns: the model's), in the
/// order larger, similar, smaller.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct SizeConfusion {
    /// `counts[catalog][model]`, each index 0 larger, 1 similar, 2 smaller.
    pub counts: [[usize; 3]; 3],
}

impl std::ops::Add for SizeConfusion {
    type Output = SizeConfusion;
    /// Both tables' judgements together.
    fn add(mut self, other: SizeConfusion) -> SizeConfusion {
        for (row, o) in self.counts.iter_mut().zip(other.counts) {
            for (c, x) in row.iter_mut().zip(o) {
                *c += x;
            }
        }
        self
    }
}

impl SizeConfusion {
    /// Judgements that agree with the catalog, per judgement.
    pub fn agreement(&self) -> f64 {
        let total: usize = self.counts.iter().flatten().sum();
        let right: usize = (0..3).map(|i| self.counts[i][i]).sum();
        right as f64 / total.max(1) as f64
    }
    /// All judgements.
    pub fn total(&self) -> usize {
        self.counts.iter().flatten().sum()
    }
}

/// The size judgements a model made in `traces` (the structured chain's, recorded with each
/// decision), each against the catalog's categories of the two objects it names.
pub fn size_confusion<'t>(catalog: &Catalog, traces: impl IntoIterator<Item = &'t Trace>) -> SizeConfusion {
    use crate::policy::llm::structured::Relation;
    let mut c = SizeConfusion::default();
    let index = |r: Relation| Relation::ALL.iter().position(|&x| x == r).unwrap_or(0);
    for t in traces {
        for j in t.steps.iter().flat_map(|s| s.output.sizes.iter()).filter(|j| j.by_model()) {
            let (Some(target), Some(object)) = (catalog.by_name(&j.target), catalog.by_name(&j.object)) else { continue };
            let truth = Relation::of_categories(object.category, target.category);
            c.counts[index(truth)][index(j.relation)] += 1;
        }
    }
    c
}

/// The median over decisions of the model time behind each (its calls' time summed).
pub fn median_decision_ms<'t>(traces: impl IntoIterator<Item = &'t Trace>) -> f64 {
    median(
        traces
            .into_iter()
            .flat_map(|t| t.steps.iter())
            .filter(|s| !s.output.calls.is_empty())
            .map(|s| s.output.calls.iter().map(|c| c.ms()).sum())
            .collect(),
    )
}

/// The upper median of `v` (0 for none): the value a merge of shards recomputes the same way.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Decisions whose reasoning was checked against their action, and how many it supported.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Consistency {
    /// Decisions checked.
    pub decisions: usize,
    /// Of those, decisions whose reasoning supported their action.
    pub consistent: usize,
}

impl Consistency {
    /// Share of decisions whose reasoning supported their action.
    pub fn rate(&self) -> f64 {
        self.consistent as f64 / self.decisions.max(1) as f64
    }
}

/// Checks every model-written decision of `traces` with [`roep_prompt::check_reasoning`]
/// (fallback decisions, which the model did not write, are not counted).
///
/// [`roep_prompt::check_reasoning`]: crate::policy::llm::roep_prompt::check_reasoning
pub fn reasoning_consistency<'t>(catalog: &Catalog, traces: impl IntoIterator<Item = &'t Trace>) -> Consistency {
    use crate::policy::llm::roep_prompt::check_reasoning;
    let mut c = Consistency::default();
    for t in traces {
        let Some(target) = t.question.target(catalog) else { continue };
        let observations: Vec<_> = t.steps.iter().map(|s| s.observation.clone()).collect();
        for (k, s) in t.steps.iter().enumerate() {
            if s.output.calls.is_empty() || s.output.reasoning.starts_with("Fallback") {
                continue;
            }
            let reasoning = s.output.reasoning.split("\nAction:").next().unwrap_or("");
            let view = crate::policy::EpisodeView {
                question: &t.question,
                observations: &observations[..=k],
                moves: k,
                moves_left: MAX_MOVES - k,
            };
            c.decisions += 1;
            if check_reasoning(reasoning, s.output.decision, &view, target, catalog).is_ok() {
                c.consistent += 1;
            }
        }
    }
    c
}

/// What an evaluation tells its caller as it goes.
pub trait Observer: Sync {
    /// A new set of episodes starts (`set`: a level's name or `scenarios`).
    fn set(&self, _policy: &str, _set: &str) {}
    /// One episode finished: called on its worker thread as soon as it ends, so that a record
    /// written here survives an interruption of the rest of the level.
    fn episode(&self, _record: &EpisodeRecord) -> std::io::Result<()> {
        Ok(())
    }
    /// `n` episodes were taken from an earlier run instead of being run.
    fn reused(&self, _n: u64) {}
    /// A level finished (or stopped): its records, in episode order.
    fn level(&mut self, _records: &[EpisodeRecord]) -> std::io::Result<()> {
        Ok(())
    }
    /// A scenario finished.
    fn scenario(&mut self, _result: &ScenarioResult) -> std::io::Result<()> {
        Ok(())
    }
    /// How far ahead of the oldest unfinished episode a level may run ([`LevelControl::ahead`]):
    /// `Some` for an observer that writes episodes in index order with bounded memory.
    fn ahead(&self) -> Option<usize> {
        None
    }
}

/// One line of a traces file: a generated episode or a scenario's result.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum TraceLine {
    /// A generated episode.
    Episode(EpisodeRecord),
    /// A hand-written scenario.
    Scenario(ScenarioResult),
}

/// What an earlier, interrupted run of a plan finished, read back from its traces file: the
/// resumed run reuses these instead of running them again, so it ends with the table an
/// uninterrupted run gives.
#[derive(Debug, Default)]
pub struct Finished {
    episodes: HashMap<(String, Level), HashMap<u64, EpisodeRecord>>,
    scenarios: HashMap<(String, String), ScenarioResult>,
}

/// The longest traces line read back (an LLM episode with every reply is a few tens of KB).
pub const MAX_TRACE_LINE: usize = 16 << 20;

impl Finished {
    /// Reads a traces file written by `roep eval --traces`. A last line cut mid-record (the
    /// process died while writing it) is dropped; the length up to the last whole record is
    /// returned so the caller can append after it. Any other unreadable line is an error naming
    /// it.
    pub fn read(path: &std::path::Path) -> Result<(Finished, u64), EvalError> {
        use std::io::BufRead;
        let file = std::fs::File::open(path).map_err(|e| EvalError::Resume(format!("{}: {e}", path.display())))?;
        let mut reader = std::io::BufReader::new(file);
        let mut finished = Finished::default();
        let (mut valid, mut line_no, mut buf) = (0u64, 0usize, Vec::new());
        loop {
            buf.clear();
            let n = std::io::Read::take(&mut reader, MAX_TRACE_LINE as u64 + 1)
                .read_until(b'\n', &mut buf)
                .map_err(|e| EvalError::Resume(format!("{}: {e}", path.display())))?;
            if n == 0 {
                break;
            }
            line_no += 1;
            let whole = buf.ends_with(b"\n");
            if n > MAX_TRACE_LINE {
                return Err(EvalError::Resume(format!("{} line {line_no}: longer than {MAX_TRACE_LINE} bytes", path.display())));
            }
            if !whole {
                // A cut last line: the record being written when the run died. It is run again.
                break;
            }
            let line = serde_json::from_slice::<TraceLine>(&buf)
                .map_err(|e| EvalError::Resume(format!("{} line {line_no}: not a trace record ({e})", path.display())))?;
            finished.add(line);
            valid += n as u64;
        }
        Ok((finished, valid))
    }

    fn add(&mut self, line: TraceLine) {
        match line {
            TraceLine::Episode(r) => {
                self.episodes.entry((r.trace.policy.clone(), r.level)).or_default().insert(r.index, r);
            }
            TraceLine::Scenario(r) => {
                self.scenarios.insert((r.trace.policy.clone(), r.file.clone()), r);
            }
        }
    }

    /// Records read (episodes and scenarios).
    pub fn len(&self) -> usize {
        self.episodes.values().map(|m| m.len()).sum::<usize>() + self.scenarios.len()
    }

    /// Whether no record was read.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `policy`'s finished episodes of `level` within `0..episodes`, each checked against the
    /// episode this plan would generate (same query, truth and seed): a traces file from another
    /// seed or world is refused, not mixed in.
    fn level(&self, policy: &str, level: Level, generator: &Generator, plan: &Plan) -> Result<HashMap<u64, EpisodeRecord>, EvalError> {
        let Some(done) = self.episodes.get(&(policy.to_string(), level)) else { return Ok(HashMap::new()) };
        let mut out = HashMap::new();
        for (&index, r) in done.iter().filter(|(&i, _)| i < plan.episodes && plan.shard.holds(i)) {
            let sample = generator.sample(plan.seed, level, index);
            let query = &generator.catalog().get(sample.query).name;
            if *query != r.query
                || question_and_truth(generator.catalog(), &sample).1 != r.truth
                || r.trace.seed != episode_seed(plan.seed, index)
            {
                return Err(EvalError::Resume(format!(
                    "{policy} {} episode {index} in the traces was run with another seed or world (asked about {}, this run asks about {query}); resume with the same flags",
                    level.name(),
                    r.query
                )));
            }
            out.insert(index, r.clone());
        }
        Ok(out)
    }
}

/// Runs `plan` in order. The generated levels hold at most two objects (the task says so, and
/// the rule and LLM policies use it); scenarios hold any number. A failure ends the run, but
/// what finished before it is returned with the error, so a long evaluation loses at most the
/// set it was in. Once `stop` is set, the episodes in flight finish, the rest are skipped, and
/// the outcome is [`EvalError::Interrupted`] with the partial reports. Episodes in `finished`
/// are reused.
pub fn evaluate<'c>(
    plan: &Plan,
    ctx: &BuildContext<'c>,
    generator: &Generator,
    robot: &RobotFactory<'c>,
    observer: &mut dyn Observer,
    stop: &AtomicBool,
    finished: &Finished,
) -> (Vec<PolicyReport>, Result<(), EvalError>) {
    let mut reports = Vec::new();
    let mut done = 0u64;
    let outcome = (|| -> Result<(), EvalError> {
        for spec in &plan.policies {
            let name = spec.name();
            let within =
                |set: &str, e: EvalError| EvalError::In { policy: spec.kind_name().to_string(), set: set.into(), source: Box::new(e) };
            reports.push(PolicyReport {
                name: name.clone(),
                spec: spec.clone(),
                levels: Vec::new(),
                scenarios: Vec::new(),
                llm: Vec::new(),
                reasoning: Vec::new(),
                decision_ms: Vec::new(),
                sizes: Vec::new(),
                episodes: Vec::new(),
            });
            let report = reports.last_mut().expect("just pushed");
            let is_llm = matches!(spec, PolicySpec::Llm { .. });
            let checkable = matches!(spec, PolicySpec::Llm { config, .. } if config.chain == crate::policy::llm::Chain::Paper && config.prompt == crate::policy::llm::PromptStyle::Roep);
            if !plan.levels.is_empty() {
                // One maker per table capacity the levels state (two for the thesis's, six for clutter).
                let mut makers: Vec<(usize, PolicyMaker)> = Vec::new();
                for &level in &plan.levels {
                    let cap = level.max_objects();
                    if !makers.iter().any(|(c, _)| *c == cap) {
                        makers.push((cap, spec.clone().with_max_objects(Some(cap)).prepare(ctx)?));
                    }
                    let maker = &makers.iter().find(|(c, _)| *c == cap).expect("just made").1;
                    if stop.load(Ordering::Relaxed) {
                        return Err(EvalError::Interrupted { done, planned: plan.total() });
                    }
                    observer.set(&name, level.name());
                    let reuse = finished.level(&name, level, generator, plan)?;
                    observer.reused(reuse.len() as u64);
                    let before = ctx.stats.snapshot();
                    let obs: &dyn Observer = &*observer;
                    let on_record = |r: &EpisodeRecord| obs.episode(r);
                    let control = LevelControl { stop, done: &reuse, on_record: &on_record, shard: plan.shard, ahead: obs.ahead() };
                    let records = run_level_with(generator, level, plan.episodes, plan.seed, &factory(maker), robot, &control)
                        .map_err(|e| within(level.name(), e))?;
                    done += records.len() as u64;
                    observer.level(&records).map_err(EvalError::Records)?;
                    report.levels.push(LevelResult::from_records(level, &records));
                    report.episodes.extend(records.iter().map(EpisodeSummary::of));
                    if is_llm {
                        report.llm.push((level.name().to_string(), ctx.stats.snapshot() - before));
                        report.decision_ms.push((level.name().to_string(), median_decision_ms(records.iter().map(|r| &r.trace))));
                        let sizes = size_confusion(generator.catalog(), records.iter().map(|r| &r.trace));
                        if sizes.total() > 0 {
                            report.sizes.push((level.name().to_string(), sizes));
                        }
                    }
                    if checkable {
                        report
                            .reasoning
                            .push((level.name().to_string(), reasoning_consistency(generator.catalog(), records.iter().map(|r| &r.trace))));
                    }
                    if (records.len() as u64) < plan.level_episodes() {
                        return Err(EvalError::Interrupted { done, planned: plan.total() });
                    }
                }
            }
            if !plan.scenarios.is_empty() {
                let maker = spec.clone().with_max_objects(None).prepare(ctx)?;
                let before = ctx.stats.snapshot();
                for s in plan.scenarios.iter().enumerate().filter(|(j, _)| plan.shard.holds(*j as u64)).map(|(_, s)| s) {
                    if stop.load(Ordering::Relaxed) {
                        return Err(EvalError::Interrupted { done, planned: plan.total() });
                    }
                    observer.set(&name, "scenarios");
                    let r = match finished.scenarios.get(&(name.clone(), s.file.clone())) {
                        Some(r) => {
                            observer.reused(1);
                            r.clone()
                        }
                        None => {
                            let mut pol = maker.build()?;
                            let mut r = run_scenario(generator.catalog(), s, pol.as_mut(), robot, plan.seed)
                                .map_err(|e| within(&format!("scenario {}", s.file), e.into()))?;
                            observer.scenario(&r).map_err(EvalError::Records)?;
                            r.trace.drop_recorded_data();
                            r
                        }
                    };
                    done += 1;
                    report.scenarios.push(r);
                }
                if is_llm {
                    report.llm.push(("scenarios".to_string(), ctx.stats.snapshot() - before));
                }
            }
        }
        Ok(())
    })();
    (reports, outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_brackets_the_rate() {
        let [lo, hi] = wilson(90, 100);
        assert!(lo < 0.9 && hi > 0.9 && lo > 0.8 && hi < 0.96, "{lo} {hi}");
        assert_eq!(wilson(0, 0), [0.0, 1.0]);
        let [lo, hi] = wilson(100, 100);
        assert!(hi == 1.0 && lo > 0.95);
    }

    /// Workers that take positions from one counter, one of them slow: with the gate, what
    /// waits to be written in order (finished, after the oldest unfinished) never reaches
    /// `ahead`; without it the slow position is overtaken by more than that.
    fn most_waiting(ahead: Option<usize>) -> usize {
        let (n, workers) = (40, 3);
        let gate = Gate::new(ahead, n);
        let next = AtomicUsize::new(0);
        // Finished positions not yet contiguous from 0, and the most there ever were.
        let waiting = Mutex::new((std::collections::BTreeSet::new(), 0usize, 0usize));
        std::thread::scope(|s| {
            for _ in 0..workers {
                s.spawn(|| loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= n {
                        return;
                    }
                    gate.enter(k);
                    std::thread::sleep(std::time::Duration::from_millis(if k == 3 { 150 } else { 1 }));
                    {
                        let mut guard = waiting.lock().unwrap();
                        let (set, first, most) = &mut *guard;
                        set.insert(k);
                        while set.remove(first) {
                            *first += 1;
                        }
                        *most = (*most).max(set.len());
                    }
                    gate.leave(k);
                });
            }
        });
        let w = waiting.into_inner().unwrap();
        assert_eq!(w.1, n, "every position finished");
        w.2
    }

    #[test]
    fn the_gate_keeps_every_episode_within_the_window_of_the_oldest_unfinished() {
        for ahead in [1, 2, 4] {
            assert!(most_waiting(Some(ahead)) < ahead, "ahead {ahead}");
        }
        assert!(most_waiting(None) > 4, "the slow position is overtaken without a gate");
    }

    #[test]
    fn an_opened_gate_lets_waiting_workers_go() {
        let gate = Gate::new(Some(1), 3);
        std::thread::scope(|s| {
            // Position 1 waits for 0, which never finishes (its worker failed) until the gate opens.
            let waiter = s.spawn(|| gate.enter(1));
            std::thread::sleep(std::time::Duration::from_millis(20));
            assert!(!waiter.is_finished());
            gate.open();
            waiter.join().unwrap();
        });
    }
}
