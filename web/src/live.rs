//! One live episode: the question checked, the robot and policy built from the page's choices,
//! and every view, token, decision, move and the answer published as it happens.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use roep_agent::eval::ScenarioResult;
use roep_agent::locomotion::DriveConfig;
use roep_agent::perception::Perception;
use roep_agent::policy::{DecisionObserver, EpisodeView, Observed, PolicyOutput, PolicySpec};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::{run_episode, Decision, DriveRobot, Question, SimRobot, Trace};
use roep_sim::world::{BasePose, Direction, PoseIndex};
use roep_sim::{Catalog, Scene};
use roep_vision::Detection;
use serde::{Deserialize, Serialize};

use crate::agents::{Choice, Motion, Purpose, Senses};
use crate::hub::{Event, Hub};
use crate::routes::App;
use crate::scenes::{arc, Drawing, Picked, SceneRef};
use crate::WebError;

/// The longest question taken, in characters.
const MAX_QUESTION_CHARS: usize = 500;
/// Reasoning kept for one decision in the live state, bytes (the model's replies are a few
/// hundred; a runaway one must not grow the state without end).
const MAX_THINKING_BYTES: usize = 64 * 1024;
/// The largest saved view read back, bytes.
const MAX_VIEW_BYTES: u64 = 16 << 20;
/// The traces file questions asked on the page are written to, in the traces directory.
pub const ASKS_FILE: &str = "serve-asks.jsonl";

/// A question for the robot, as the page sends it.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct AskRequest {
    /// The scene.
    #[serde(default)]
    pub scene: SceneRef,
    /// The question (default: the scene's own).
    #[serde(default)]
    pub question: Option<String>,
    /// Who decides and perceives (default: the flags `roep serve` was given).
    #[serde(default)]
    pub choice: Option<Choice>,
    /// The episode's seed.
    #[serde(default)]
    pub seed: u64,
}

/// Where an episode is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Looking and deciding.
    Running,
    /// Answered.
    Answered,
    /// Stopped by an error.
    Failed,
}

/// One view the robot took.
#[derive(Debug, Clone, Serialize)]
pub struct ViewInfo {
    /// The view's number in the episode, from 0.
    pub k: usize,
    /// The pose the robot believes it is at.
    pub pose: usize,
    /// Where the page fetches the PNG (absent when nothing was rendered).
    pub url: Option<String>,
    /// The detector's detections, boxes in the image's pixels.
    pub detections: Vec<Detection>,
    /// Milliseconds since the Unix epoch when the view was published, so a page on the same
    /// machine can time its arrival.
    pub sent_ms: u64,
}

/// One decision.
#[derive(Debug, Clone, Serialize)]
pub struct StepInfo {
    /// The decision's number, from 0.
    pub k: usize,
    /// The pose it was made at.
    pub pose: usize,
    /// `rotate_left`, `rotate_right` or `stop_and_predict`.
    pub action: String,
    /// With `stop_and_predict`: yes (true) or no.
    pub answer: Option<roep_agent::Answer>,
    /// The reasoning behind it.
    pub reasoning: String,
}

/// The answer, with the truth of the simulated scene.
#[derive(Debug, Clone, Serialize)]
pub struct AnswerInfo {
    /// Yes (true) or no.
    pub answer: roep_agent::Answer,
    /// Whether the object is on the table (known for every simulated scene).
    pub truth: Option<roep_agent::Answer>,
    /// Whether the answer is the truth.
    pub correct: Option<bool>,
    /// Moves made.
    pub moves: usize,
    /// The actions in order, as the trace records them.
    pub actions: Vec<String>,
    /// Where the runner stepped in (the move budget ran out).
    pub interventions: Vec<String>,
    /// The traces file the episode was appended to.
    pub trace_file: Option<String>,
}

/// The episode so far: what a tab that opens mid-episode is sent first.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeState {
    /// The episode's id, counting from 1 in this server's life.
    pub id: u64,
    /// Where it is.
    pub status: Status,
    /// The scene's title.
    pub title: String,
    /// The question.
    pub question: String,
    /// Who decides and perceives.
    pub choice: Choice,
    /// The views so far.
    pub views: Vec<ViewInfo>,
    /// The decisions so far.
    pub steps: Vec<StepInfo>,
    /// The reasoning of the decision being made, as written so far.
    pub thinking: String,
    /// The moves so far.
    pub moves: Vec<MoveReport>,
    /// The answer, once given.
    pub answer: Option<AnswerInfo>,
    /// What went wrong, when it did.
    pub error: Option<String>,
    /// The table top-down, the robot where it is now.
    pub topdown: String,
}

