//! The evaluation page's side: `roep eval`-style runs started from the page, their progress,
//! per-level tables and traces, one run at a time.

use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use roep_agent::eval::{
    evaluate, EpisodeRecord, EvalError, Finished, LevelResult, Observer, Plan, PolicyReport, RobotFactory, ScenarioResult,
};
use roep_agent::locomotion::DriveConfig;
use roep_agent::report::Shard;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario};
use serde::{Deserialize, Serialize};

use crate::agents::{Choice, Motion, Purpose, Senses};
use crate::hub::Event;
use crate::live::chain;
use crate::routes::App;
use crate::WebError;

/// How often progress is sent to the pages at most.
const PROGRESS_EVERY: Duration = Duration::from_millis(150);

/// An evaluation, as the page asks for it (the flags of `roep eval`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRequest {
    /// Who decides (`policy` may list several, comma-separated) and perceives.
    #[serde(default)]
    pub choice: Option<Choice>,
    /// `--level`: L1..L4 or their full names, comma-separated, `all` or `none`.
    #[serde(default = "all")]
    pub level: String,
    /// `--episodes` per level.
    #[serde(default = "thousand")]
    pub episodes: u64,
    /// `--seed`.
    #[serde(default)]
    pub seed: u64,
    /// Run the scenario directory's files too (`--scenarios`).
    #[serde(default)]
    pub scenarios: bool,
    /// Write every episode's trace to the traces directory (`--traces`).
    #[serde(default)]
    pub traces: bool,
}

fn all() -> String {
    "all".into()
}

fn thousand() -> u64 {
    1000
}

/// Where an evaluation is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalStatus {
    /// Episodes are running.
    Running,
    /// Every planned episode ran.
    Done,
    /// Stopped from the page; the tables hold what finished.
    Stopped,
    /// Ended by an error; the tables hold what finished.
    Failed,
}

/// A scenario's row.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioRow {
    /// The scenario's file.
    pub file: String,
    /// Its question.
    pub question: String,
    /// The answer given.
    pub answer: roep_agent::Answer,
    /// The truth.
    pub truth: roep_agent::Answer,
    /// Whether they agree.
    pub correct: bool,
    /// Moves made.
    pub moves: usize,
}

/// One policy's results so far.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyTable {
    /// The policy's name in reports.
    pub policy: String,
    /// One row per level finished.
    pub levels: Vec<LevelResult>,
    /// One row per scenario finished.
    pub scenarios: Vec<ScenarioRow>,
}

/// An evaluation's state, as the pages see it.
#[derive(Debug, Clone, Serialize)]
pub struct EvalState {
    /// The run's id, counting from 1 in this server's life.
    pub id: u64,
    /// Where it is.
    pub status: EvalStatus,
    /// What was asked.
    pub request: EvalRequest,
    /// The levels planned, by name.
    pub levels: Vec<String>,
    /// Episodes finished.
    pub done: u64,
    /// Episodes planned.
    pub total: u64,
    /// The policy and set running now.
    pub set: String,
    /// Seconds since it started.
    pub elapsed_s: f64,
    /// Results so far, per policy.
    pub tables: Vec<PolicyTable>,
    /// What went wrong, when it did.
    pub error: Option<String>,
    /// The traces file in the traces directory, when traces are written.
    pub trace_file: Option<String>,
}

