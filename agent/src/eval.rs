//! Evaluation: many seeded episodes per level on all cores, scored against the ground truth,
//! and hand-written scenarios; [`evaluate`] runs a whole plan of policies and sets.

use rayon::prelude::*;
use serde::Serialize;

use roep_sim::generator::{mix, Generator, Level, SceneType};
use roep_sim::scene::Scenario;
use roep_sim::world::MAX_MOVES;
use roep_sim::{Catalog, Scene};

use crate::episode::{run_episode, EpisodeError, Trace};
use crate::perception::Perception;
use crate::policy::llm::LlmStatsSnapshot;
use crate::policy::{BuildContext, Policy, PolicyMaker, PolicySpec, Question, SpecError};
use crate::robot::{Robot, RobotError};
use crate::sim_robot::SimRobot;

/// Builds a fresh policy for a worker thread (the factory may borrow for `'f`, its policies
/// for `'a`).
pub type PolicyFactory<'f, 'a> = dyn Fn() -> Result<Box<dyn Policy + Send + 'a>, SpecError> + Sync + 'f;
/// Builds the robot for one scene.
pub type RobotFactory<'a> = dyn Fn(Scene) -> Result<Box<dyn Robot + 'a>, RobotError> + Sync + 'a;

/// One scored episode.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRecord {
    pub level: Level,
    pub index: u64,
    pub scene_type: SceneType,
    pub query: String,
    pub truth: bool,
    pub correct: bool,
    pub trace: Trace,
}

/// Accuracy and moves on one level.
#[derive(Debug, Clone, Serialize)]
pub struct LevelResult {
    pub level: Level,
    pub episodes: usize,
    pub correct: usize,
    pub accuracy: f64,
    /// Wilson 95% interval of the accuracy.
    pub ci95: [f64; 2],
    pub mean_moves: f64,
    /// Episodes where the runner had to stop an over-long policy.
    pub interventions: usize,
}

impl LevelResult {
    pub fn from_records(level: Level, records: &[EpisodeRecord]) -> Self {
        let n = records.len();
        let correct = records.iter().filter(|r| r.correct).count();
        let moves: usize = records.iter().map(|r| r.trace.moves).sum();
        let interventions = records.iter().filter(|r| !r.trace.interventions.is_empty()).count();
        LevelResult {
            level,
            episodes: n,
            correct,
            accuracy: if n == 0 { 0.0 } else { correct as f64 / n as f64 },
            ci95: wilson(correct, n),
            mean_moves: if n == 0 { 0.0 } else { moves as f64 / n as f64 },
            interventions,
        }
    }
}

/// Wilson score interval at 95%.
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
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    #[error("policy {policy} on {set}")]
    In {
        policy: String,
        set: String,
        #[source]
        source: Box<EvalError>,
    },
    #[error("writing the records")]
    Records(#[source] std::io::Error),
    #[error("building the policy on a worker thread: {0}")]
    Worker(String),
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
    let catalog = generator.catalog();
    // Built once here first, so that a policy that cannot be built is reported as such.
    drop(policy()?);
    (0..n)
        .into_par_iter()
        .map_init(policy, |pol, index| {
            let pol = pol.as_mut().map_err(|e| EvalError::Worker(e.to_string()))?;
            let sample = generator.sample(seed, level, index);
            let question = Question::about(catalog.get(sample.query));
            let mut bot = robot(sample.scene).map_err(EpisodeError::from)?;
            let trace = run_episode(bot.as_mut(), pol.as_mut(), &question, catalog, mix(seed ^ 0x5eed, index))?;
            tick();
            Ok(EpisodeRecord {
                level,
                index,
                scene_type: sample.scene_type,
                query: catalog.get(sample.query).name.clone(),
                truth: sample.truth,
                correct: trace.answer == sample.truth,
                trace,
            })
        })
        .collect()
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
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioResult {
    pub file: String,
    pub title: String,
    pub question: String,
    pub truth: bool,
    pub answer: bool,
    pub correct: bool,
    pub moves: usize,
    pub trace: Trace,
}

pub fn run_scenario<'a>(
    catalog: &Catalog,
    scenario: &Scenario,
    policy: &mut dyn Policy,
    robot: &RobotFactory<'a>,
    seed: u64,
) -> Result<ScenarioResult, EpisodeError> {
    let mut bot = robot(scenario.scene.clone())?;
    let question = Question::new(scenario.question.clone());
    let trace = run_episode(bot.as_mut(), policy, &question, catalog, seed)?;
    debug_assert!(trace.moves <= MAX_MOVES);
    Ok(ScenarioResult {
        file: scenario.file.clone(),
        title: scenario.title.clone(),
        question: scenario.question.clone(),
        truth: scenario.truth,
        answer: trace.answer,
        correct: trace.answer == scenario.truth,
        moves: trace.moves,
        trace,
    })
}