impl EpisodeState {
    /// Applies one of this episode's events.
    pub(crate) fn apply(&mut self, e: &Event) {
        match e {
            Event::View { view, topdown, .. } => {
                self.views.push(view.clone());
                self.topdown.clone_from(topdown);
            }
            Event::Thinking { .. } => self.thinking.clear(),
            Event::Token { text, .. } => {
                if self.thinking.len() + text.len() <= MAX_THINKING_BYTES {
                    self.thinking.push_str(text);
                }
            }
            Event::Decision { step, .. } => {
                self.steps.push(step.clone());
                self.thinking.clear();
            }
            Event::Move { report, topdown, .. } => {
                self.moves.push(report.clone());
                self.topdown.clone_from(topdown);
            }
            Event::Answer { answer, .. } => {
                self.status = Status::Answered;
                self.answer = Some(answer.clone());
            }
            Event::Failed { error, .. } => {
                self.status = Status::Failed;
                self.error = Some(error.clone());
            }
            Event::Episode { .. } | Event::Eval { .. } => {}
        }
    }
}

/// Checks the request and starts the episode on a thread of its own; its id. A question the
/// robot cannot answer, an unknown scene or policy, or a robot already busy is refused here,
/// with the message the page shows.
pub(crate) fn start(app: &Arc<App>, req: AskRequest) -> Result<u64, WebError> {
    let catalog = Catalog::embedded();
    let picked = req.scene.pick(catalog, &app.config.scenarios)?;
    let text = req.question.as_deref().map(str::trim).filter(|q| !q.is_empty()).unwrap_or(&picked.question).to_string();
    if text.chars().count() > MAX_QUESTION_CHARS {
        return Err(WebError::BadRequest(format!("a question of at most {MAX_QUESTION_CHARS} characters, please")));
    }
    let question = Question::new(text);
    question.answerable(catalog).map_err(|why| WebError::Unanswerable(why.to_string()))?;
    let choice = req.choice.unwrap_or_else(|| app.agents.defaults());
    let mut specs = app.agents.specs(&choice, Purpose::Episode).map_err(WebError::BadRequest)?;
    let spec = match (specs.pop(), specs.is_empty()) {
        (Some(s), true) => s,
        _ => return Err(WebError::BadRequest("one policy answers a question: pick one (lists are for evaluations)".into())),
    };
    if app.hub.busy.compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst).is_err() {
        let now = app.hub.episode().map(|e| e.question).unwrap_or_default();
        return Err(WebError::Busy(format!("The robot is answering \"{now}\" now. Wait for its answer, then ask again.")));
    }
    let id = app.next_episode.fetch_add(1, Ordering::SeqCst);
    let title = format!("{} | {}", picked.title, question.text);
    let topdown =
        Drawing { catalog, scene: Some(&picked.scene), robot: Some(PoseIndex::START.base_pose()), title: &title, ..Drawing::default() }
            .svg();
    app.hub.publish(Event::Episode {
        state: Box::new(EpisodeState {
            id,
            status: Status::Running,
            title: picked.title.clone(),
            question: question.text.clone(),
            choice: choice.clone(),
            views: Vec::new(),
            steps: Vec::new(),
            thinking: String::new(),
            moves: Vec::new(),
            answer: None,
            error: None,
            topdown,
        }),
    });
    let job = Job { app: app.clone(), id, picked, question, choice, spec, seed: req.seed, title, finished: false };
    std::thread::Builder::new().name(format!("roep-episode-{id}")).spawn(move || job.run()).map_err(|e| {
        app.hub.busy.store(false, Ordering::SeqCst);
        app.hub.publish(Event::Failed { episode: id, error: format!("starting the episode: {e}") });
        WebError::Busy(format!("the episode could not be started: {e}"))
    })?;
    Ok(id)
}

/// One episode on its thread. Dropping it frees the robot, and says the episode failed if it
/// ended any other way than through [`Job::run`]'s end (a panic in a policy, say).
struct Job {
    app: Arc<App>,
    id: u64,
    picked: Picked,
    question: Question,
    choice: Choice,
    spec: PolicySpec,
    seed: u64,
    title: String,
    finished: bool,
}

impl Drop for Job {
    fn drop(&mut self) {
        if !self.finished {
            self.app
                .hub
                .publish(Event::Failed { episode: self.id, error: "the episode stopped unexpectedly (see the server's log)".into() });
        }
        self.app.hub.busy.store(false, Ordering::SeqCst);
    }
}

