//! One episode told as it happens, for `roep ask`, `roep chat` and the demo: the reasoning as
//! it streams, each action, each view (saved PNG and a small terminal preview) and the answer.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use roep_agent::locomotion::DriveConfig;
use roep_agent::perception::Perception;
use roep_agent::policy::{Decision, DecisionObserver, EpisodeView, Observed, PolicyMaker, PolicyOutput, Question};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::{run_episode, DriveRobot, SimRobot, Trace};
use roep_sim::world::Direction;
use roep_sim::{Catalog, Scene};
use roep_vision::{describe, Visibility};

use super::agent_args::{DetectorArgs, PolicyArgs, Senses};
use super::common::Motion;

/// The flags of the interactive commands (`ask`, `chat`).
#[derive(clap::Args, Debug, Clone)]
pub struct SessionArgs {
    /// Who decides: llm (see --chain, --backend), rl (see --checkpoint) or a rule baseline
    /// (passive, random, exhaustive, ideal).
    #[arg(long, default_value = "llm")]
    pub policy: String,
    #[command(flatten)]
    pub policies: PolicyArgs,
    /// Directory for the saved views.
    #[arg(long, default_value = "target/roep-views")]
    pub views: PathBuf,
    /// No terminal previews of the views.
    #[arg(long)]
    pub no_preview: bool,
    /// Read the reasoning aloud with espeak-ng.
    #[arg(long)]
    pub speak: bool,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// How the robot moves: `drive` with the base, LiDAR and locomotion controller (each view
    /// taken from where the base really ended up, the drive's accuracy printed per move) or
    /// `teleport` between the 12 poses.
    #[arg(long, value_enum, default_value = "drive")]
    pub motion: Motion,
    /// Record the episode(s) to this MCAP file for Foxglove and ROS 2 tools: camera, depth,
    /// detections, LiDAR, odometry, commands, TF, and the question, prompts, replies and
    /// decisions (docs/viewer.md). `roep replay FILE.mcap` re-runs it.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Write each episode to this file as one JSON line, as `roep eval --traces` writes them
    /// (`ask`: the one episode; `chat`: a line per question, written as it is answered).
    /// `roep replay FILE` re-runs them and `roep serve`'s trace viewer steps through them. An
    /// existing file is replaced.
    #[arg(long, value_name = "FILE.jsonl")]
    pub traces: Option<PathBuf>,
}

impl SessionArgs {
    /// The renderer (every view is rendered and saved) and the detector these flags name.
    pub fn senses<'c>(&self, catalog: &'c Catalog) -> anyhow::Result<Senses<'c>> {
        let spec = self.detector.spec(Visibility::Masks)?;
        Senses::new(&spec, catalog, Default::default(), 2, true)
    }

    /// A runner for these flags; `live` prints the episode as it happens.
    pub fn runner<'c>(&self, catalog: &'c Catalog, senses: &'c Senses<'_>, live: bool) -> anyhow::Result<Runner<'c>> {
        let detector = self.detector.spec(Visibility::Masks)?;
        let spec = self.policies.spec(&self.policy)?;
        let maker = spec.prepare(&self.policies.context(catalog, &detector)?)?;
        Ok(Runner {
            catalog,
            perception: senses.perception(catalog, 0)?.capture(self.record.is_some()),
            maker,
            views: self.views.clone(),
            show: Show { live, preview: !self.no_preview, speak: self.speak },
            motion: self.motion,
        })
    }
}

/// Opens a `--record` file.
pub fn open_recording(path: &Path) -> anyhow::Result<roep_record::EpisodeRecorder> {
    let r = roep_record::Recorder::create(path).with_context(|| format!("opening the recording {}", path.display()))?;
    Ok(roep_record::EpisodeRecorder::new(r))
}

/// Whether the object `question` asks about is in `scene` (`None` for a question without a
/// catalog object).
pub fn scene_truth(catalog: &Catalog, scene: &Scene, question: &Question) -> Option<roep_agent::Answer> {
    let t = question.target(catalog)?;
    Some(roep_agent::Answer::from_sightings(question.asks(), scene.objects.iter().filter(|o| o.id == t.id).count()))
}

/// One line of a `--traces` file: with a known truth, the record `roep eval` writes for a
/// scenario (`source` its file or the generated scene's name), so that `roep replay` checks the
/// answer too; else the bare trace. The trace's recorded data (frames, ticks) is left out.
pub fn trace_line(
    source: &str,
    picked: &super::scene_pick::Picked,
    question: &Question,
    truth: Option<roep_agent::Answer>,
    trace: &roep_agent::Trace,
) -> anyhow::Result<String> {
    let mut trace = trace.clone();
    trace.drop_recorded_data();
    Ok(match truth {
        Some(truth) => serde_json::to_string(&roep_agent::eval::ScenarioResult {
            file: source.to_string(),
            title: picked.title.clone(),
            question: question.text.clone(),
            truth,
            answer: trace.answer,
            correct: trace.answer == truth,
            moves: trace.moves,
            trace,
            scene: None,
        })?,
        None => serde_json::to_string(&trace)?,
    })
}

