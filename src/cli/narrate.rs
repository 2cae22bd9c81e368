//! One episode told as it happens, for `roep ask`, `roep chat` and the demo: the reasoning as
//! it streams, each action, each view (saved PNG and a small terminal preview) and the answer.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use roep_agent::llm::LlmStats;
use roep_agent::perception::Sensing;
use roep_agent::policy::{Decision, DecisionObserver, EpisodeView, Observed, Policy, PolicyOutput, Question};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::{run_episode, SimRobot, Trace};
use roep_render::RendererPool;
use roep_sim::world::Direction;
use roep_sim::{Catalog, Scene};
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{describe, DetectorPool, GroundTruthDetector};

use super::agent_args::{rule_policy, LlmArgs};

/// The flags of the interactive commands (`ask`, `chat`).
#[derive(clap::Args, Debug, Clone)]
pub struct SessionArgs {
    /// Who decides: llm (see --chain, --backend) or a rule baseline (passive, random,
    /// exhaustive, ideal).
    #[arg(long, default_value = "llm")]
    pub policy: String,
    #[command(flatten)]
    pub llm: LlmArgs,
    /// Directory for the saved views.
    #[arg(long, default_value = "target/roep-views")]
    pub views: PathBuf,
    /// No terminal previews of the views.
    #[arg(long)]
    pub no_preview: bool,
    /// Read the reasoning aloud with espeak-ng.
    #[arg(long)]
    pub speak: bool,
    /// What turns each view into detections: `roep` (the trained detector, default), `gt`
    /// (ground truth from the rendered instance masks) or a trained detector's directory.
    #[arg(long, default_value = "roep", value_name = "roep|gt|DIR")]
    pub detector: String,
}

impl SessionArgs {
    /// The trained detector `--detector` names, or `None` for ground truth.
    pub fn detectors<'c>(&self, catalog: &'c Catalog) -> anyhow::Result<Option<DetectorPool<'c>>> {
        if self.detector == "gt" {
            return Ok(None);
        }
        let dir = super::agent_args::trained_detector_dir(&self.detector)?;
        Ok(Some(DetectorPool::new(&dir, catalog, RuntimeOptions::default()).with_context(|| format!("loading the detector in {} (--detector gt uses ground truth instead)", dir.display()))?))
    }

    /// A runner for these flags; `live` prints the episode as it happens.
    pub fn runner<'c>(&self, catalog: &'c Catalog, pool: &'c RendererPool<'c>, detectors: Option<&'c DetectorPool<'c>>, live: bool) -> anyhow::Result<Runner<'c>> {
        super::agent_args::check_policies(std::slice::from_ref(&self.policy))?;
        anyhow::ensure!(self.policy != "rl", "this command runs llm or a rule baseline; evaluate the RL agent with roep eval --policy rl");
        Ok(Runner {
            catalog,
            pool,
            detectors,
            policy: self.policy.clone(),
            llm: self.llm.clone(),
            views: self.views.clone(),
            show: Show { live, preview: !self.no_preview, speak: self.speak },
            stats: Arc::new(LlmStats::default()),
        })
    }
}

/// How an episode is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Show {
    /// Print the reasoning, actions and views as they happen.
    pub live: bool,
    /// Small colour previews of each view in the terminal.
    pub preview: bool,
    /// Read each reasoning step aloud with espeak-ng.
    pub speak: bool,
}

/// Everything one episode needs besides the scene and the question.
pub struct Runner<'c> {
    pub catalog: &'c Catalog,
    pub pool: &'c RendererPool<'c>,
    /// The trained detector; `None` is ground truth from the rendered masks.
    pub detectors: Option<&'c DetectorPool<'c>>,
    pub policy: String,
    pub llm: LlmArgs,
    pub views: PathBuf,
    pub show: Show,
    pub stats: Arc<LlmStats>,
}

