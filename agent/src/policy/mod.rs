//! Policies: given the question and the episode so far, rotate or stop and answer.
//!
//! A policy receives an [`EpisodeView`]: the question and its own observations. It is never
//! handed the scene or the truth; those stay inside the robot and the evaluator, so a policy
//! cannot peek even by accident.

mod exhaustive;
mod ideal;
pub mod llm;
mod passive;
mod random;
pub mod rules;
pub mod spec;
pub mod table52;

pub use exhaustive::Exhaustive;
pub use ideal::Ideal;
pub use passive::Passive;
pub use random::RandomPolicy;
pub use rules::{Rule, RuleOptions, Rules};
pub use spec::{BuildContext, PolicyMaker, PolicySpec, SpecError};

use roep_sim::world::Direction;
use roep_sim::{Catalog, ObjectSpec};
use serde::{Deserialize, Serialize};

use crate::robot::Observation;

/// The user's question.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Question {
    /// The question as the user put it.
    pub text: String,
}

impl Question {
    /// A question with this text.
    pub fn new(text: impl Into<String>) -> Self {
        Question { text: text.into() }
    }
    /// The canonical question about a catalog object.
    pub fn about(spec: &ObjectSpec) -> Self {
        Question::new(format!("Is there {} on the table?", spec.phrase))
    }
    /// The canonical counting question about a catalog object.
    pub fn how_many(spec: &ObjectSpec) -> Self {
        Question::new(format!("How many {} are on the table?", spec.plural))
    }
    /// The catalog object the question asks about, if it names one.
    pub fn target<'c>(&self, catalog: &'c Catalog) -> Option<&'c ObjectSpec> {
        catalog.find_in_text(&self.text)
    }

    /// What the question asks for: a count ("How many mugs are there?", "Count the coins",
    /// "the number of keys") or, for anything else, whether the object is there.
    pub fn asks(&self) -> Ask {
        let t = self.words();
        let count = [" how many ", " number of "].iter().any(|w| t.contains(w)) || t.starts_with(" count ");
        if count {
            Ask::Count
        } else {
            Ask::Exists
        }
    }

    /// The object of a question the robot can answer: whether an object is on the table, or
    /// how many of it are. Anything else (colours, places, an object it does not know) gets
    /// the reason, so a user is told what it can do instead of hearing a guess.
    pub fn answerable<'c>(&self, catalog: &'c Catalog) -> Result<&'c ObjectSpec, Unanswerable> {
        let t = self.words();
        const OTHER: [&str; 9] = [" what ", " which ", " how ", " where ", " why ", " who ", " when ", " colour ", " color "];
        const EXISTS: [&str; 8] = [" is there ", " are there ", " is a ", " is an ", " see ", " find ", " any ", " have "];
        let counts = self.asks() == Ask::Count && ![" colour ", " color ", " where "].iter().any(|w| t.contains(w));
        if !counts && (OTHER.iter().any(|w| t.contains(w)) || !EXISTS.iter().any(|w| t.contains(w))) {
            return Err(Unanswerable::NotExistence);
        }
        self.target(catalog).ok_or_else(|| Unanswerable::UnknownObject(catalog.objects().iter().map(|o| o.noun().to_string()).collect()))
    }

    /// The text lower-cased, punctuation as spaces, padded with a space each side.
    fn words(&self) -> String {
        let t = self.text.to_lowercase().replace(|c: char| !c.is_alphanumeric() && c != '\'', " ");
        format!(" {} ", t.split_whitespace().collect::<Vec<_>>().join(" "))
    }
}

/// What a question asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ask {
    /// Whether the object is on the table: yes or no.
    Exists,
    /// How many of the object are on the table: a number.
    Count,
}

/// An answer: yes or no to an existence question, a number to a counting one. In traces a
/// bare `true`/`false` or number, so traces written before counting existed still load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Answer {
    /// `true` is yes, the object is on the table.
    Exists(bool),
    /// How many of the object are on the table.
    Count(u8),
}

impl Answer {
    /// Yes.
    pub const YES: Answer = Answer::Exists(true);
    /// No.
    pub const NO: Answer = Answer::Exists(false);

