//! `roep mcp`: the robot as a Model Context Protocol server (the `roep-mcp` library), on stdio
//! or streamable HTTP.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use roep_mcp::{Agent, CallLog, Gate, Limits, Prompter, Rig, Scenarios, Session, SimRig, Staged, Transport};
use roep_vision::Visibility;

use super::agent_args::{DetectorArgs, PolicyArgs, Senses};
use super::common::Motion;
use super::ros2::NodeArgs;
use super::scene_pick::ScenePick;

/// Serve the robot over the Model Context Protocol: stdio, or streamable HTTP with --http.
///
/// Any MCP client (an agent framework, a chat assistant) can then drive it.
///
/// Tools: ask(question) (roep's agent answers, with its reasoning and views), look() (the
/// view: description, detections with boxes, the image), rotate(direction) (one 30-degree
/// move), status(), reset(scenario | seed, level, index). Resources: the scenarios and the
/// latest episode's trace. Only these exist; arguments are checked against their schemas;
/// an episode has six moves; --confirm holds every motion for a `yes` on this terminal.
///
/// stdio is the MCP channel: roep writes nothing else to stdout (logs go to stderr).
///
/// Examples:
///   roep mcp                                           # stdio, for a client that starts roep
///   roep mcp --http 127.0.0.1:8765                     # streamable HTTP at /mcp
///   roep mcp --policy ideal --detector gt --traces calls.jsonl
///   roep mcp --scenario scenarios/table_a1_2.toml --confirm
///   roep mcp --robot ros2 --domain-id 7 --policy ideal
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Serve streamable HTTP at http://ADDR:PORT/mcp instead of stdio. Use a loopback address
    /// (127.0.0.1): anyone who reaches the port can move the robot. Port 0 takes a free one;
    /// the address is printed on stderr.
    #[arg(long, value_name = "ADDR:PORT")]
    pub http: Option<SocketAddr>,
    /// The robot: `sim` (the simulator, rendered and detected as `roep ask` does) or `ros2`
    /// (a ROS 2 robot over DDS, inside the bridge's limits and e-stop; see the ROS 2 flags).
    #[arg(long, value_enum, default_value = "sim")]
    pub robot: RobotArg,
    /// Every motion (rotate, and each of the agent's moves in ask) waits for `yes` typed on
    /// roep's terminal (/dev/tty; stdin and stdout are the client's).
    #[arg(long)]
    pub confirm: bool,
    /// Append every call, with its arguments and result, to FILE as JSON lines.
    #[arg(long, value_name = "FILE")]
    pub traces: Option<PathBuf>,
    /// The scenario files reset may load by name, served as resources [default: the
    /// repository's scenarios/].
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// Who answers `ask`: llm (see --chain, --backend), rl (see --checkpoint) or a rule
    /// baseline (passive, random, exhaustive, ideal).
    #[arg(long, default_value = "llm")]
    pub policy: String,
    /// The agent's episode seed.
    #[arg(long, default_value_t = 0)]
    pub episode_seed: u64,
    /// Directory for the saved views (the images look and ask return).
    #[arg(long, default_value = "target/roep-views")]
    pub views: PathBuf,
    /// How the simulated robot moves: `drive` (base, LiDAR, locomotion controller) or
    /// `teleport` between the 12 poses.
    #[arg(long, value_enum, default_value = "drive")]
    pub motion: Motion,
    #[command(flatten)]
    pub scene: ScenePick,
    #[command(flatten)]
    pub policies: PolicyArgs,
    #[command(flatten)]
    pub detector: DetectorArgs,
    #[command(flatten, next_help_heading = "ROS 2 (with --robot ros2)")]
    pub node: NodeArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotArg {
    /// The simulator.
    Sim,
    /// A ROS 2 robot over DDS (`roep ros2 sim`, or a real one).
    Ros2,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = roep_sim::Catalog::embedded();
    let scenarios_dir = match &args.scenarios {
        Some(d) => d.clone(),
        None => Scenarios::shipped_dir()?,
    };
    let scenarios = Scenarios::from_dir(&scenarios_dir)?;
    let gate = if args.confirm {
        let tty = Prompter::terminal().context("--confirm asks on roep's terminal, /dev/tty, and none could be opened")?;
        Gate::ask(Box::new(tty))
    } else {
        Gate::open()
    };
    let log = match &args.traces {
        Some(p) => CallLog::append(p)?,
        None => CallLog::none(),
    };
    let stop = super::common::stop_on_signals();
    let transport = args.http.map_or(Transport::Stdio, Transport::Http);
    match args.robot {
        RobotArg::Sim => {
            let detector = args.detector.spec(Visibility::Masks)?;
            // Every view is rendered and kept: look and ask return the images.
            let senses = Senses::new(&detector, catalog, Default::default(), 2, true)?;
            let maker = args.policies.spec(&args.policy)?.prepare(&args.policies.context(catalog, &detector)?)?;
            let picked = args.scene.pick(catalog)?;
            let staged = Staged { scene: picked.scene, title: picked.title, question: picked.question };
            let motion = match args.motion {
                Motion::Teleport => roep_mcp::Motion::Teleport,
                Motion::Drive => roep_mcp::Motion::Drive,
            };
            let rig = SimRig::new(catalog, senses.perception(catalog, 0)?, motion, Some(args.views.clone()), args.episode_seed, staged)
                .context("setting up the simulated robot")?;
            let agent = Agent { catalog, maker, seed: args.episode_seed };
            serve(transport, Box::new(rig), agent, scenarios, gate, log, stop)
        }
        RobotArg::Ros2 => {
            let cfg = args.node.config()?;
            if args.node.print_config {
                print!("{}", toml::to_string_pretty(&cfg).context("writing the config as TOML")?);
                return Ok(());
            }
            // The robot's detections arrive over DDS, as for `roep ros2 agent`: no local detector.
            let mut ctx = roep_agent::policy::BuildContext::new(catalog);
            ctx.llm_cache = args.policies.llm.cache_dir();
            ctx.detector = "the robot's own (its detections arrive over ROS 2)".into();
            let maker = args.policies.spec(&args.policy)?.prepare(&ctx)?;
            let domain = cfg.network.domain_id;
            let mut robot = roep_ros2::Ros2Robot::new(cfg).context("starting the ROS 2 robot node")?;
            robot.set_shutdown(stop.clone());
            eprintln!("roep mcp: the ROS 2 robot on DDS domain {domain}");
            let agent = Agent { catalog, maker, seed: args.episode_seed };
            serve(transport, Box::new(roep_mcp::Ros2Rig::new(robot)), agent, scenarios, gate, log, stop)
        }
    }
}

fn serve(
    transport: Transport,
    rig: Box<dyn Rig + '_>,
    agent: Agent<'_>,
    scenarios: Scenarios,
    gate: Gate<'_>,
    log: CallLog,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> anyhow::Result<()> {
    let (endpoint, inbox) = roep_mcp::start(transport, Limits::default(), stop).context("starting the MCP server")?;
    match endpoint.local_addr() {
        Some(addr) => {
            if !addr.ip().is_loopback() {
                eprintln!("roep mcp: warning: {addr} is not a loopback address; anyone who can reach it can move the robot");
            }
            eprintln!("roep mcp: streamable HTTP on http://{addr}/mcp");
        }
        None => eprintln!("roep mcp: serving MCP on stdio"),
    }
    Session::new(rig, agent, scenarios, gate, log).serve(inbox);
    endpoint.join().context("the MCP server")?;
    Ok(())
}
