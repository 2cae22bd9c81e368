//! `roep ros2`: the agent and the simulator as ROS 2 nodes over DDS (ros2-client, no ROS
//! installation needed). DDS stays on loopback unless told otherwise.

use std::net::IpAddr;
use std::path::PathBuf;

use anyhow::{bail, Context};
use roep_agent::policy::Question;
use roep_render::{Backend, PreparedScene, RenderOptions, Renderer};
use roep_ros2::{AgentNode, AskClient, ImageSource, Ros2Config, SchematicImage, SimNode, SimOptions, SimScene};
use roep_sim::world::{Camera, CameraModel};
use roep_sim::{Catalog, Generator, Level, Scenario};
use roep_vision::{Detection, RayCastPerception};

use super::common::{parse_seed, WorldArgs};

/// Run roep as ROS 2 nodes: the agent for a real (or simulated) robot, or the simulator as a
/// ROS 2 robot.
///
/// Examples:
///   roep ros2 sim --scenario scenarios/table_a1_2.toml
///   roep ros2 agent --policy ideal
///   roep ros2 agent --interface 192.168.1.20 --domain-id 7 --remap reasoning:=/speech
///   roep ros2 agent --config pepper.toml --print-config
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    #[command(subcommand)]
    pub command: Ros2Command,
}

#[derive(clap::Subcommand, Debug)]
pub enum Ros2Command {
    Agent(AgentArgs),
    Sim(SimArgs),
    Ask(AskArgs),
}

/// Ask the running agent a question over ROS 2; print its reasoning as it comes and the answer.
///
/// Examples:
///   roep ros2 ask "Is there an eraser on the table?"
///   roep ros2 ask "Is there a mug on the table?" --domain-id 7 --timeout 60
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct AskArgs {
    #[command(flatten)]
    pub node: NodeArgs,
    /// The question, e.g. "Is there a mug on the table?"
    pub question: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout: f64,
}

/// Network, topics, limits and timeouts: a config file, then these flags on top.
#[derive(clap::Args, Debug, Clone)]
pub struct NodeArgs {
    /// TOML config (sections network, topics, qos, rates, safety, limits; see docs/ros2.md).
    #[arg(long, value_name = "TOML")]
    pub config: Option<PathBuf>,
    /// DDS domain id (ROS_DOMAIN_ID); defaults to $ROS_DOMAIN_ID, else the config's, else 0.
    #[arg(long, value_name = "0..232")]
    pub domain_id: Option<u16>,
    /// The local IPv4 address DDS binds its sockets to and talks on. Default: 127.0.0.1 only.
    #[arg(long = "interface", value_name = "IP")]
    pub interface: Option<IpAddr>,
    /// Use every network interface (to reach a robot on the LAN).
    #[arg(long, conflicts_with = "interface")]
    pub all_interfaces: bool,
    /// Rename a topic, ROS style: KEY:=TOPIC, e.g. scan:=/base_scan (repeatable). Keys: image,
    /// scan, odom, cmd_vel, detections, question, answer, reasoning, status, estop, ground_truth.
    #[arg(long = "remap", value_name = "KEY:=TOPIC")]
    pub remaps: Vec<String>,
    /// Planar speed limit, m/s.
    #[arg(long)]
    pub max_linear: Option<f64>,
    /// Yaw rate limit, rad/s.
    #[arg(long)]
    pub max_angular: Option<f64>,
    /// Print the effective config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
}

impl NodeArgs {
    pub fn config(&self) -> anyhow::Result<Ros2Config> {
        let mut c = match &self.config {
            Some(p) => Ros2Config::load(p).with_context(|| format!("loading the ROS 2 config {}", p.display()))?,
            None => Ros2Config::default(),
        };
        if let Ok(v) = std::env::var("ROS_DOMAIN_ID") {
            if !v.trim().is_empty() {
                c.network.domain_id = v.trim().parse().with_context(|| format!("ROS_DOMAIN_ID=`{v}` is not a domain id (0..232)"))?;
            }
        }
        if let Some(d) = self.domain_id {
            c.network.domain_id = d;
        }
        if self.all_interfaces {
            c.network.interfaces.clear();
        } else if let Some(ip) = self.interface {
            c.network.interfaces = vec![ip];
        }
        for r in &self.remaps {
            c.topics.remap(r)?;
        }
        if let Some(v) = self.max_linear {
            c.limits.max_linear = v;
        }
        if let Some(v) = self.max_angular {
            c.limits.max_angular = v;
        }
        c.validate().context("checking the ROS 2 config")?;
        Ok(c)
    }
}

