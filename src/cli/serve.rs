//! `roep serve`: the robot in a browser. The server is `roep-web`; this module gives it the
//! CLI's own names for policies, backends and detectors (through `roep_web::Agents`), so the
//! page means by `--policy ideal --detector gt` what every command does.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use clap::ValueEnum;
use roep_agent::policy::{PolicySpec, Rules};
use roep_sim::Catalog;
use roep_vision::Visibility;
use roep_web::{Choice, ChoiceNames, Purpose};

use super::agent_args::{BackendArg, ChainArg, DetectorArgs, PolicyArgs, Senses};
use super::common::Motion;

/// Serve the robot in a browser: ask a question and watch it look (camera with the detector's
/// boxes, the table top-down with its path and LiDAR scan, the reasoning as the model writes
/// it, the answer and the truth), step through recorded traces, and run evaluations.
///
/// The page is built into the binary and needs nothing from the network. Every open tab
/// watches the same robot; one question runs at a time.
///
/// Examples:
///   roep serve                                   # then open http://127.0.0.1:8080/
///   roep serve --policy ideal --detector gt      # fast: no model, ground-truth perception
///   roep serve --traces target/roep-traces       # where the trace viewer looks
///   roep serve --bind 0.0.0.0:8080               # reachable from other machines (warns)
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Address and port to listen on; loopback unless you mean to open it (port 0: any free one).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// The policy the page starts with: llm, rl or a rule baseline (passive, random,
    /// exhaustive, ideal).
    #[arg(long, default_value = "llm")]
    pub policy: String,
    #[command(flatten)]
    pub policies: PolicyArgs,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// How the robot moves at first: `drive` (base, LiDAR, locomotion controller) or `teleport`.
    #[arg(long, value_enum, default_value = "drive")]
    pub motion: Motion,
    /// Scenario files offered in the scene picker.
    #[arg(long, value_name = "DIR", default_value = "scenarios")]
    pub scenarios: PathBuf,
    /// Traces files (*.jsonl) offered in the trace viewer; evaluations and questions from the
    /// page write theirs here.
    #[arg(long, value_name = "DIR", default_value = "target/roep-traces")]
    pub traces: PathBuf,
    /// Directory for the saved views.
    #[arg(long, value_name = "DIR", default_value = "target/roep-views")]
    pub views: PathBuf,
    /// Browser tabs watching at once; one more is told to close a tab.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub max_clients: u32,
    /// The largest traces file the trace viewer opens, bytes.
    #[arg(long, value_name = "BYTES", default_value_t = 256 << 20)]
    pub max_trace_bytes: u64,
    /// The most episodes one evaluation from the page may plan.
    #[arg(long, default_value_t = 100_000)]
    pub max_eval_episodes: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let agents = CliAgents {
        policy: args.policy.clone(),
        policies: args.policies.clone(),
        detector: args.detector.clone(),
        motion: match args.motion {
            Motion::Drive => roep_web::Motion::Drive,
            Motion::Teleport => roep_web::Motion::Teleport,
        },
        senses: Mutex::new(HashMap::new()),
    };
    // The flags are the page's first choices: a typo is said now, not on the first question.
    roep_web::Agents::specs(&agents, &roep_web::Agents::defaults(&agents), Purpose::Episode).map_err(anyhow::Error::msg)?;
    agents.detector_spec(&args.detector.detector, Purpose::Episode).map_err(anyhow::Error::msg)?;
    let config = roep_web::ServeConfig {
        bind: args.bind,
        scenarios: args.scenarios.clone(),
        traces: args.traces.clone(),
        views: args.views.clone(),
        limits: roep_web::Limits {
            max_clients: args.max_clients as usize,
            max_trace_bytes: args.max_trace_bytes,
            max_eval_episodes: args.max_eval_episodes,
        },
    };
    let server = roep_web::Server::bind(config, Arc::new(agents))?;
    let addr = server.local_addr();
    println!("roep serve: listening on http://{addr}/ (Ctrl-C stops it)");
    if !addr.ip().is_loopback() {
        eprintln!(
            "warning: {addr} is reachable from other machines. Anyone who reaches it can run the robot and evaluations and read the traces in {}; there is no password. Bind 127.0.0.1 unless you mean this.",
            args.traces.display()
        );
    }
    server.run()?;
    Ok(())
}