impl Job {
    fn run(mut self) {
        let mut outcome = None;
        let lent = self.app.agents.with_senses(&self.choice, Purpose::Episode, self.seed, &mut |senses| {
            outcome = Some(self.episode(senses));
        });
        let event = match (lent, outcome) {
            (Err(e), _) | (Ok(()), Some(Err(e))) => Event::Failed { episode: self.id, error: e },
            (Ok(()), None) => Event::Failed { episode: self.id, error: "no perception was lent for the episode".into() },
            (Ok(()), Some(Ok(trace))) => Event::Answer { episode: self.id, answer: self.answered(trace) },
        };
        // Free before telling: a page that asks again as soon as it sees the answer is let in.
        self.finished = true;
        self.app.hub.busy.store(false, Ordering::SeqCst);
        self.app.hub.publish(event);
    }

    fn episode(&self, senses: Senses<'_>) -> Result<Trace, String> {
        let catalog = Catalog::embedded();
        let maker = self.spec.prepare(&senses.context).map_err(|e| chain(&e))?;
        let mut policy = maker.build().map_err(|e| chain(&e))?;
        let mut body = Body::new(catalog, &self.picked.scene, &senses.perception, self.choice.motion, self.seed)?;
        if senses.renders {
            body.keep_views(&self.app.config.views, format!("serve-e{}-", self.id)).map_err(|e| chain(&e))?;
        }
        let start = body.true_pose();
        let mut robot = Watched { body, job: self, catalog, path: vec![[start.x, start.y]], views: 0 };
        let mut told = Observed { inner: policy.as_mut(), observer: Streamer { hub: &self.app.hub, id: self.id, step: 0 } };
        run_episode(&mut robot, &mut told, &self.question, catalog, self.seed).map_err(|e| chain(&e))
    }

    fn answered(&self, trace: Trace) -> AnswerInfo {
        let catalog = Catalog::embedded();
        let truth = self.picked.truth(&self.question, catalog);
        let mut info = AnswerInfo {
            answer: trace.answer,
            truth,
            correct: truth.map(|t| t == trace.answer),
            moves: trace.moves,
            actions: trace.steps.iter().map(|s| s.output.decision.action_name().to_string()).collect(),
            interventions: trace.interventions.iter().map(|i| format!("{i:?}")).collect(),
            trace_file: None,
        };
        let record = ScenarioResult {
            file: self.picked.source.clone(),
            title: self.picked.title.clone(),
            question: self.question.text.clone(),
            truth: truth.unwrap_or(roep_agent::Answer::from_sightings(self.question.asks(), 0)),
            answer: trace.answer,
            correct: info.correct.unwrap_or(false),
            moves: trace.moves,
            trace,
            scene: None,
        };
        match append_line(&self.app.config.traces, ASKS_FILE, &record) {
            Ok(()) => info.trace_file = Some(ASKS_FILE.to_string()),
            Err(e) => tracing::warn!("writing the trace to {}: {e}", self.app.config.traces.join(ASKS_FILE).display()),
        }
        info
    }
}

/// Appends `item` as one JSON line to `dir/name`.
pub(crate) fn append_line<T: Serialize>(dir: &Path, name: &str, item: &T) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut line = serde_json::to_vec(item)?;
    line.push(b'\n');
    // One write of the whole line, so a reader never sees half a record.
    std::fs::OpenOptions::new().create(true).append(true).open(dir.join(name))?.write_all(&line)
}

