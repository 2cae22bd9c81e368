//! Policies: given the question and the episode so far, rotate or stop and answer.
//!
//! A policy receives an [`EpisodeView`]: the question and its own observations. It is never
//! handed the scene or the truth; those stay inside the robot and the evaluator, so a policy
//! cannot peek even by accident.

mod exhaustive;
mod ideal;
mod passive;
mod random;

pub use exhaustive::Exhaustive;
pub use ideal::Ideal;
pub use passive::Passive;
pub use random::RandomPolicy;

use roep_sim::world::Direction;
use roep_sim::{Catalog, ObjectSpec};
use serde::Serialize;

use crate::robot::Observation;

/// The user's question.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Question {
    pub text: String,
}

impl Question {
    pub fn new(text: impl Into<String>) -> Self {
        Question { text: text.into() }
    }
    /// The canonical question about a catalog object.
    pub fn about(spec: &ObjectSpec) -> Self {
        Question::new(format!("Is there {} on the table?", spec.phrase))
    }
    /// The catalog object the question asks about, if it names one.
    pub fn target<'c>(&self, catalog: &'c Catalog) -> Option<&'c ObjectSpec> {
        catalog.find_in_text(&self.text)
    }
}

/// What a policy may look at when it decides.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeView<'a> {
    pub question: &'a Question,
    /// Observations so far, oldest first; the last is the current view.
    pub observations: &'a [Observation],
    /// Moves made so far.
    pub moves: usize,
    /// Moves still allowed; at 0 the runner only accepts an answer.
    pub moves_left: usize,
}

impl EpisodeView<'_> {
    pub fn current(&self) -> &Observation {
        self.observations.last().expect("an episode starts with an observation")
    }
    /// Whether any observation so far detected `label`.
    pub fn seen(&self, label: &str) -> bool {
        self.observations.iter().any(|o| o.detections.iter().any(|d| d.label == label))
    }
}

/// A decision: circle the table, or stop and answer. An answer is part of stopping, so a
/// stop without an answer cannot be expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    Rotate(Direction),
    Answer(bool),
}

impl Decision {
    pub fn action_name(&self) -> &'static str {
        match self {
            Decision::Rotate(d) => d.action_name(),
            Decision::Answer(_) => "stop_and_predict",
        }
    }
}

/// A decision with the reasoning behind it, for traces and text-to-speech.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyOutput {
    pub decision: Decision,
    pub reasoning: String,
}

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("the question names no object I know: \"{0}\"")]
    UnknownTarget(String),
    #[error("{0}")]
    Backend(String),
}

/// A decision maker. `reset` starts a new episode with its own seed, so stochastic policies
/// are reproducible per episode.
pub trait Policy {
    fn name(&self) -> &str;
    fn reset(&mut self, _seed: u64) {}
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError>;
}

/// The answer rule of the rule baselines: yes iff the target has been seen.
pub(crate) fn answer_from_sightings(view: &EpisodeView, target: &ObjectSpec) -> PolicyOutput {
    let seen = view.seen(&target.name);
    let reasoning = if seen {
        format!("I have seen {}, so the answer is yes.", target.phrase)
    } else {
        format!("I have not seen {}, so the answer is no.", target.phrase)
    };
    PolicyOutput { decision: Decision::Answer(seen), reasoning }
}

pub(crate) fn target_of<'c>(catalog: &'c Catalog, view: &EpisodeView) -> Result<&'c ObjectSpec, PolicyError> {
    view.question.target(catalog).ok_or_else(|| PolicyError::UnknownTarget(view.question.text.clone()))
}

/// The names `roep eval --policy` accepts for rule baselines.
pub const BASELINES: [&str; 4] = ["passive", "random", "exhaustive", "ideal"];

/// A rule baseline by name.
pub fn baseline<'c>(name: &str, catalog: &'c Catalog, max_objects: Option<usize>) -> Option<Box<dyn Policy + Send + 'c>> {
    Some(match name {
        "passive" => Box::new(Passive::new(catalog)),
        "random" => Box::new(RandomPolicy::new(catalog)),
        "exhaustive" => Box::new(Exhaustive::new(catalog)),
        "ideal" => Box::new(Ideal::new(catalog, max_objects)),
        _ => return None,
    })
}