impl<'c> Runner<'c> {
    pub fn run(&self, scene: &Scene, question: &Question, prefix: &str, seed: u64) -> anyhow::Result<Trace> {
        let sensing = match self.detectors {
            Some(d) => Sensing::trained(self.pool, d),
            None => Sensing::rendered(GroundTruthDetector::default(), self.pool),
        }
        .seed(seed);
        let mut robot = SimRobot::with_sensing(self.catalog, scene.clone(), sensing).context("setting up the simulated robot")?;
        robot.keep_views(self.views.clone(), prefix.to_string())?;
        let live = self.show.live;
        let mut policy: Box<dyn Policy + Send + 'c> = match self.policy.as_str() {
            "llm" => {
                let p = self.llm.policy(self.catalog, None, self.stats.clone())?;
                if live && self.llm.chain == super::agent_args::ChainArg::Paper {
                    Box::new(p.with_token_sink(|t: &str| {
                        print!("{t}");
                        std::io::stdout().flush().ok();
                    }))
                } else {
                    Box::new(p)
                }
            }
            name => rule_policy(name, self.catalog, None),
        };
        let streams = live && self.policy == "llm" && self.llm.chain == super::agent_args::ChainArg::Paper;
        let mut told = Observed { inner: policy.as_mut(), observer: Told { show: self.show, streams } };
        let mut narrated = Narrated { inner: &mut robot, catalog: self.catalog, show: self.show };
        let trace = run_episode(&mut narrated, &mut told, question, self.catalog, seed)?;
        Ok(trace)
    }
}

/// The robot, printing each move and view.
struct Narrated<'a, 'c> {
    inner: &'a mut SimRobot<'c>,
    catalog: &'c Catalog,
    show: Show,
}

impl Robot for Narrated<'_, '_> {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let obs = self.inner.observe()?;
        if self.show.live {
            let path = obs.image_path.as_deref().unwrap_or("(not saved)");
            println!("  [view from pose {} -> {path}]", obs.pose.index());
            if self.show.preview {
                if let Some(p) = &obs.image_path {
                    preview(Path::new(p));
                }
            }
            println!("Observation: {}", describe(&obs.detections, self.catalog));
        }
        Ok(obs)
    }

    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let r = self.inner.execute(direction)?;
        if self.show.live {
            println!("  [robot: {} -> pose {}]", direction.action_name(), r.pose.index());
        }
        Ok(r)
    }
}

/// Prints (and speaks) each decision's reasoning.
struct Told {
    show: Show,
    /// The reasoning was already printed token by token.
    streams: bool,
}

impl DecisionObserver for Told {
    fn before(&mut self, _view: &EpisodeView) {
        if self.show.live && self.streams {
            print!("Thought: ");
            std::io::stdout().flush().ok();
        }
    }
    fn after(&mut self, _view: &EpisodeView, out: &PolicyOutput) {
        if self.show.live {
            if self.streams {
                println!();
                // The streamed text is the model's; a fallback decision is the runner's own.
                if out.reasoning.starts_with("Fallback") {
                    println!("  [{}]", out.reasoning);
                }
            } else {
                println!("Thought: {}", out.reasoning);
            }
            let action = match out.decision {
                Decision::Rotate(d) => d.action_name().to_string(),
                Decision::Answer(a) => format!("stop_and_predict => {}", if a { "yes" } else { "no" }),
            };
            println!("Action: {action}");
        }
        if self.show.speak {
            speak(&out.reasoning);
        }
    }
}

/// Reads `text` aloud with espeak-ng when it is installed; says once when it is not.
fn speak(text: &str) {
    static WARNED: std::sync::Once = std::sync::Once::new();
    let status = std::process::Command::new("espeak-ng").arg("--").arg(text).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).status();
    if status.is_err() {
        WARNED.call_once(|| eprintln!("--speak: espeak-ng is not installed (apt-get install espeak-ng); reasoning is shown as text only"));
    }
}

/// A 32x16 character preview of a PNG with half-block characters in 24-bit colour.
pub fn preview(path: &Path) {
    if !std::io::stdout().is_terminal() {
        return;
    }
    let Ok((w, h, rgb)) = roep_render::image::read_rgb(path) else { return };
    let (cols, rows) = (32u32, 16u32);
    let at = |x: u32, y: u32| {
        let (sx, sy) = ((x * w / cols).min(w - 1), (y * h / (rows * 2)).min(h - 1));
        let k = ((sy * w + sx) * 3) as usize;
        (rgb[k], rgb[k + 1], rgb[k + 2])
    };
    let mut out = String::new();
    for r in 0..rows {
        out.push_str("  ");
        for c in 0..cols {
            let (t, b) = (at(c, 2 * r), at(c, 2 * r + 1));
            out.push_str(&format!("\x1b[38;2;{};{};{}m\x1b[48;2;{};{};{}m\u{2580}", t.0, t.1, t.2, b.0, b.1, b.2));
        }
        out.push_str("\x1b[0m\n");
    }
    print!("{out}");
}

/// The actions of a trace, in order.
pub fn actions(trace: &Trace) -> Vec<&'static str> {
    trace.steps.iter().map(|s| s.output.decision.action_name()).collect()
}