/// Closes a `--record` file and says what it holds.
pub fn finish_recording(rec: roep_record::EpisodeRecorder, path: &Path, quiet: bool) -> anyhow::Result<()> {
    let episodes = rec.episodes();
    let w = rec.finish().with_context(|| format!("finishing the recording {}", path.display()))?;
    if !quiet {
        println!("Recorded {episodes} episode(s), {} messages on {} topics, to {}", w.messages, w.channels, path.display());
    }
    Ok(())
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
    pub perception: Perception<'c>,
    pub maker: PolicyMaker<'c>,
    pub views: PathBuf,
    pub show: Show,
    pub motion: Motion,
}

impl<'c> Runner<'c> {
    /// One episode (each move's report is in its `move_reports`).
    pub fn run(&self, scene: &Scene, question: &Question, prefix: &str, seed: u64) -> anyhow::Result<Trace> {
        let perception = self.perception.clone().seed(seed);
        let mut robot: Box<dyn Robot + 'c> = match self.motion {
            Motion::Teleport => {
                let mut r = SimRobot::new(self.catalog, scene.clone(), &perception).context("setting up the simulated robot")?;
                r.keep_views(self.views.clone(), prefix.to_string())?;
                Box::new(r)
            }
            Motion::Drive => {
                let mut r = DriveRobot::new(self.catalog, scene.clone(), &perception, DriveConfig::default(), seed ^ scene.fingerprint())
                    .context("setting up the driving robot")?;
                r.keep_views(self.views.clone(), prefix.to_string())?;
                Box::new(r)
            }
        };
        let mut policy = self.maker.build()?;
        let mut told = Observed { inner: policy.as_mut(), observer: Told { show: self.show, streamed: false } };
        let mut narrated = Narrated { inner: robot.as_mut(), catalog: self.catalog, show: self.show };
        Ok(run_episode(&mut narrated, &mut told, question, self.catalog, seed)?)
    }
}

/// The robot, printing each move and view.
struct Narrated<'a, 'c> {
    inner: &'a mut (dyn Robot + 'c),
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
            match r.accuracy {
                Some(a) => println!(
                    "  [robot: {} -> pose {}, driven in {:.1} s; arc {:+.2} deg, radius {:+.1} cm, heading {:+.2} deg off]",
                    direction.action_name(),
                    r.pose.index(),
                    r.seconds,
                    a.arc_error_deg,
                    100.0 * a.radius_error_m,
                    a.heading_error_deg
                ),
                None => println!("  [robot: {} -> pose {}]", direction.action_name(), r.pose.index()),
            }
        }
        Ok(r)
    }
}

/// Prints (and speaks) each decision's reasoning: as the model writes it when the policy
/// generates text, else when the decision is taken.
struct Told {
    show: Show,
    /// This decision's reasoning was printed piece by piece.
    streamed: bool,
}

impl DecisionObserver for Told {
    fn before(&mut self, _view: &EpisodeView) {
        self.streamed = false;
    }
    fn text(&mut self, piece: &str) {
        if self.show.live {
            if !self.streamed {
                print!("Thought: ");
            }
            print!("{piece}");
            std::io::stdout().flush().ok();
        }
        self.streamed = true;
    }
    fn after(&mut self, _view: &EpisodeView, out: &PolicyOutput) {
        if self.show.live {
            if self.streamed {
                println!();
                // The streamed text is the model's; a fallback decision is the runner's own.
                if out.reasoning.starts_with("Fallback") {
                    println!("  [{}]", out.reasoning);
                }
            } else {
                println!("Thought: {}", out.reasoning);
            }
            // A constrained reply streamed its own action line; say it once.
            if !(self.streamed && out.reasoning.contains("\nAction: ")) {
                let action = match out.decision {
                    Decision::Rotate(d) => d.action_name().to_string(),
                    Decision::Answer(a) => format!("stop_and_predict => {a}"),
                };
                println!("Action: {action}");
            }
        }
        if self.show.speak {
            speak(&out.reasoning);
        }
    }
}

/// Reads `text` aloud with espeak-ng when it is installed; says once when it is not.
fn speak(text: &str) {
    static WARNED: std::sync::Once = std::sync::Once::new();
    let status = std::process::Command::new("espeak-ng")
        .arg("--")
        .arg(text)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status();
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