/// Checks the request and starts the run on a thread of its own; its id.
pub(crate) fn start(app: &Arc<App>, mut req: EvalRequest) -> Result<u64, WebError> {
    let catalog = Catalog::embedded();
    let choice = req.choice.clone().unwrap_or_else(|| app.agents.defaults());
    req.choice = Some(choice.clone());
    let specs = app.agents.specs(&choice, Purpose::Evaluation).map_err(WebError::BadRequest)?;
    let levels = Level::parse_list(&req.level).map_err(WebError::BadRequest)?;
    let scenarios = if req.scenarios {
        Scenario::load_dir(&app.config.scenarios, catalog).map_err(|e| WebError::Scene(format!("loading the scenarios: {e}")))?
    } else {
        Vec::new()
    };
    if levels.is_empty() && scenarios.is_empty() {
        return Err(WebError::BadRequest("nothing to evaluate: pick a level, or the scenarios".into()));
    }
    if req.episodes == 0 && !levels.is_empty() {
        return Err(WebError::BadRequest("episodes per level: at least 1".into()));
    }
    let max = app.config.limits.max_eval_episodes;
    let plan = Plan { policies: specs, levels, episodes: req.episodes, seed: req.seed, scenarios, shard: Shard::WHOLE };
    let total = req
        .episodes
        .checked_mul(plan.levels.len() as u64)
        .and_then(|n| n.checked_add(plan.scenarios.len() as u64))
        .and_then(|n| n.checked_mul(plan.policies.len() as u64))
        .filter(|&n| n <= max)
        .ok_or_else(|| {
            WebError::BadRequest(format!("that plans more than the {max} episodes this server runs at once (--max-eval-episodes)"))
        })?;
    if app.hub.evaluating.compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst).is_err() {
        let set = app.hub.eval().map(|e| e.set).unwrap_or_default();
        return Err(WebError::Busy(format!("An evaluation is running ({set}). Stop it, or wait for it to finish.")));
    }
    app.eval_stop.store(false, Ordering::SeqCst);
    let id = app.next_eval.fetch_add(1, Ordering::SeqCst);
    let trace_file = req.traces.then(|| format!("serve-eval-{id}-{}.jsonl", crate::live::now_ms() / 1000));
    let state = EvalState {
        id,
        status: EvalStatus::Running,
        request: req,
        levels: plan.levels.iter().map(|l| l.name().to_string()).collect(),
        done: 0,
        total,
        set: String::new(),
        elapsed_s: 0.0,
        tables: Vec::new(),
        error: None,
        trace_file,
    };
    app.hub.publish(Event::Eval { state: Box::new(state.clone()) });
    let run = Run { app: app.clone(), plan, choice, state: Mutex::new(state), finished: false };
    std::thread::Builder::new().name(format!("roep-eval-{id}")).spawn(move || run.run()).map_err(|e| {
        app.hub.evaluating.store(false, Ordering::SeqCst);
        WebError::Busy(format!("the evaluation could not be started: {e}"))
    })?;
    Ok(id)
}

/// One evaluation on its thread; dropping it lets the next one start.
struct Run {
    app: Arc<App>,
    plan: Plan,
    choice: Choice,
    state: Mutex<EvalState>,
    finished: bool,
}

impl Drop for Run {
    fn drop(&mut self) {
        if !self.finished {
            let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner()).clone();
            s.status = EvalStatus::Failed;
            s.error = Some("the evaluation stopped unexpectedly (see the server's log)".into());
            self.app.hub.publish(Event::Eval { state: Box::new(s) });
        }
        self.app.hub.evaluating.store(false, Ordering::SeqCst);
    }
}

impl Run {
    fn run(mut self) {
        let started = Instant::now();
        let seed = self.plan.seed;
        let mut outcome = None;
        let lent = self.app.agents.with_senses(&self.choice, Purpose::Evaluation, seed, &mut |senses| {
            outcome = Some(self.evaluate(senses, started));
        });
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner()).clone();
        s.elapsed_s = started.elapsed().as_secs_f64();
        match (lent, outcome) {
            (Err(e), _) | (Ok(()), Some(Err(e))) => {
                s.status = EvalStatus::Failed;
                s.error = Some(e);
            }
            (Ok(()), None) => {
                s.status = EvalStatus::Failed;
                s.error = Some("no perception was lent for the evaluation".into());
            }
            (Ok(()), Some(Ok((reports, result)))) => {
                s.tables = reports.iter().map(table).collect();
                s.done = s
                    .done
                    .max(reports.iter().map(|r| r.levels.iter().map(|l| l.episodes as u64).sum::<u64>() + r.scenarios.len() as u64).sum());
                match result {
                    Ok(()) => s.status = EvalStatus::Done,
                    Err(EvalError::Interrupted { .. }) => s.status = EvalStatus::Stopped,
                    Err(e) => {
                        s.status = EvalStatus::Failed;
                        s.error = Some(chain(&e));
                    }
                }
            }
        }
        // Free before telling: a page may start the next run as soon as it sees this one end.
        self.finished = true;
        self.app.hub.evaluating.store(false, Ordering::SeqCst);
        self.app.hub.publish(Event::Eval { state: Box::new(s) });
    }

    #[allow(clippy::type_complexity)]
    fn evaluate(&self, senses: Senses<'_>, started: Instant) -> Result<(Vec<PolicyReport>, Result<(), EvalError>), String> {
        let catalog = Catalog::embedded();
        let generator = Generator::new(catalog, GeneratorConfig::default());
        let robot: Box<RobotFactory> = match self.choice.motion {
            Motion::Teleport => Box::new(roep_agent::eval::sim_robot(catalog, senses.perception.clone())),
            Motion::Drive => Box::new(
                roep_agent::drive_robot::drive_robot(catalog, senses.perception.clone(), DriveConfig::jittered(), self.plan.seed)
                    .map_err(|e| chain(&e))?,
            ),
        };
        let trace_file = self.state.lock().unwrap_or_else(|p| p.into_inner()).trace_file.clone();
        let traces = match trace_file {
            Some(name) => {
                let dir = &self.app.config.traces;
                std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
                let path = dir.join(name);
                let f = std::fs::File::create(&path).map_err(|e| format!("creating {}: {e}", path.display()))?;
                Some(Mutex::new(std::io::BufWriter::new(f)))
            }
            None => None,
        };
        let mut progress =
            Progress { run: self, done: AtomicU64::new(0), last: Mutex::new(None), started, traces, policy: Mutex::new(String::new()) };
        Ok(evaluate(&self.plan, &senses.context, &generator, robot.as_ref(), &mut progress, &self.app.eval_stop, &Finished::default()))
    }
}