    /// The answer a question of kind `ask` gets when the robot saw `seen` instances.
    pub fn from_sightings(ask: Ask, seen: usize) -> Self {
        match ask {
            Ask::Exists => Answer::Exists(seen > 0),
            Ask::Count => Answer::Count(seen.min(u8::MAX as usize) as u8),
        }
    }
    /// What kind of question this answers.
    pub fn ask(self) -> Ask {
        match self {
            Answer::Exists(_) => Ask::Exists,
            Answer::Count(_) => Ask::Count,
        }
    }
    /// Whether the answer says the object is on the table (a count above zero).
    pub fn says_present(self) -> bool {
        match self {
            Answer::Exists(b) => b,
            Answer::Count(n) => n > 0,
        }
    }
    /// How far a count is from `truth` (`None` unless both are counts).
    pub fn count_error(self, truth: Answer) -> Option<u32> {
        match (self, truth) {
            (Answer::Count(a), Answer::Count(b)) => Some(a.abs_diff(b) as u32),
            _ => None,
        }
    }
}

impl From<bool> for Answer {
    fn from(b: bool) -> Self {
        Answer::Exists(b)
    }
}

impl std::fmt::Display for Answer {
    /// `yes`, `no` or the count.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Answer::Exists(true) => f.write_str("yes"),
            Answer::Exists(false) => f.write_str("no"),
            Answer::Count(n) => write!(f, "{n}"),
        }
    }
}

/// Why a question is not one the robot answers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unanswerable {
    /// Neither whether an object is on the table nor how many (a colour, a place, ...).
    #[error("I can only answer whether an object is on the table or how many of it there are, for example \"Is there a mug on the table?\" or \"How many coins are on the table?\". I cannot tell colours or places.")]
    NotExistence,
    /// About an object the catalog does not know; holds the nouns of the objects it does.
    #[error("I do not know that object. I can look for: {}.", .0.join(", "))]
    UnknownObject(Vec<String>),
}

/// What a policy may look at when it decides.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeView<'a> {
    /// The question being answered.
    pub question: &'a Question,
    /// Observations so far, oldest first; the last is the current view.
    pub observations: &'a [Observation],
    /// Moves made so far.
    pub moves: usize,
    /// Moves still allowed; at 0 the runner only accepts an answer.
    pub moves_left: usize,
}

impl EpisodeView<'_> {
    /// The current view: the last observation (an episode starts with one).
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    /// Move one pose step around the table in this direction.
    Rotate(Direction),
    /// Stop and answer: yes or no, or a count.
    Answer(Answer),
}

impl Decision {
    /// The action's name in the prompts and traces: `rotate_left`, `rotate_right` or
    /// `stop_and_predict`.
    pub fn action_name(&self) -> &'static str {
        match self {
            Decision::Rotate(d) => d.action_name(),
            Decision::Answer(_) => "stop_and_predict",
        }
    }
}

/// A decision with the reasoning behind it, for traces and text-to-speech.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyOutput {
    /// What the policy decided.
    pub decision: Decision,
    /// Why, in words.
    pub reasoning: String,
    /// Every model call behind this decision, prompt and output, for traces and replay.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub calls: Vec<roep_llm::ModelCall>,
    /// Size judgements a model made for this decision (the structured chain), for reports.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sizes: Vec<llm::SizeJudgement>,
}

impl PolicyOutput {
    /// A decision and its reasoning, with no model calls recorded.
    pub fn new(decision: Decision, reasoning: impl Into<String>) -> Self {
        PolicyOutput { decision, reasoning: reasoning.into(), calls: Vec::new(), sizes: Vec::new() }
    }
}