/// What to evaluate: every policy on every level (episodes `0..episodes` from `seed`) and every
/// scenario.
pub struct Plan {
    pub policies: Vec<PolicySpec>,
    pub levels: Vec<Level>,
    pub episodes: u64,
    pub seed: u64,
    pub scenarios: Vec<Scenario>,
}

impl Plan {
    /// Episodes in the whole plan, for a progress bar.
    pub fn total(&self) -> u64 {
        (self.episodes * self.levels.len() as u64 + self.scenarios.len() as u64) * self.policies.len() as u64
    }
}

/// One policy's results.
#[derive(Debug, Clone)]
pub struct PolicyReport {
    pub name: String,
    pub spec: PolicySpec,
    pub levels: Vec<LevelResult>,
    pub scenarios: Vec<ScenarioResult>,
    /// LLM counters per level (and `scenarios`), for LLM policies.
    pub llm: Vec<(String, LlmStatsSnapshot)>,
}

/// What an evaluation tells its caller as it goes.
pub trait Observer: Sync {
    /// A new set of episodes starts (`set`: a level's name or `scenarios`).
    fn set(&self, _policy: &str, _set: &str) {}
    /// One episode finished.
    fn episode(&self) {}
    /// A level finished: its records, in episode order.
    fn level(&mut self, _records: &[EpisodeRecord]) -> std::io::Result<()> {
        Ok(())
    }
    /// A scenario finished.
    fn scenario(&mut self, _result: &ScenarioResult) -> std::io::Result<()> {
        Ok(())
    }
}

/// Runs `plan` in order. The generated levels hold at most two objects (the task says so, and
/// the rule and LLM policies use it); scenarios hold any number. A failure ends the run, but
/// what finished before it is returned with the error, so a long evaluation loses at most the
/// set it was in.
pub fn evaluate<'c>(
    plan: &Plan,
    ctx: &BuildContext<'c>,
    generator: &Generator,
    robot: &RobotFactory<'c>,
    observer: &mut dyn Observer,
) -> (Vec<PolicyReport>, Result<(), EvalError>) {
    let mut reports = Vec::new();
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
            });
            let report = reports.last_mut().expect("just pushed");
            let is_llm = matches!(spec, PolicySpec::Llm { .. });
            if !plan.levels.is_empty() {
                let maker = spec.clone().with_max_objects(Some(2)).prepare(ctx)?;
                for &level in &plan.levels {
                    observer.set(&name, level.name());
                    let before = ctx.stats.snapshot();
                    let tick = || observer.episode();
                    let records = run_level(generator, level, plan.episodes, plan.seed, &factory(&maker), robot, &tick)
                        .map_err(|e| within(level.name(), e))?;
                    observer.level(&records).map_err(EvalError::Records)?;
                    report.levels.push(LevelResult::from_records(level, &records));
                    if is_llm {
                        report.llm.push((level.name().to_string(), ctx.stats.snapshot() - before));
                    }
                }
            }
            if !plan.scenarios.is_empty() {
                let maker = spec.clone().with_max_objects(None).prepare(ctx)?;
                let before = ctx.stats.snapshot();
                for s in &plan.scenarios {
                    observer.set(&name, "scenarios");
                    let mut pol = maker.build()?;
                    let r = run_scenario(generator.catalog(), s, pol.as_mut(), robot, plan.seed)
                        .map_err(|e| within(&format!("scenario {}", s.file), e.into()))?;
                    observer.episode();
                    observer.scenario(&r).map_err(EvalError::Records)?;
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
}
