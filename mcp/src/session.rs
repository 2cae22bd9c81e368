//! The robot's side of the server: one call at a time, on the thread that owns the robot.
//! Every call is parsed against its tool's schema, checked against the safety envelope (the
//! e-stop, the six-move budget, the operator's gate), run, and logged with its result.

use std::time::Instant;

use rmcp::model::JsonObject;
use roep_agent::policy::{PolicyMaker, Question};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::run_episode;
use roep_sim::world::{Direction, PoseIndex, MAX_MOVES};
use roep_sim::{Catalog, Level, Scenario};
use roep_vision::describe;
use serde::Serialize;

use crate::confirm::Gate;
use crate::error::CallError;
use crate::log::{logged_arguments, CallLog, CallRecord};
use crate::rig::{Rig, Staged};
use crate::scenarios::Scenarios;
use crate::server::{Inbox, Request, Response};
use crate::tools::{
    self, AskArgs, AskResult, DetectionOut, LookResult, NoArgs, ResetArgs, ResetResult, RotateArgs, RotateResult, StatusResult,
};

/// The URI of the latest episode's trace.
pub const TRACE_URI: &str = "roep://trace/last";
/// The prefix of the scenarios' URIs: `roep://scenarios/table_a1_2`.
pub const SCENARIO_URI: &str = "roep://scenarios/";
/// An episode's trace keeps at most this many calls (`look` has no budget of its own).
pub const MAX_TRACE_CALLS: usize = 256;
/// A saved view larger than this is not sent (roep's are 256x256 PNGs, tens of KiB).
const MAX_IMAGE_BYTES: u64 = 8 << 20;

/// Who answers `ask`: the policy, as `roep ask` builds it, and the episodes' seed.
pub struct Agent<'c> {
    /// The objects questions may ask about.
    pub catalog: &'c Catalog,
    /// Builds the policy afresh for every question.
    pub maker: PolicyMaker<'c>,
    /// The agent's episode seed (stochastic policies draw from it).
    pub seed: u64,
}

/// A tool's reply: its structured result and the images that go with it (PNG bytes).
#[derive(Debug, Clone)]
pub struct Reply {
    /// The result, as the tool's output schema describes it.
    pub structured: serde_json::Value,
    /// Camera views, in order.
    pub images: Vec<Vec<u8>>,
}

impl Reply {
    fn new<T: Serialize>(result: &T, images: Vec<Vec<u8>>) -> Result<Self, CallError> {
        let structured = serde_json::to_value(result).map_err(|e| CallError::Internal(format!("writing the result: {e}")))?;
        Ok(Reply { structured, images })
    }
}

/// A resource as listed.
#[derive(Debug, Clone)]
pub struct ResourceInfo {
    /// Its URI.
    pub uri: String,
    /// Its short name.
    pub name: String,
    /// What it holds.
    pub description: String,
    /// Its MIME type.
    pub mime: &'static str,
}

/// A resource as read.
#[derive(Debug, Clone)]
pub struct ResourceText {
    /// Its URI.
    pub uri: String,
    /// Its MIME type.
    pub mime: &'static str,
    /// Its content.
    pub text: String,
}

/// The current episode: where the robot is, its moves, and its calls.
struct Episode {
    number: u64,
    pose: PoseIndex,
    moves: usize,
    calls: Vec<CallRecord>,
    dropped: usize,
    /// The agent's trace, when the episode was an `ask`.
    agent: Option<serde_json::Value>,
}

impl Episode {
    fn new(number: u64, pose: PoseIndex) -> Self {
        Episode { number, pose, moves: 0, calls: Vec::new(), dropped: 0, agent: None }
    }

    fn moves_left(&self) -> usize {
        MAX_MOVES.saturating_sub(self.moves)
    }
}

/// Where an `ask` reports its episode as it runs: a step number that grows by one with each view
/// and each move, and what happened, in words.
pub type Progress = Box<dyn FnMut(u32, String) + Send>;

/// The most steps an `ask` reports: seven views and six moves.
pub const PROGRESS_STEPS: u32 = 2 * MAX_MOVES as u32 + 1;

/// One MCP client's robot: the rig, the agent, and the envelope around them.
pub struct Session<'a> {
    rig: Box<dyn Rig + 'a>,
    agent: Agent<'a>,
    scenarios: Scenarios,
    gate: Gate<'a>,
    log: CallLog,
    started: Instant,
    seq: u64,
    episode: Episode,
}