/// An error with its causes, one line.
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// Milliseconds since the Unix epoch.
pub(crate) fn now_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// The simulated robot of `--motion`, kept as its own type so that its path and scan can be
/// read between moves.
enum Body<'c> {
    // Boxed: both hold a physics world, several KB; the enum is moved around.
    Teleport(Box<SimRobot<'c>>),
    Drive(Box<DriveRobot<'c>>),
}

impl<'c> Body<'c> {
    fn new(catalog: &'c Catalog, scene: &Scene, perception: &Perception<'c>, motion: Motion, seed: u64) -> Result<Self, String> {
        Ok(match motion {
            Motion::Teleport => Body::Teleport(Box::new(SimRobot::new(catalog, scene.clone(), perception).map_err(|e| chain(&e))?)),
            // Seeded as `roep ask` seeds it, so the same question drives the same way there.
            Motion::Drive => {
                let mut r = DriveRobot::new(catalog, scene.clone(), perception, DriveConfig::default(), seed ^ scene.fingerprint())
                    .map_err(|e| chain(&e))?;
                // The drawing follows the base's true path, tick by tick.
                r.keep_ticks();
                Body::Drive(Box::new(r))
            }
        })
    }

    fn keep_views(&mut self, dir: &Path, prefix: String) -> Result<(), RobotError> {
        match self {
            Body::Teleport(r) => r.keep_views(dir.to_path_buf(), prefix),
            Body::Drive(r) => r.keep_views(dir.to_path_buf(), prefix),
        }
    }

    fn true_pose(&self) -> BasePose {
        match self {
            Body::Teleport(r) => r.pose().base_pose(),
            Body::Drive(r) => r.sim().true_pose(),
        }
    }

    fn robot(&mut self) -> &mut dyn Robot {
        match self {
            Body::Teleport(r) => r.as_mut(),
            Body::Drive(r) => r.as_mut(),
        }
    }
}

/// The robot, publishing each view and move.
struct Watched<'c, 'j> {
    body: Body<'c>,
    job: &'j Job,
    catalog: &'c Catalog,
    /// The teleporting robot's path (the driving one's is its simulator's).
    path: Vec<[f32; 2]>,
    views: usize,
}

impl Watched<'_, '_> {
    fn drawing(&self, robot: BasePose, scan: Option<(BasePose, &roep_msgs::LaserScan)>) -> String {
        let driven: Vec<[f32; 2]>;
        let path = match &self.body {
            Body::Drive(r) if !r.sim().trajectory().is_empty() => {
                driven = r.sim().trajectory().iter().map(|s| [s.truth.x, s.truth.y]).collect();
                &driven
            }
            // The simulator keeps no ticks unless asked to: each move's true start and end,
            // joined along the circle it drives, stand for the path.
            Body::Drive(r) => {
                driven = r.moves().iter().enumerate().flat_map(|(i, m)| arc(m.start, m.end).into_iter().skip((i > 0) as usize)).collect();
                &driven
            }
            Body::Teleport(_) => &self.path,
        };
        Drawing { catalog: self.catalog, scene: Some(&self.job.picked.scene), path, robot: Some(robot), scan, title: &self.job.title }.svg()
    }
}

impl Robot for Watched<'_, '_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let obs = self.body.robot().observe()?;
        let (k, id, hub) = (self.views, self.job.id, &self.job.app.hub);
        self.views += 1;
        let (url, png) = match &obs.image_path {
            Some(p) => match read_png(Path::new(p)) {
                Ok(png) => {
                    let inline = base64::Engine::encode(&base64::engine::general_purpose::STANDARD, &png);
                    hub.keep_view(id, k, png);
                    (Some(format!("/api/view/{id}/{k}")), Some(inline))
                }
                Err(e) => {
                    tracing::warn!("reading the view {p}: {e}");
                    (None, None)
                }
            },
            None => (None, None),
        };
        let at = obs.base.unwrap_or_else(|| obs.pose.base_pose());
        let topdown = self.drawing(at, obs.scan.as_ref().map(|s| (at, s)));
        let view = ViewInfo { k, pose: obs.pose.index(), url, detections: obs.detections.clone(), sent_ms: now_ms() };
        hub.publish(Event::View { episode: id, view, png, topdown });
        Ok(obs)
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let before = self.body.true_pose();
        let report = self.body.robot().execute(direction)?;
        let after = self.body.true_pose();
        if let Body::Teleport(_) = self.body {
            self.path.extend(arc(before, after).into_iter().skip(1));
        }
        let scan = match &self.body {
            Body::Drive(r) => r.sim().last_scan().cloned(),
            Body::Teleport(_) => None,
        };
        let topdown = self.drawing(after, scan.as_ref().map(|s| (after, s)));
        self.job.app.hub.publish(Event::Move { episode: self.job.id, report: report.clone(), topdown });
        Ok(report)
    }
}

/// Publishes each decision, and the reasoning as the model writes it.
struct Streamer<'h> {
    hub: &'h Hub,
    id: u64,
    step: usize,
}

impl DecisionObserver for Streamer<'_> {
    fn before(&mut self, _view: &EpisodeView) {
        self.hub.publish(Event::Thinking { episode: self.id, step: self.step });
    }
    fn text(&mut self, piece: &str) {
        self.hub.publish(Event::Token { episode: self.id, text: piece.to_string() });
    }
    fn after(&mut self, view: &EpisodeView, out: &PolicyOutput) {
        let answer = match out.decision {
            Decision::Answer(a) => Some(a),
            Decision::Rotate(_) => None,
        };
        let step = StepInfo {
            k: self.step,
            pose: view.current().pose.index(),
            action: out.decision.action_name().to_string(),
            answer,
            reasoning: out.reasoning.clone(),
        };
        self.hub.publish(Event::Decision { episode: self.id, step });
        self.step += 1;
    }
}

/// A PNG file's bytes: bounded in size and checked to be a PNG.
pub(crate) fn read_png(path: &Path) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let len = file.metadata().map_err(|e| e.to_string())?.len();
    if len > MAX_VIEW_BYTES {
        return Err(format!("{len} bytes, more than the {MAX_VIEW_BYTES} a view may have"));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(MAX_VIEW_BYTES).read_to_end(&mut bytes).map_err(|e| e.to_string())?;
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Err("not a PNG".into());
    }
    Ok(bytes)
}