/// Why a policy could not decide.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The question names no catalog object; holds the question.
    #[error("the question names no object I know: \"{0}\"")]
    UnknownTarget(String),
    /// A detection's label is not a catalog object (a size cannot be asked about it); holds
    /// the label.
    #[error("no catalog object is called \"{0}\"")]
    UnknownLabel(String),
    /// A call to the LLM backend failed.
    #[error("the LLM backend failed")]
    Backend(#[source] roep_llm::LlmError),
    /// The policy was built without an LLM backend, and this decision needs the model.
    #[error("this policy has no LLM backend, and this step needs one")]
    NoBackend,
    /// The backend scored a different number of choices than it was given.
    #[error("the backend returned {scores} scores for {choices} choices")]
    ScoreCount {
        /// Scores returned.
        scores: usize,
        /// Choices asked about.
        choices: usize,
    },
    /// The policy answers only yes-or-no questions; holds its name.
    #[error("the {0} policy's checkpoint answers only yes-or-no questions, not \"how many\": give it one trained with `roep train --curriculum count` (the shipped agent/models/rl-count)")]
    CannotCount(&'static str),
    /// The policy's checkpoint was trained to count and answers only "how many"; holds its name.
    #[error("the {0} policy's checkpoint answers only \"how many\" questions, not yes-or-no: give it one trained with a yes/no curriculum (thesis, none or clutter)")]
    OnlyCounts(&'static str),
    /// The RL agent failed to encode an observation or to run its network; holds the message.
    #[error("the RL model failed: {0}")]
    Model(String),
}

/// A decision maker. `reset` starts a new episode with its own seed, so stochastic policies
/// are reproducible per episode.
pub trait Policy {
    /// The name in reports and traces, e.g. `ideal` or `llm-paper`.
    fn name(&self) -> &str;
    /// How to build this policy again (written into traces; `roep replay` builds from it).
    fn spec(&self) -> PolicySpec;
    /// Starts a new episode seeded with `seed`, forgetting the last one; stateless policies
    /// ignore it.
    fn reset(&mut self, _seed: u64) {}
    /// What to do next in the episode `view` shows.
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError>;
    /// [`Policy::decide`], passing the text a model writes to `text` as it is generated. Only
    /// policies that generate text override it.
    fn decide_streaming(&mut self, view: &EpisodeView, text: &mut dyn FnMut(&str)) -> Result<PolicyOutput, PolicyError> {
        let _ = text;
        self.decide(view)
    }
}

/// Watches a policy's decisions as they are made, for callers that show or publish them (the
/// CLI's narration, the ROS 2 agent's reasoning topic).
pub trait DecisionObserver {
    /// Before the policy is asked.
    fn before(&mut self, _view: &EpisodeView) {}
    /// A piece of the reasoning as the model writes it (generating policies only).
    fn text(&mut self, _piece: &str) {}
    /// After it decided.
    fn after(&mut self, view: &EpisodeView, out: &PolicyOutput);
}

/// `inner` with `observer` told about each decision; otherwise the same policy.
pub struct Observed<'a, P: ?Sized, O> {
    /// The policy that decides.
    pub inner: &'a mut P,
    /// Told about each decision, and the reasoning as it is written.
    pub observer: O,
}

impl<P: Policy + ?Sized, O: DecisionObserver> Policy for Observed<'_, P, O> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn spec(&self) -> PolicySpec {
        self.inner.spec()
    }
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed)
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        self.observer.before(view);
        let observer = &mut self.observer;
        let out = self.inner.decide_streaming(view, &mut |piece| observer.text(piece))?;
        self.observer.after(view, &out);
        Ok(out)
    }
}

/// The answer rule of the rule baselines: yes iff the target has been seen; for a count, the
/// instances located so far ([`crate::tally`]).
pub(crate) fn answer_from_sightings(view: &EpisodeView, target: &ObjectSpec) -> PolicyOutput {
    if view.question.asks() == Ask::Count {
        let n = crate::tally::count(view.observations, &target.name);
        let what = if n == 1 { target.noun() } else { target.plural.as_str() };
        return PolicyOutput::new(Decision::Answer(Answer::Count(n as u8)), format!("I have seen {n} {what}, so the answer is {n}."));
    }
    let seen = view.seen(&target.name);
    let reasoning = if seen {
        format!("I have seen {}, so the answer is yes.", target.phrase)
    } else {
        format!("I have not seen {}, so the answer is no.", target.phrase)
    };
    PolicyOutput::new(Decision::Answer(seen.into()), reasoning)
}

/// The answer from the sightings alone, for whoever must answer without the policy (the
/// runner stepping in, an LLM chain's fallback): yes iff the object the question names was
/// detected; for a count, how many of it the observations located. Nothing named: no, or 0.
pub(crate) fn sightings_answer(view: &EpisodeView, catalog: &Catalog) -> Answer {
    let ask = view.question.asks();
    let seen = match (view.question.target(catalog), ask) {
        (None, _) => 0,
        (Some(t), Ask::Exists) => view.seen(&t.name) as usize,
        (Some(t), Ask::Count) => crate::tally::count(view.observations, &t.name),
    };
    Answer::from_sightings(ask, seen)
}