/// The agent as a ROS 2 node: answers questions from the question topic by driving the robot.
///
/// Subscribes to the camera image's detections, /scan, /odom, the question (std_msgs/String)
/// and the e-stop (std_msgs/Bool); publishes /cmd_vel, the answer (`yes`/`no`), the reasoning
/// text (for text-to-speech) and a JSON status.
///
/// Examples:
///   roep ros2 agent
///   roep ros2 agent --policy exhaustive --questions 1
///   roep ros2 agent --policy llm --chain structured --sizes hint
///   roep ros2 agent --all-interfaces --domain-id 3 --remap scan:=/laser --remap reasoning:=/speech
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct AgentArgs {
    #[command(flatten)]
    pub node: NodeArgs,
    /// Policy: passive, random, exhaustive, ideal, rl (see --checkpoint) or llm (see --chain,
    /// --sizes, --backend).
    #[arg(long, default_value = "ideal")]
    pub policy: String,
    #[command(flatten)]
    pub policies: super::agent_args::PolicyArgs,
    /// Exit after this many questions (default: run until interrupted).
    #[arg(long)]
    pub questions: Option<u64>,
    /// Seed of stochastic policies; episode k uses seed + k.
    #[arg(long, default_value = "0", value_parser = parse_seed)]
    pub seed: u64,
    /// Use a catalog file instead of the embedded one.
    #[arg(long, value_name = "TOML")]
    pub catalog: Option<PathBuf>,
    /// Record each answered question's episode to this MCAP file as it ends (detections,
    /// scans, the question, prompts, replies, decisions and answer; docs/viewer.md).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
}

/// The simulator as a ROS 2 robot: publishes image, scan, odometry, detections and the ground
/// truth; drives its base from /cmd_vel.
///
/// The scene is the generator's sample (--seed, --level, --index) or a scenario file.
///
/// Examples:
///   roep ros2 sim --scenario scenarios/table_a1_2.toml
///   roep ros2 sim --seed 3 --level L3 --index 0 --image render
///   roep ros2 sim --scenario scenarios/table_a1_1.toml --domain-id 9 --duration 60
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct SimArgs {
    #[command(flatten)]
    pub node: NodeArgs,
    /// Generator seed; also seeds the base's slip, the LiDAR noise and the start perturbation.
    #[arg(long, default_value = "0", value_parser = parse_seed)]
    pub seed: u64,
    /// Level of the generated scene: L1, L2, L3 or L4.
    #[arg(long, default_value = "L3")]
    pub level: String,
    /// Index of the sample within (seed, level).
    #[arg(long, default_value_t = 0)]
    pub index: u64,
    /// A scenario (TOML) instead of a generated scene.
    #[arg(long, conflicts_with_all = ["level", "index"])]
    pub scenario: Option<PathBuf>,
    /// Start exactly on pose 0 instead of within 5 cm / 5 degrees of it.
    #[arg(long)]
    pub no_jitter: bool,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Stop after this many simulated seconds (default: run until interrupted).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Camera image: `schematic` (ground-truth boxes on grey, cheap) or `render` (roep-render).
    #[arg(long, default_value = "schematic", value_parser = ["schematic", "render"])]
    pub image: String,
    /// Graphics backend for --image render: auto, vulkan or gl.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    #[command(flatten)]
    pub world: WorldArgs,
    /// Record what the node publishes (odometry, TF, scans, images, detections) and the
    /// commands it receives to this MCAP file, on the simulated clock (docs/viewer.md).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Ros2Command::Agent(a) => run_agent(a),
        Ros2Command::Sim(a) => run_sim(a),
        Ros2Command::Ask(a) => run_ask(a),
    }
}

