//! The episode runner: observe, decide, act, until the policy answers or the moves run out.

use serde::{Deserialize, Serialize};

use crate::policy::{sightings_answer, Answer, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec, Question};
use crate::robot::{MoveReport, Observation, Robot, RobotError};
use roep_sim::world::{PoseIndex, MAX_MOVES};
use roep_sim::Catalog;

/// One decision in a trace: what the robot saw, what it decided and why.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Step {
    /// The latest observation when the policy decided (detector features dropped unless the
    /// policy reads them).
    pub observation: Observation,
    /// The decision, its reasoning and the model calls behind it.
    pub output: PolicyOutput,
}

/// Something the runner had to step in for.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Intervention {
    /// The policy asked to move with no moves left; the runner answered from the sightings.
    MoveBudgetExhausted,
    /// The policy answered yes or no to a counting question, or a number to a yes-or-no one;
    /// the runner answered from the sightings instead.
    WrongAnswerKind,
}

/// A finished episode as the robot lived it. Ground truth is added by whoever knows it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Trace {
    /// The policy's name in reports.
    pub policy: String,
    /// How to build the policy again ([`Policy::spec`]): what `roep replay` runs.
    pub spec: PolicySpec,
    /// The episode's seed (stochastic policies draw from it).
    #[serde(default)]
    pub seed: u64,
    /// The question the robot was asked.
    pub question: Question,
    /// Every decision in order; the last one is the answer.
    pub steps: Vec<Step>,
    /// The answer given: yes or no (`true`/`false` in the file), or a count.
    pub answer: Answer,
    /// Moves made before answering (at most `MAX_MOVES`).
    pub moves: usize,
    /// The pose the robot believed it was at when it answered.
    pub final_pose: PoseIndex,
    /// Where the runner stepped in (empty for a policy that kept to the rules).
    pub interventions: Vec<Intervention>,
    /// The robot's report of each move, in order: what recordings draw the drive from. Not
    /// in trace files.
    #[serde(skip)]
    pub move_reports: Vec<MoveReport>,
}

impl Trace {
    /// Drops the bulky data kept for recordings (camera frames, each move's ticks and scans),
    /// so that a run holding many traces does not hold their pixels.
    pub fn drop_recorded_data(&mut self) {
        for s in &mut self.steps {
            s.observation.frame = None;
        }
        self.move_reports.clear();
    }
}

/// Why an episode could not be finished.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The robot failed to observe or to move.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The policy failed to decide.
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// Runs one episode. The policy sees only the question and the robot's observations.
pub fn run_episode(
    robot: &mut dyn Robot,
    policy: &mut dyn Policy,
    question: &Question,
    catalog: &Catalog,
    seed: u64,
) -> Result<Trace, EpisodeError> {
    policy.reset(seed);
    let spec = policy.spec();
    // Detector features are large; only the RL agent reads them, so only its traces keep them.
    let keep_features = matches!(spec, PolicySpec::Rl { .. });
    let mut observations = vec![robot.observe()?];
    let mut steps = Vec::new();
    let mut interventions = Vec::new();
    let mut move_reports = Vec::new();
    let mut moves = 0;
    loop {
        let view = EpisodeView { question, observations: &observations, moves, moves_left: MAX_MOVES - moves };
        let mut output = policy.decide(&view)?;
        let ask = question.asks();
        let stepped_in = match output.decision {
            // The six-move limit is the runner's to enforce, not the policy's to respect.
            Decision::Rotate(_) if view.moves_left == 0 => Some((Intervention::MoveBudgetExhausted, "No moves left")),
            Decision::Answer(a) if a.ask() != ask => Some((Intervention::WrongAnswerKind, "That answer does not fit the question")),
            _ => None,
        };
        if let Some((why, words)) = stepped_in {
            interventions.push(why);
            output = PolicyOutput {
                decision: Decision::Answer(sightings_answer(&view, catalog)),
                reasoning: format!("{} ({words}: answering from what I saw.)", output.reasoning),
                calls: std::mem::take(&mut output.calls),
                sizes: std::mem::take(&mut output.sizes),
            };
        }
        let decision = output.decision;
        let mut observation = observations.last().cloned().expect("at least one observation");
        if !keep_features {
            observation.features = None;
        }
        steps.push(Step { observation, output });
        match decision {
            Decision::Answer(answer) => {
                let final_pose = observations.last().map(|o| o.pose).unwrap_or(PoseIndex::START);
                return Ok(Trace {
                    policy: policy.name().to_string(),
                    spec,
                    seed,
                    question: question.clone(),
                    steps,
                    answer,
                    moves,
                    final_pose,
                    interventions,
                    move_reports,
                });
            }
            Decision::Rotate(d) => {
                move_reports.push(robot.execute(d)?);
                moves += 1;
                observations.push(robot.observe()?);
            }
        }
    }
}