impl<'a> Session<'a> {
    /// A session on `rig`, its first episode begun on the rig's current scene.
    pub fn new(rig: Box<dyn Rig + 'a>, agent: Agent<'a>, scenarios: Scenarios, gate: Gate<'a>, log: CallLog) -> Self {
        Session { rig, agent, scenarios, gate, log, started: Instant::now(), seq: 0, episode: Episode::new(1, PoseIndex::START) }
    }

    /// Serves calls until the transport ends (the client hung up, or the server was stopped).
    pub fn serve(&mut self, inbox: Inbox) {
        while let Some(job) = inbox.next() {
            let response = self.handle(job.request);
            // The client may have given up waiting; the call is logged all the same.
            let _ = job.reply.send(response);
        }
    }

    /// One request, answered.
    pub(crate) fn handle(&mut self, request: Request) -> Response {
        match request {
            Request::Call { name, arguments, progress } => Response::Tool(self.call_reporting(&name, arguments, progress)),
            Request::ListResources => Response::Resources(self.resources()),
            Request::ReadResource { uri } => Response::Resource(self.read(&uri)),
        }
    }

    /// Runs one tool call and logs it.
    pub fn call(&mut self, name: &str, arguments: Option<JsonObject>) -> Result<Reply, CallError> {
        self.call_reporting(name, arguments, None)
    }

    /// Runs one tool call and logs it; an `ask` tells `progress` of each view and move.
    pub fn call_reporting(&mut self, name: &str, arguments: Option<JsonObject>, progress: Option<Progress>) -> Result<Reply, CallError> {
        let t0 = Instant::now();
        let logged = logged_arguments(&serde_json::Value::Object(arguments.clone().unwrap_or_default()));
        let outcome = match name {
            "ask" => tools::parse::<AskArgs>("ask", arguments).and_then(|a| self.ask(a, progress)),
            "look" => tools::parse::<NoArgs>("look", arguments).and_then(|_| self.look()),
            "rotate" => tools::parse::<RotateArgs>("rotate", arguments).and_then(|a| self.rotate(a)),
            "status" => tools::parse::<NoArgs>("status", arguments).and_then(|_| self.status()),
            "reset" => tools::parse::<ResetArgs>("reset", arguments).and_then(|a| self.reset(a)),
            other => Err(CallError::UnknownTool(other.chars().take(64).collect())),
        };
        self.seq += 1;
        let record = CallRecord {
            seq: self.seq,
            t: t0.duration_since(self.started).as_secs_f64(),
            tool: name.chars().take(64).collect(),
            arguments: logged,
            episode: self.episode.number,
            ok: outcome.is_ok(),
            result: outcome.as_ref().ok().map(|r| r.structured.clone()),
            error: outcome.as_ref().err().map(|e| e.to_string()),
            ms: t0.elapsed().as_secs_f64() * 1e3,
            trace: if name == "ask" && outcome.is_ok() { self.episode.agent.clone() } else { None },
        };
        self.log.record(&record);
        if self.episode.calls.len() < MAX_TRACE_CALLS {
            self.episode.calls.push(CallRecord { trace: None, ..record });
        } else {
            self.episode.dropped += 1;
        }
        outcome
    }

    /// Refuses while the robot may not be used.
    fn ready(&mut self) -> Result<(), CallError> {
        match self.rig.halted() {
            Some(why) => Err(CallError::Halted(why)),
            None => Ok(()),
        }
    }

    fn look(&mut self) -> Result<Reply, CallError> {
        self.ready()?;
        let obs = self.rig.robot().observe()?;
        self.episode.pose = obs.pose;
        let result = LookResult {
            pose: obs.pose.index(),
            moves: self.episode.moves,
            moves_left: self.episode.moves_left(),
            description: describe(&obs.detections, self.agent.catalog),
            detections: obs.detections.iter().map(DetectionOut::from).collect(),
            image: obs.image_path.clone(),
        };
        Reply::new(&result, obs.image_path.iter().filter_map(|p| image(p)).collect())
    }