fn print_config(c: &Ros2Config) -> anyhow::Result<()> {
    print!("{}", toml::to_string_pretty(c).context("writing the config as TOML")?);
    Ok(())
}

fn run_agent(args: AgentArgs) -> anyhow::Result<()> {
    let cfg = args.node.config()?;
    if args.node.print_config {
        return print_config(&cfg);
    }
    let catalog: &'static Catalog = match &args.catalog {
        None => Catalog::embedded(),
        Some(p) => Box::leak(Box::new(Catalog::load(p).with_context(|| format!("loading the catalog {}", p.display()))?)),
    };
    // The robot's detections arrive over DDS; no local detector is involved.
    let mut ctx = roep_agent::policy::BuildContext::new(catalog);
    ctx.llm_cache = args.policies.llm.cache_dir();
    ctx.detector = "the robot's own (its detections arrive over ROS 2)".into();
    let policy = args.policies.spec(&args.policy)?.prepare(&ctx)?.build()?;
    let (domain, topics) = (cfg.network.domain_id, cfg.topics.clone());
    let mut agent = AgentNode::new(cfg, policy, catalog, args.seed).context("starting the ROS 2 agent node")?;
    let recording = match &args.record {
        Some(path) => Some(std::rc::Rc::new(std::cell::RefCell::new((super::narrate::open_recording(path)?, None::<anyhow::Error>)))),
        None => None,
    };
    if let Some(rec) = &recording {
        let rec = rec.clone();
        let mut asked = 0u64;
        agent.on_outcome(Box::new(move |o| {
            asked += 1;
            if let Ok(trace) = &o.result {
                let mut r = rec.borrow_mut();
                let (out, error) = &mut *r;
                if error.is_none() {
                    // The agent node sees only what arrives over DDS: no scene to draw.
                    let info = roep_record::EpisodeInfo { label: format!("question {asked}"), truth: None, scene: None };
                    if let Err(e) = out.add(trace, &info) {
                        *error = Some(e.into());
                    }
                }
            }
        }));
    }
    eprintln!(
        "roep agent on DDS domain {domain}: ask on {} (std_msgs/String), answers on {}, reasoning on {}",
        topics.question, topics.answer, topics.reasoning
    );
    let outcomes = agent.run(super::common::stop_on_signals(), args.questions);
    drop(agent);
    if let (Some(rec), Some(path)) = (recording, &args.record) {
        let (out, error) = std::rc::Rc::try_unwrap(rec).map_err(|_| anyhow::anyhow!("the recording is still in use"))?.into_inner();
        if let Some(e) = error {
            return Err(e.context(format!("recording to {}", path.display())));
        }
        super::narrate::finish_recording(out, path, false)?;
    }
    for o in &outcomes {
        match &o.result {
            Ok(t) => println!("{}\t{}\t{} moves", o.question, t.answer, t.moves),
            Err(e) => println!("{}\tfailed: {e}", o.question),
        }
    }
    if args.questions.is_some_and(|n| outcomes.iter().filter(|o| o.result.is_ok()).count() as u64 != n) {
        bail!("{} of {} questions were not answered", outcomes.iter().filter(|o| o.result.is_err()).count(), outcomes.len());
    }
    Ok(())
}

/// The renderer's view, at the camera's size.
struct RenderedImage {
    renderer: Renderer,
    scene: PreparedScene,
}

impl ImageSource for RenderedImage {
    fn render(&mut self, camera: &Camera, _: &[Detection]) -> Result<Vec<u8>, String> {
        self.renderer.render(&self.scene, camera).map(|f| f.rgb).map_err(|e| e.to_string())
    }
}

