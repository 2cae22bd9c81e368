//! What can go wrong: starting the server ([`ServeError`]) and serving one call ([`CallError`]).

use roep_agent::episode::EpisodeError;
use roep_agent::policy::{SpecError, Unanswerable};
use roep_agent::robot::RobotError;

use crate::rig::RigError;

/// Why the server could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The HTTP address could not be bound.
    #[error("binding {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: std::net::SocketAddr,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The async runtime or a file the server needs could not be set up.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The MCP transport failed.
    #[error("MCP transport: {0}")]
    Transport(String),
}

/// Why one call was not served. The first three are the client's mistakes and go back as
/// JSON-RPC errors (-32602, invalid params); the rest are the robot's refusals and failures,
/// sent as tool results with `isError`, so that a model reads why.
#[derive(Debug, thiserror::Error)]
pub enum CallError {
    /// No tool has this name.
    #[error("unknown tool `{0}`: the tools are ask, look, rotate, status and reset")]
    UnknownTool(String),
    /// The arguments do not match the tool's input schema.
    #[error("invalid arguments for `{tool}`: {why}")]
    InvalidArguments {
        /// The tool called.
        tool: &'static str,
        /// What is wrong, in words.
        why: String,
    },
    /// No resource has this URI.
    #[error("unknown resource `{0}`: see resources/list")]
    UnknownResource(String),
    /// The episode's six moves are used up.
    #[error("no moves left: this episode has used its {0} moves; call `reset` to start a new one")]
    NoMovesLeft(usize),
    /// The robot may not be used now (an engaged emergency stop).
    #[error("refused: {0}")]
    Halted(String),
    /// The operator at roep's terminal did not confirm the move.
    #[error("the operator did not confirm the move ({0})")]
    Declined(String),
    /// The question is not one roep answers.
    #[error("{0}")]
    Unanswerable(#[from] Unanswerable),
    /// The robot cannot do what was asked (a scenario on the real robot, say).
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The robot failed to observe or move.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The agent's episode failed.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// The agent's policy could not be built.
    #[error("building the policy: {0}")]
    Policy(#[from] SpecError),
    /// The server's own trace of the episode could not be had.
    #[error("{0}")]
    Internal(String),
}

impl CallError {
    /// Whether the call itself was malformed (a JSON-RPC error), rather than refused or failed
    /// by the robot (a tool result with `isError`).
    pub fn is_protocol(&self) -> bool {
        matches!(self, CallError::UnknownTool(_) | CallError::InvalidArguments { .. } | CallError::UnknownResource(_))
    }
}