    fn rotate(&mut self, a: RotateArgs) -> Result<Reply, CallError> {
        self.ready()?;
        if self.episode.moves >= MAX_MOVES {
            return Err(CallError::NoMovesLeft(MAX_MOVES));
        }
        let direction: Direction = a.direction.into();
        let motion =
            format!("{} from pose {} (move {} of {MAX_MOVES})", direction.action_name(), self.episode.pose.index(), self.episode.moves + 1);
        self.gate.pass(&motion).map_err(CallError::Declined)?;
        // A move that fails still counts: the base may have moved before it stopped.
        self.episode.moves += 1;
        let r = self.rig.robot().execute(direction)?;
        self.episode.pose = r.pose;
        let result = RotateResult {
            direction: a.direction,
            pose: r.pose.index(),
            moves: self.episode.moves,
            moves_left: self.episode.moves_left(),
            seconds: r.seconds,
            accuracy: r.accuracy.map(|a| tools::AccuracyOut {
                arc_error_deg: a.arc_error_deg,
                radius_error_m: a.radius_error_m,
                heading_error_deg: a.heading_error_deg,
            }),
        };
        Reply::new(&result, Vec::new())
    }

    fn status(&mut self) -> Result<Reply, CallError> {
        let result = StatusResult {
            robot: self.rig.kind().into(),
            scene: self.rig.scene(),
            episode: self.episode.number,
            pose: self.episode.pose.index(),
            moves: self.episode.moves,
            moves_left: self.episode.moves_left(),
            max_moves: MAX_MOVES,
            confirm: self.gate.asks(),
            estop: self.rig.estop(),
        };
        Reply::new(&result, Vec::new())
    }

    fn reset(&mut self, a: ResetArgs) -> Result<Reply, CallError> {
        self.ready()?;
        tools::check_reset(&a)?;
        let catalog = self.agent.catalog;
        let staged = match (&a.scenario, a.seed) {
            (Some(name), _) => {
                let Some(path) = self.scenarios.find(name) else {
                    let known: Vec<&str> = self.scenarios.names().collect();
                    return Err(CallError::InvalidArguments {
                        tool: "reset",
                        why: format!("no scenario named `{name}`; the scenarios are: {}", known.join(", ")),
                    });
                };
                let s = Scenario::load(path, catalog).map_err(|e| CallError::Internal(format!("loading {}: {e}", path.display())))?;
                Some(Staged::scenario(s))
            }
            (None, Some(seed)) => Some(Staged::generated(catalog, seed, a.level.map_or(Level::L4, Level::from), a.index.unwrap_or(0))),
            (None, None) => None,
        };
        let number = self.episode.number + 1;
        let pose = self.rig.begin(staged, number)?;
        self.episode = Episode::new(number, pose);
        let result = ResetResult {
            scene: self.rig.scene(),
            question: self.rig.question(),
            episode: number,
            pose: pose.index(),
            moves_left: MAX_MOVES,
        };
        Reply::new(&result, Vec::new())
    }

    fn ask(&mut self, a: AskArgs, progress: Option<Progress>) -> Result<Reply, CallError> {
        self.ready()?;
        tools::check_ask(&a)?;
        let catalog = self.agent.catalog;
        let question = Question::new(a.question.trim());
        question.answerable(catalog)?;
        let number = self.episode.number + 1;
        let pose = self.rig.begin(None, number)?;
        self.episode = Episode::new(number, pose);
        let mut policy = self.agent.maker.build()?;
        let mut guarded = Guarded { inner: self.rig.robot(), gate: &mut self.gate, moves: 0, pose, progress, catalog, steps: 0 };
        let run = run_episode(&mut guarded, policy.as_mut(), &question, catalog, self.agent.seed);
        (self.episode.moves, self.episode.pose) = (guarded.moves, guarded.pose);
        let trace = run?;
        self.episode.agent = Some(serde_json::to_value(&trace).map_err(|e| CallError::Internal(format!("writing the trace: {e}")))?);
        let views: Vec<String> = trace.steps.iter().filter_map(|s| s.observation.image_path.clone()).collect();
        let result = AskResult {
            question: question.text.clone(),
            answer: trace.answer.into(),
            moves: trace.moves,
            actions: trace.steps.iter().map(|s| s.output.decision.action_name().to_string()).collect(),
            reasoning: trace.steps.iter().map(|s| s.output.reasoning.as_str()).collect::<Vec<_>>().join("\n"),
            views: views.clone(),
            policy: trace.policy.clone(),
            pose: trace.final_pose.index(),
            episode: number,
            interventions: trace
                .interventions
                .iter()
                .map(|i| serde_json::to_value(i).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default())
                .collect(),
        };
        Reply::new(&result, views.iter().filter_map(|p| image(p)).collect())
    }

