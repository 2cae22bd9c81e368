//! Evaluation: many seeded episodes per level on all cores, scored against the ground truth,
//! and hand-written scenarios.

use rayon::prelude::*;
use serde::Serialize;

use roep_sim::generator::{mix, Generator, Level, SceneType};
use roep_sim::scene::Scenario;
use roep_sim::world::MAX_MOVES;
use roep_sim::Catalog;
use roep_vision::RayCastPerception;

use crate::episode::{run_episode, EpisodeError, Trace};
use crate::policy::{Policy, Question};
use crate::perception::Sensing;
use crate::robot::{Broken, Robot};
use crate::sim_robot::SimRobot;

/// Builds a fresh policy for a worker thread.
pub type PolicyFactory<'a> = dyn Fn() -> Box<dyn Policy + Send + 'a> + Sync + 'a;
/// Builds the robot for one scene.
pub type RobotFactory<'a> = dyn Fn(roep_sim::Scene) -> Box<dyn Robot + 'a> + Sync + 'a;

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

/// Runs episodes `0..n` of a level in parallel. `tick` is called once per finished episode.
pub fn run_level<'a>(
    generator: &Generator,
    level: Level,
    n: u64,
    seed: u64,
    policy: &PolicyFactory<'a>,
    robot: &RobotFactory<'a>,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EpisodeError> {
    let catalog = generator.catalog();
    (0..n)
        .into_par_iter()
        .map_init(policy, |pol, index| {
            let sample = generator.sample(seed, level, index);
            let question = Question::about(catalog.get(sample.query));
            let mut bot = robot(sample.scene);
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

/// The default robot for evaluation: teleporting simulator with ray-cast perception.
pub fn teleport_robot<'c>(catalog: &'c Catalog, perception: RayCastPerception) -> impl Fn(roep_sim::Scene) -> Box<dyn Robot + 'c> + Sync {
    move |scene| Box::new(SimRobot::new(catalog, scene, perception)) as Box<dyn Robot + 'c>
}

/// A teleporting simulator with any perception (ray casts or rendered masks).
pub fn sensing_robot<'c>(catalog: &'c Catalog, sensing: Sensing<'c>) -> impl Fn(roep_sim::Scene) -> Box<dyn Robot + 'c> + Sync + 'c {
    move |scene| match SimRobot::with_sensing(catalog, scene, sensing) {
        Ok(r) => Box::new(r) as Box<dyn Robot + 'c>,
        Err(e) => Box::new(Broken(e.to_string())),
    }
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
    let mut bot = robot(scenario.scene.clone());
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
