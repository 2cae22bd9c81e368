//! What the binary lends the server: the CLI's names for policies, backends, chains and
//! detectors turned into built things, so the page takes the same choices as the command line
//! and means the same by them.

use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec};
use serde::{Deserialize, Serialize};

/// One run's choices, each named as its CLI flag names it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Choice {
    /// `--policy`: a rule baseline, `rl` or `llm` (comma-separated for an evaluation).
    pub policy: String,
    /// `--backend` of the LLM policy: `embedded` or `http`.
    pub backend: String,
    /// `--chain` of the LLM policy: `paper` or `structured`.
    pub chain: String,
    /// `--detector`: `roep`, `gt`, `owl` or a directory.
    pub detector: String,
    /// `--motion`.
    pub motion: Motion,
}

/// How the simulated robot moves between views (`--motion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// The base, LiDAR and locomotion controller drive each move; views are taken from where
    /// the base really stopped.
    Drive,
    /// Jump between the 12 poses.
    Teleport,
}

/// The names each choice may take, for the page's menus: the CLI's own value lists.
#[derive(Debug, Clone, Serialize)]
pub struct ChoiceNames {
    /// `--policy` values.
    pub policies: Vec<String>,
    /// `--backend` values.
    pub backends: Vec<String>,
    /// `--chain` values.
    pub chains: Vec<String>,
    /// `--detector` values offered (a directory can be typed too).
    pub detectors: Vec<String>,
}

/// What perception is wanted for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// One live episode: every view rendered and kept, so the page can show it.
    Episode,
    /// An evaluation: only the detections matter (ground truth from ray casts, as `roep eval`).
    Evaluation,
}

/// Perception and what policies are built with, lent for one run.
pub struct Senses<'a> {
    /// The robots' perception, seeded for the run.
    pub perception: Perception<'a>,
    /// What [`PolicySpec::prepare`] needs.
    pub context: BuildContext<'a>,
    /// Whether views are rendered, so that they can be kept and shown.
    pub renders: bool,
}

/// The binary's side of the server: how choices become policies and perception.
pub trait Agents: Send + Sync {
    /// The names the page offers.
    fn names(&self) -> ChoiceNames;
    /// The choices the page starts with (the flags `roep serve` was given).
    fn defaults(&self) -> Choice;
    /// The policies `choice.policy` names, with its LLM settings; a message when a name or
    /// setting is not known.
    fn specs(&self, choice: &Choice, purpose: Purpose) -> Result<Vec<PolicySpec>, String>;
    /// Calls `run` with the perception `choice.detector` names for `purpose`, its errors seeded
    /// by `seed`; a message when the detector or renderer cannot be had.
    fn with_senses(&self, choice: &Choice, purpose: Purpose, seed: u64, run: &mut dyn FnMut(Senses<'_>)) -> Result<(), String>;
}