pub(crate) fn target_of<'c>(catalog: &'c Catalog, view: &EpisodeView) -> Result<&'c ObjectSpec, PolicyError> {
    view.question.target(catalog).ok_or_else(|| PolicyError::UnknownTarget(view.question.text.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_read_and_write_as_bare_values_so_old_traces_load() {
        assert_eq!(serde_json::to_string(&Answer::YES).unwrap(), "true");
        assert_eq!(serde_json::to_string(&Answer::Count(3)).unwrap(), "3");
        assert_eq!(serde_json::from_str::<Answer>("false").unwrap(), Answer::NO);
        assert_eq!(serde_json::from_str::<Answer>("2").unwrap(), Answer::Count(2));
        assert!(serde_json::from_str::<Answer>("\"yes\"").is_err());
        assert!(serde_json::from_str::<Answer>("300").is_err(), "a count is at most 255");
        let d: Decision = serde_json::from_str(r#"{"answer":true}"#).unwrap();
        assert_eq!(d, Decision::Answer(Answer::YES));
        assert_eq!(Answer::Count(3).count_error(Answer::Count(1)), Some(2));
        assert_eq!(Answer::YES.count_error(Answer::Count(1)), None);
        assert_eq!(Answer::from_sightings(Ask::Count, 2), Answer::Count(2));
        assert_eq!(Answer::from_sightings(Ask::Exists, 2), Answer::YES);
        assert_eq!([Answer::YES.to_string(), Answer::NO.to_string(), Answer::Count(0).to_string()], ["yes", "no", "0"]);
    }

    #[test]
    fn only_existence_questions_about_known_objects_are_answerable() {
        let c = Catalog::embedded();
        assert_eq!(Question::new("Is there an eraser on the table?").answerable(c).unwrap().name, "eraser");
        assert_eq!(Question::new("do you see a laptop computer").answerable(c).unwrap().name, "laptop");
        assert_eq!(Question::new("What colour is the mug?").answerable(c).unwrap_err(), Unanswerable::NotExistence);
        assert_eq!(Question::new("How many mugs are there?").answerable(c).unwrap().name, "mug");
        assert_eq!(Question::new("Count the coins on the table").answerable(c).unwrap().name, "coin");
        assert_eq!(Question::new("What number of keys do you see?").asks(), Ask::Count);
        assert_eq!(Question::new("Is there a coin?").asks(), Ask::Exists);
        assert_eq!(Question::new("Where are the mugs? How many?").answerable(c).unwrap_err(), Unanswerable::NotExistence);
        assert_eq!(Question::new("How big is the mug?").answerable(c).unwrap_err(), Unanswerable::NotExistence);
        for o in c.objects() {
            let q = Question::how_many(o);
            assert_eq!((q.asks(), q.answerable(c).map(|t| t.id)), (Ask::Count, Ok(o.id)), "{}", q.text);
        }
        assert!(matches!(Question::new("Is there a giraffe on the table?").answerable(c), Err(Unanswerable::UnknownObject(_))));
    }

    #[derive(Default)]
    struct Log(Vec<String>);

    impl DecisionObserver for Log {
        fn before(&mut self, view: &EpisodeView) {
            self.0.push(format!("before {}", view.moves));
        }
        fn after(&mut self, view: &EpisodeView, out: &PolicyOutput) {
            self.0.push(format!("after {} {:?}", view.moves, out.decision));
        }
    }

    #[test]
    fn an_observed_policy_decides_as_its_inner_one_and_reports_each_decision() {
        let q = Question::new("Is there a mug on the table?");
        let view = EpisodeView { question: &q, observations: &[], moves: 0, moves_left: 6 };
        let mut inner = Passive::new(Catalog::embedded());
        let mut o = Observed { inner: &mut inner, observer: Log::default() };
        assert_eq!(o.name(), "passive");
        let out = o.decide(&view).unwrap();
        assert_eq!(out.decision, Decision::Answer(Answer::NO));
        assert_eq!(o.observer.0, ["before 0", "after 0 Answer(Exists(false))"]);
    }
}