fn run_sim(args: SimArgs) -> anyhow::Result<()> {
    let cfg = args.node.config()?;
    if args.node.print_config {
        return print_config(&cfg);
    }
    let catalog = args.world.catalog()?;
    let thresholds = args.world.thresholds()?;
    let scene = match &args.scenario {
        Some(path) => {
            let s = Scenario::load(path, catalog).with_context(|| format!("loading scenario {}", path.display()))?;
            SimScene { scene: s.scene, source: path.display().to_string(), question: Some(s.question), answer: Some(s.truth) }
        }
        None => {
            let level: Level = args.level.parse().map_err(anyhow::Error::msg)?;
            let g = Generator::new(catalog, args.world.generator_config(catalog, &[level])?);
            let s = g.sample(args.seed, level, args.index);
            let q = Question::about(catalog.get(s.query));
            SimScene {
                scene: s.scene,
                source: format!("seed {} {} #{}", args.seed, level.name(), args.index),
                question: Some(q.text),
                answer: Some(s.truth),
            }
        }
    };
    if let Some(d) = args.duration {
        anyhow::ensure!(d > 0.0 && d.is_finite(), "--duration must be a positive number of seconds");
    }
    let camera = CameraModel::default();
    let image: Box<dyn ImageSource> = match args.image.as_str() {
        "render" => {
            let backend: Backend = args.backend.parse().map_err(anyhow::Error::msg)?;
            let renderer = Renderer::new(catalog, &RenderOptions { backend })
                .context("starting the renderer (use --image schematic to run without one)")?;
            let prepared = renderer.prepare(&scene.scene).context("preparing the scene for rendering")?;
            Box::new(RenderedImage { renderer, scene: prepared })
        }
        _ => Box::new(SchematicImage),
    };
    let opts = SimOptions { seed: args.seed, jitter: !args.no_jitter, time_scale: args.time_scale, duration: args.duration, camera };
    let (domain, question, source) = (cfg.network.domain_id, scene.question.clone(), scene.source.clone());
    let markers = roep_record::SceneMarkers::new(catalog, &scene.scene);
    let mut sim =
        SimNode::new(cfg, catalog, scene, opts, RayCastPerception::new(thresholds), image).context("starting the ROS 2 simulator node")?;
    eprintln!("roep sim on DDS domain {domain}: {source}; its question: {}", question.unwrap_or_default());
    let recording = match &args.record {
        Some(path) => {
            let r = roep_record::Recorder::create(path).with_context(|| format!("opening the recording {}", path.display()))?;
            let mut node_rec = roep_record::NodeRecorder::new(r);
            // The simulated clock starts at 0, where the table is drawn once.
            node_rec.scene(0.0, &markers);
            let rec = std::rc::Rc::new(std::cell::RefCell::new(node_rec));
            let tap = rec.clone();
            sim.tap(Box::new(move |t, m| tap.borrow_mut().message(t, m)));
            Some(rec)
        }
        None => None,
    };
    let stats = sim.run(&super::common::stop_on_signals());
    drop(sim);
    if let (Some(rec), Some(path)) = (recording, &args.record) {
        let rec = std::rc::Rc::try_unwrap(rec).map_err(|_| anyhow::anyhow!("the recording is still in use"))?.into_inner();
        let w = rec.finish().with_context(|| format!("recording to {}", path.display()))?;
        eprintln!("recorded {} messages on {} topics to {}", w.messages, w.channels, path.display());
    }
    eprintln!("{}", serde_json::to_string(&stats).unwrap_or_default());
    Ok(())
}

fn run_ask(args: AskArgs) -> anyhow::Result<()> {
    let cfg = args.node.config()?;
    if args.node.print_config {
        return print_config(&cfg);
    }
    anyhow::ensure!(args.timeout > 0.0 && args.timeout.is_finite(), "--timeout must be a positive number of seconds");
    let mut client = AskClient::new(&cfg).context("starting the ROS 2 client node")?;
    let reply = client.ask(&args.question, std::time::Duration::from_secs_f64(args.timeout)).with_context(|| {
        format!("asking on {} (is `roep ros2 agent` running on domain {}?)", cfg.topics.question, cfg.network.domain_id)
    })?;
    for r in &reply.reasoning {
        println!("{r}");
    }
    match (&reply.answer, &reply.error) {
        (Some(a), _) => println!("answer: {a} ({:.1} s)", reply.seconds),
        (None, Some(e)) => bail!("the agent could not answer: {e}"),
        (None, None) => bail!("no answer"),
    }
    Ok(())
}
