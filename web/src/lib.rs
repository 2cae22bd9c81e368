//! The robot in a browser: `roep serve`'s HTTP server.
//!
//! One page, embedded in the binary (plain HTML, JS and CSS under `web/assets/`, nothing
//! fetched from elsewhere), shows a live episode (the camera view with the detector's boxes,
//! the top-down table with the robot's path and LiDAR scan, the reasoning as the model writes
//! it, each action and the answer with the truth), steps through recorded traces, and runs
//! evaluations. Updates reach every open tab over server-sent events.
//!
//! The server knows no command-line flags: how a policy, backend or detector name becomes a
//! built thing is lent by the binary through [`Agents`], so the page accepts exactly the names
//! the CLI does.

#![warn(missing_docs)]

mod agents;
mod assets;
mod evaluation;
mod hub;
mod live;
mod routes;
mod scenes;
mod traces;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

pub use agents::{Agents, Choice, ChoiceNames, Motion, Purpose, Senses};
pub use evaluation::EvalRequest;
pub use live::AskRequest;
pub use scenes::SceneRef;

/// The largest request body the server reads, 64 KiB: every request the page makes is a few
/// hundred bytes of JSON.
pub const MAX_BODY_BYTES: usize = 64 * 1024;

/// Everything the server holds bounded, set by whoever starts it.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Event streams (browser tabs) open at once; one more is refused.
    pub max_clients: usize,
    /// The largest traces file opened in the trace viewer, bytes.
    pub max_trace_bytes: u64,
    /// Episodes one evaluation may plan (policies x levels x episodes, plus scenarios).
    pub max_eval_episodes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_clients: 32, max_trace_bytes: 256 << 20, max_eval_episodes: 100_000 }
    }
}

/// Where the server listens and which directories it reads and writes.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// The address to listen on (port 0: any free port; see [`Server::local_addr`]).
    pub bind: SocketAddr,
    /// Scenario files (`*.toml`) offered in the scenario picker.
    pub scenarios: PathBuf,
    /// Traces files (`*.jsonl`) offered in the trace viewer; evaluations and questions asked
    /// on the page write theirs here.
    pub traces: PathBuf,
    /// Where the views of live episodes are saved as PNGs.
    pub views: PathBuf,
    /// The bounds.
    pub limits: Limits,
}

/// Why the server could not start, or a request could not be served.
#[derive(Debug, thiserror::Error)]
pub enum WebError {
    /// The address could not be bound.
    #[error("listening on {addr}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The async runtime or the listener failed.
    #[error("the HTTP server failed")]
    Serve(#[source] std::io::Error),
    /// The page asked for a scenario file the scenario directory does not hold.
    #[error("unknown scenario `{name}`; the scenarios are: {known}")]
    UnknownScenario {
        /// The name asked for.
        name: String,
        /// The files there, comma-separated.
        known: String,
    },
    /// A scenario or generated scene could not be had (a broken file, an unknown level).
    #[error("{0}")]
    Scene(String),
    /// The question is not one the robot answers; holds the robot's reply.
    #[error("{0}")]
    Unanswerable(String),
    /// A request the server understood but will not run (an unknown policy, too many episodes).
    #[error("{0}")]
    BadRequest(String),
    /// The robot (or the evaluator) is busy with another run; holds what it is doing.
    #[error("{0}")]
    Busy(String),
    /// As many event streams are open as the server allows.
    #[error("{0} pages are watching already, the most this server allows (--max-clients); close a tab and reload")]
    TooManyClients(usize),
    /// Nothing by that name: a trace file, an episode in it, a view.
    #[error("{0}")]
    NotFound(String),
    /// A traces file that cannot be shown: too large, or not trace records.
    #[error("{0}")]
    Trace(String),
}

/// A bound server, not yet serving: read [`Server::local_addr`], then [`Server::run`].
pub struct Server {
    listener: std::net::TcpListener,
    app: Arc<routes::App>,
}

impl Server {
    /// Binds `config.bind` now, so that the caller can print the address before serving.
    pub fn bind(config: ServeConfig, agents: Arc<dyn Agents>) -> Result<Server, WebError> {
        let listener = std::net::TcpListener::bind(config.bind).map_err(|source| WebError::Bind { addr: config.bind, source })?;
        let addr = listener.local_addr().map_err(WebError::Serve)?;
        Ok(Server { listener, app: Arc::new(routes::App::new(config, agents, addr)) })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.app.addr
    }

    /// Serves until the process ends. Episodes and evaluations run on threads of their own, so
    /// a long episode never stalls the pages.
    pub fn run(self) -> Result<(), WebError> {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(WebError::Serve)?;
        runtime.block_on(async move {
            self.listener.set_nonblocking(true).map_err(WebError::Serve)?;
            let listener = tokio::net::TcpListener::from_std(self.listener).map_err(WebError::Serve)?;
            // Events are small writes; Nagle's algorithm would hold each for the peer's delayed ACK.
            let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
                if let Err(e) = tcp.set_nodelay(true) {
                    tracing::debug!("TCP_NODELAY: {e}");
                }
            });
            tracing::info!(addr = %self.app.addr, "serving");
            axum::serve(listener, routes::router(self.app)).await.map_err(WebError::Serve)
        })
    }
}