    fn resources(&self) -> Vec<ResourceInfo> {
        let mut list: Vec<ResourceInfo> = self
            .scenarios
            .names()
            .map(|n| ResourceInfo {
                uri: format!("{SCENARIO_URI}{n}"),
                name: n.to_string(),
                description: format!(
                    "The scenario file {n}.toml (objects, question, answer); `reset` with `scenario: \"{n}\"` puts it on the table."
                ),
                mime: "application/toml",
            })
            .collect();
        list.push(ResourceInfo {
            uri: TRACE_URI.into(),
            name: "trace".into(),
            description:
                "The latest episode: every call in it with its arguments and result, and the agent's whole trace when it was an `ask`."
                    .into(),
            mime: "application/json",
        });
        list
    }

    fn read(&self, uri: &str) -> Result<ResourceText, CallError> {
        let unknown = || CallError::UnknownResource(uri.chars().take(128).collect());
        if uri == TRACE_URI {
            let e = &self.episode;
            let text = serde_json::json!({
                "episode": e.number,
                "robot": self.rig.kind(),
                "scene": self.rig.scene(),
                "pose": e.pose.index(),
                "moves": e.moves,
                "calls": e.calls,
                "calls_dropped": e.dropped,
                "agent": e.agent,
            })
            .to_string();
            return Ok(ResourceText { uri: uri.into(), mime: "application/json", text });
        }
        let name = uri.strip_prefix(SCENARIO_URI).ok_or_else(unknown)?;
        let text =
            self.scenarios.read(name).ok_or_else(unknown)?.map_err(|e| CallError::Internal(format!("reading the scenario {name}: {e}")))?;
        Ok(ResourceText { uri: uri.into(), mime: "application/toml", text })
    }
}

/// A saved view's bytes, when it can be read (a missing view is logged, not fatal).
fn image(path: &str) -> Option<Vec<u8>> {
    let read = std::fs::metadata(path).and_then(|m| {
        if m.len() > MAX_IMAGE_BYTES {
            return Err(std::io::Error::other(format!("over {MAX_IMAGE_BYTES} bytes")));
        }
        std::fs::read(path)
    });
    read.map_err(|e| tracing::warn!("the view {path} is not sent: {e}")).ok()
}

/// The robot as the agent drives it in `ask`: inside the same budget and gate as `rotate`.
struct Guarded<'r, 'g> {
    inner: &'r mut dyn Robot,
    gate: &'r mut Gate<'g>,
    moves: usize,
    pose: PoseIndex,
    /// Told of each view and move (an MCP client's progress notifications).
    progress: Option<Progress>,
    catalog: &'r Catalog,
    /// Views and moves reported so far.
    steps: u32,
}

impl Guarded<'_, '_> {
    fn report(&mut self, message: String) {
        if let Some(p) = self.progress.as_mut() {
            self.steps += 1;
            p(self.steps, message);
        }
    }
}

impl Robot for Guarded<'_, '_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let o = self.inner.observe()?;
        self.pose = o.pose;
        let seen = describe(&o.detections, self.catalog);
        self.report(format!("view from pose {}: {seen}", o.pose.index()));
        Ok(o)
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        // The episode runner keeps to six moves already; the envelope does not rely on it.
        if self.moves >= MAX_MOVES {
            return Err(RobotError::MoveFailed { direction, reason: format!("the episode's {MAX_MOVES} moves are used") });
        }
        let motion =
            format!("{} from pose {} (the agent's move {} of {MAX_MOVES})", direction.action_name(), self.pose.index(), self.moves + 1);
        self.gate.pass(&motion).map_err(|reason| RobotError::MoveFailed { direction, reason })?;
        self.moves += 1;
        let r = self.inner.execute(direction)?;
        self.pose = r.pose;
        self.report(format!("{} to pose {} (move {} of {MAX_MOVES})", direction.action_name(), r.pose.index(), self.moves));
        Ok(r)
    }
}
