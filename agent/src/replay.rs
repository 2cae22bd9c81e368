//! Replay: an episode re-run from its trace, offline. The robot hands back the recorded
//! observations, an LLM policy's backend answers with the recorded model outputs, and the
//! policy (built from the trace's spec) must take the same actions and give the same answer.

use std::io::BufRead;
use std::path::Path;

use roep_llm::{ModelCall, ReplayBackend};
use roep_sim::world::{Direction, PoseIndex};

use crate::episode::{run_episode, Trace};
use crate::policy::{BuildContext, Decision, PolicySpec};
use crate::robot::{MoveReport, Observation, Robot, RobotError};

/// Hands out the recorded observations in order.
pub struct ReplayRobot {
    observations: Vec<Observation>,
    next: usize,
}

impl ReplayRobot {
    /// A robot that replays `trace`'s observations, one per `observe`.
    pub fn new(trace: &Trace) -> Self {
        ReplayRobot { observations: trace.steps.iter().map(|s| s.observation.clone()).collect(), next: 0 }
    }
}

impl Robot for ReplayRobot {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let o = self.observations.get(self.next).cloned();
        self.next += 1;
        o.ok_or_else(|| {
            RobotError::Perception(format!("the trace has {} observations; the replay asked for more", self.observations.len()))
        })
    }
    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let pose = self.observations.get(self.next).map(|o| o.pose).unwrap_or(PoseIndex::START);
        Ok(MoveReport { direction, pose, seconds: 0.0, accuracy: None, motion: None })
    }
}

/// How a replayed episode compares with its recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The same actions and the same answer.
    Same,
    /// What differed: the actions, or the error the replay ran into (a changed prompt, say).
    Differs(String),
}

/// One replayed episode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Replayed {
    /// Whether the replay matched the recording.
    pub verdict: Verdict,
    /// Recorded model calls the replay served.
    pub model_calls: usize,
}

/// Why a trace could not be replayed at all.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A line is not JSON.
    #[error("{at}: not JSON")]
    Json {
        /// `FILE:LINE` of the line.
        at: String,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A line is JSON but holds no episode trace.
    #[error("{at}: not an episode trace (expected the lines `roep eval --traces` writes)")]
    NotATrace {
        /// `FILE:LINE` of the line.
        at: String,
        /// Why it did not read as a trace.
        #[source]
        source: serde_json::Error,
    },
    /// The policy the trace's spec names cannot be built (for replay).
    #[error("{at}: building its policy")]
    Spec {
        /// The trace, as named by the caller.
        at: String,
        /// Why the policy could not be built.
        #[source]
        source: Box<crate::policy::SpecError>,
    },
    /// The traces file could not be read.
    #[error("reading {path}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

fn decisions(t: &Trace) -> Vec<Decision> {
    t.steps.iter().map(|s| s.output.decision).collect()
}

/// Replays `recorded` with the policy its spec names (an LLM policy answered by the recorded
/// calls); `at` names the trace in errors.
pub fn replay(recorded: &Trace, ctx: &BuildContext<'_>, at: &str) -> Result<Replayed, ReplayError> {
    let maker = recorded.spec.prepare_for_replay(ctx).map_err(|source| ReplayError::Spec { at: at.into(), source: Box::new(source) })?;
    let calls: Vec<ModelCall> = recorded.steps.iter().flat_map(|s| s.output.calls.iter().cloned()).collect();
    let model_calls = calls.len();
    let mut policy = match &recorded.spec {
        PolicySpec::Llm { backend, .. } => maker.build_with_backend(Box::new(ReplayBackend::new(backend.clone(), calls))),
        _ => maker.build(),
    }
    .map_err(|source| ReplayError::Spec { at: at.into(), source: Box::new(source) })?;
    let mut robot = ReplayRobot::new(recorded);
    let verdict = match run_episode(&mut robot, policy.as_mut(), &recorded.question, ctx.catalog, recorded.seed) {
        Ok(t) if decisions(&t) == decisions(recorded) && t.answer == recorded.answer => Verdict::Same,
        Ok(t) => Verdict::Differs(format!("actions {:?} now, {:?} recorded", decisions(&t), decisions(recorded))),
        Err(e) => Verdict::Differs(error_chain(&e)),
    };
    Ok(Replayed { verdict, model_calls })
}

/// An error and its sources, one after the other.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// The traces of a JSONL file (`roep eval --traces` lines: episode records or scenario
/// results, each holding a `trace`), with `FILE:LINE` for each. Blank lines are skipped; a line
/// that is not a trace is an error naming it.
pub fn read_traces(path: &Path) -> Result<Vec<(String, Trace)>, ReplayError> {
    let io = |source| ReplayError::Io { path: path.display().to_string(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut out = Vec::new();
    for (k, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io)?;
        if line.trim().is_empty() {
            continue;
        }
        let at = format!("{}:{}", path.display(), k + 1);
        let v: serde_json::Value = serde_json::from_str(&line).map_err(|source| ReplayError::Json { at: at.clone(), source })?;
        let t = v.get("trace").cloned().unwrap_or(v);
        let trace: Trace = serde_json::from_value(t).map_err(|source| ReplayError::NotATrace { at: at.clone(), source })?;
        out.push((at, trace));
    }
    Ok(out)
}
