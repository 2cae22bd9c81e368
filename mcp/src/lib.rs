//! roep's robot as a Model Context Protocol server, so that any MCP client (an agent framework,
//! a chat assistant) can drive it: `ask` (the whole roep agent answers), `look`, `rotate`,
//! `status` and `reset`, with the scenarios and the last episode's trace as resources.
//!
//! The safety envelope is roep's, not the client's: only these five tools exist, every argument
//! is checked against its schema ([`tools`]), moves are bounded by the episode's six-move budget
//! and, on the ROS 2 robot, by the bridge's velocity limits and e-stop; an operator [`Gate`] can
//! hold every motion until someone types `yes` on roep's own terminal, and every call is logged
//! with its arguments and result ([`CallLog`]).
//!
//! Two halves, two threads: [`start`] runs the MCP transport (stdio or streamable HTTP) on a
//! tokio thread of its own, and [`Session::serve`] runs the robot on the caller's thread, one
//! call at a time, so the robot, renderer and detector never need to be `Send`.
//!
//! ```no_run
//! # fn demo(rig: Box<dyn roep_mcp::Rig>, agent: roep_mcp::Agent) -> Result<(), roep_mcp::ServeError> {
//! use std::sync::{atomic::AtomicBool, Arc};
//! let stop = Arc::new(AtomicBool::new(false));
//! let (endpoint, inbox) = roep_mcp::start(roep_mcp::Transport::Stdio, roep_mcp::Limits::default(), stop)?;
//! let scenarios = roep_mcp::Scenarios::from_dir("scenarios".as_ref())?;
//! let mut session = roep_mcp::Session::new(rig, agent, scenarios, roep_mcp::Gate::open(), roep_mcp::CallLog::none());
//! session.serve(inbox);
//! endpoint.join()
//! # }
//! ```

#![warn(missing_docs)]

pub mod confirm;
pub mod error;
pub mod log;
pub mod rig;
pub mod ros2;
pub mod scenarios;
pub mod server;
pub mod session;
pub mod sim;
pub mod tools;

pub use confirm::{Gate, Operator, Prompter};
pub use error::{CallError, ServeError};
pub use log::CallLog;
pub use rig::{Rig, RigError, Staged};
pub use ros2::Ros2Rig;
pub use scenarios::Scenarios;
pub use server::{start, Endpoint, Inbox, Limits, Transport};
pub use session::{Agent, Session};
pub use sim::{Motion, SimRig};