/// The CLI's flags as the server's [`roep_web::Agents`]: the page picks policy, backend, chain,
/// detector and motion; every other setting is the flag `roep serve` was given.
struct CliAgents {
    policy: String,
    policies: PolicyArgs,
    detector: DetectorArgs,
    motion: roep_web::Motion,
    /// Perception built once per detector and purpose: loading a detector or starting the
    /// renderer takes longer than an episode with ground truth.
    senses: Mutex<HashMap<(String, bool), Arc<Senses<'static>>>>,
}

fn names<T: ValueEnum>() -> Vec<String> {
    T::value_variants().iter().filter_map(|v| v.to_possible_value()).map(|p| p.get_name().to_string()).collect()
}

fn name_of<T: ValueEnum>(v: &T) -> String {
    v.to_possible_value().map(|p| p.get_name().to_string()).unwrap_or_default()
}

impl CliAgents {
    fn policy_args(&self, choice: &Choice, purpose: Purpose) -> Result<PolicyArgs, String> {
        let mut p = self.policies.clone();
        p.llm.backend = BackendArg::from_str(&choice.backend, true)
            .map_err(|_| format!("unknown backend `{}`: expected one of {}", choice.backend, names::<BackendArg>().join(", ")))?;
        p.llm.chain = ChainArg::from_str(&choice.chain, true)
            .map_err(|_| format!("unknown chain `{}`: expected one of {}", choice.chain, names::<ChainArg>().join(", ")))?;
        if purpose == Purpose::Evaluation {
            // Episodes run on every core: one kernel thread per model, as `roep eval` does.
            p.llm.llm_threads = p.llm.llm_threads.or(Some(1));
        }
        Ok(p)
    }

    fn detector_spec(&self, detector: &str, purpose: Purpose) -> Result<roep_vision::DetectorSpec, String> {
        let mut d = self.detector.clone();
        d.detector = detector.to_string();
        // As `roep ask` and `roep eval` perceive: masks where every view is rendered anyway.
        let visibility = if purpose == Purpose::Episode { Visibility::Masks } else { Visibility::RayCast };
        d.spec(visibility).map_err(|e| format!("{e:#}"))
    }

    fn senses(&self, detector: &str, purpose: Purpose) -> Result<Arc<Senses<'static>>, String> {
        let spec = self.detector_spec(detector, purpose)?;
        let key = (detector.to_string(), purpose == Purpose::Episode);
        let mut cache = self.senses.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(s) = cache.get(&key) {
            return Ok(s.clone());
        }
        let catalog = Catalog::embedded();
        let senses = match purpose {
            Purpose::Episode => Senses::new(&spec, catalog, Default::default(), 2, true),
            Purpose::Evaluation => Senses::new(&spec, catalog, Default::default(), 1, false),
        }
        .map_err(|e| format!("{e:#}"))?;
        let senses = Arc::new(senses);
        cache.insert(key, senses.clone());
        Ok(senses)
    }
}

impl roep_web::Agents for CliAgents {
    fn names(&self) -> ChoiceNames {
        let mut policies: Vec<String> = Rules::default().names().into_iter().map(String::from).collect();
        policies.extend(["rl".to_string(), "llm".to_string()]);
        ChoiceNames {
            policies,
            backends: names::<BackendArg>(),
            chains: names::<ChainArg>(),
            detectors: ["roep", "gt", "owl"].map(String::from).to_vec(),
        }
    }

    fn defaults(&self) -> Choice {
        Choice {
            policy: self.policy.clone(),
            backend: name_of(&self.policies.llm.backend),
            chain: name_of(&self.policies.llm.chain),
            detector: self.detector.detector.clone(),
            motion: self.motion,
        }
    }

    fn specs(&self, choice: &Choice, purpose: Purpose) -> Result<Vec<PolicySpec>, String> {
        self.policy_args(choice, purpose)?.specs(&choice.policy).map_err(|e| format!("{e:#}"))
    }

    fn with_senses(&self, choice: &Choice, purpose: Purpose, seed: u64, run: &mut dyn FnMut(roep_web::Senses<'_>)) -> Result<(), String> {
        let catalog = Catalog::embedded();
        let senses = self.senses(&choice.detector, purpose)?;
        let spec = self.detector_spec(&choice.detector, purpose)?;
        let context = self.policy_args(choice, purpose)?.context(catalog, &spec).map_err(|e| format!("{e:#}"))?;
        let perception = senses.perception(catalog, seed).map_err(|e| format!("{e:#}"))?;
        run(roep_web::Senses { perception, context, renders: senses.renderers.is_some() });
        Ok(())
    }
}