fn table(r: &PolicyReport) -> PolicyTable {
    PolicyTable {
        policy: r.name.clone(),
        levels: r.levels.clone(),
        scenarios: r
            .scenarios
            .iter()
            .map(|s| ScenarioRow {
                file: s.file.clone(),
                question: s.question.clone(),
                answer: s.answer,
                truth: s.truth,
                correct: s.correct,
                moves: s.moves,
            })
            .collect(),
    }
}

/// The evaluation's observer: counts, traces, and the tables as levels finish.
struct Progress<'r> {
    run: &'r Run,
    done: AtomicU64,
    last: Mutex<Option<Instant>>,
    started: Instant,
    traces: Option<Mutex<std::io::BufWriter<std::fs::File>>>,
    /// The policy being evaluated, as [`Observer::set`] names it.
    policy: Mutex<String>,
}

impl Progress<'_> {
    /// Sends the state, at most every [`PROGRESS_EVERY`] unless `now`.
    fn publish(&self, now: bool) {
        {
            let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
            if !now && last.is_some_and(|t| t.elapsed() < PROGRESS_EVERY) {
                return;
            }
            *last = Some(Instant::now());
        }
        let mut s = self.run.state.lock().unwrap_or_else(|p| p.into_inner());
        s.done = self.done.load(Ordering::SeqCst);
        s.elapsed_s = self.started.elapsed().as_secs_f64();
        self.run.app.hub.publish(Event::Eval { state: Box::new(s.clone()) });
    }

    fn record<T: Serialize>(&self, item: &T) -> std::io::Result<()> {
        let Some(t) = &self.traces else { return Ok(()) };
        let mut w = t.lock().unwrap_or_else(|p| p.into_inner());
        serde_json::to_writer(&mut *w, item)?;
        writeln!(w)?;
        // One record per flush: the trace viewer can open the file while the run goes on.
        w.flush()
    }

    fn table(&self) -> impl std::ops::DerefMut<Target = EvalState> + '_ {
        let policy = self.policy.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let mut s = self.run.state.lock().unwrap_or_else(|p| p.into_inner());
        if s.tables.last().map(|t| t.policy.as_str()) != Some(policy.as_str()) {
            s.tables.push(PolicyTable { policy, levels: Vec::new(), scenarios: Vec::new() });
        }
        s
    }
}

impl Observer for Progress<'_> {
    fn set(&self, policy: &str, set: &str) {
        policy.clone_into(&mut self.policy.lock().unwrap_or_else(|p| p.into_inner()));
        self.run.state.lock().unwrap_or_else(|p| p.into_inner()).set = format!("{policy} {set}");
        self.publish(true);
    }
    fn episode(&self, record: &EpisodeRecord) -> std::io::Result<()> {
        self.done.fetch_add(1, Ordering::SeqCst);
        self.record(record)?;
        self.publish(false);
        Ok(())
    }
    fn reused(&self, n: u64) {
        self.done.fetch_add(n, Ordering::SeqCst);
    }
    fn level(&mut self, records: &[EpisodeRecord]) -> std::io::Result<()> {
        if let Some(level) = records.first().map(|r| r.level) {
            self.table().tables.last_mut().expect("pushed by table()").levels.push(LevelResult::from_records(level, records));
        }
        self.publish(true);
        Ok(())
    }
    fn scenario(&mut self, r: &ScenarioResult) -> std::io::Result<()> {
        self.done.fetch_add(1, Ordering::SeqCst);
        self.record(r)?;
        let row = ScenarioRow {
            file: r.file.clone(),
            question: r.question.clone(),
            answer: r.answer,
            truth: r.truth,
            correct: r.correct,
            moves: r.moves,
        };
        self.table().tables.last_mut().expect("pushed by table()").scenarios.push(row);
        self.publish(true);
        Ok(())
    }
}
