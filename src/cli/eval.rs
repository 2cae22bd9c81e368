//! `roep eval`: accuracy and moves of a policy per level, like the thesis's table 5.4.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

use roep_agent::eval::{evaluate, EpisodeRecord, LevelResult, Observer, Plan, PolicyReport, RobotFactory, ScenarioResult};
use roep_agent::policy::llm::LlmStatsSnapshot;
use roep_sim::generator::Level;
use roep_sim::{Generator, Scenario};

use super::agent_args::{DetectorArgs, PolicyArgs, Senses};
use super::common::{parse_count, parse_seed, WorldArgs};

/// Evaluate policies on generated levels and scenario files.
///
/// Examples:
///   roep eval --policy ideal --level all --episodes 10000
///   roep eval --policy passive,random,exhaustive,ideal --level L3 --episodes 2000 --json out.json
///   roep eval --policy ideal --scenarios scenarios --level none
///   roep eval --policy llm --chain structured --sizes catalog --level L4 --episodes 1000
///   roep eval --policy llm --chain paper --scenarios scenarios --level none --traces t.jsonl
///   roep eval --policy llm --backend http --base-url http://127.0.0.1:8080 --model smollm2
///   roep eval --policy ideal --detector gt --perception mask --level L4 --episodes 200
///   roep eval --policy ideal --miss-rate 0.1 --confusion-rate 0.05 --level L4
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Policy or comma-separated policies: passive, random, exhaustive, ideal, rl (see
    /// --checkpoint), llm (see --chain, --sizes, --backend).
    #[arg(long, default_value = "ideal")]
    pub policy: String,
    /// Level: L1-1-vis, L2-2-vis, L3-2-occ, L4-overall (or L1..L4), `all`, or `none` for
    /// scenarios only.
    #[arg(long, default_value = "all")]
    pub level: String,
    /// Episodes per level.
    #[arg(long, default_value = "1000", value_parser = parse_count)]
    pub episodes: u64,
    /// Seed of the generated episodes.
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub seed: u64,
    /// Directory of scenario files (*.toml) to run too, e.g. `scenarios`.
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// Write the results as JSON.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Write every episode's trace as JSON lines.
    #[arg(long, value_name = "PATH")]
    pub traces: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// How the robot moves: `teleport` between the 12 poses (the thesis's simulator) or
    /// `drive` with the simulated base, LiDAR and locomotion controller in the loop.
    #[arg(long, value_enum, default_value = "teleport")]
    pub motion: Motion,
    #[command(flatten)]
    pub world: WorldArgs,
    #[command(flatten)]
    pub detector: DetectorArgs,
    #[command(flatten)]
    pub policies: PolicyArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    Teleport,
    Drive,
}

#[derive(Serialize)]
struct PolicyJson {
    policy: String,
    levels: Vec<LevelResult>,
    scenarios: Vec<ScenarioSummary>,
    /// LLM counters per level (and `scenarios`), for `--policy llm`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    llm: Vec<(String, LlmStatsSnapshot)>,
}

#[derive(Serialize)]
struct ScenarioSummary {
    file: String,
    correct: bool,
    moves: usize,
    answer: &'static str,
    truth: &'static str,
}

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

pub fn parse_levels(s: &str) -> anyhow::Result<Vec<Level>> {
    match s {
        "all" => Ok(Level::ALL.to_vec()),
        "none" => Ok(Vec::new()),
        _ => s.split(',').map(|l| l.trim().parse::<Level>().map_err(anyhow::Error::msg)).collect(),
    }
}

/// The progress bar and the traces file, fed by the evaluation as it goes.
struct Progress {
    bar: ProgressBar,
    traces: Option<std::io::BufWriter<std::fs::File>>,
}

impl Observer for Progress {
    fn set(&self, policy: &str, set: &str) {
        self.bar.set_message(format!("{policy} {set}"));
    }
    fn episode(&self) {
        self.bar.inc(1);
    }
    fn level(&mut self, records: &[EpisodeRecord]) -> std::io::Result<()> {
        match self.traces.as_mut() {
            Some(w) => write_lines(w, records),
            None => Ok(()),
        }
    }
    fn scenario(&mut self, result: &ScenarioResult) -> std::io::Result<()> {
        match self.traces.as_mut() {
            Some(w) => write_lines(w, std::slice::from_ref(result)),
            None => Ok(()),
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = args.world.catalog()?;
    let config = args.world.generator_config(catalog)?;
    let thresholds = config.thresholds;
    let levels = parse_levels(&args.level)?;
    let detector = args.detector.spec(roep_vision::Visibility::RayCast)?;
    let plan = Plan {
        policies: args.policies.specs(&args.policy)?,
        levels,
        episodes: args.episodes,
        seed: args.seed,
        scenarios: match &args.scenarios {
            Some(dir) => Scenario::load_dir(dir, catalog).with_context(|| format!("loading scenarios from {}", dir.display()))?,
            None => Vec::new(),
        },
    };
    if plan.levels.is_empty() && plan.scenarios.is_empty() {
        bail!("nothing to evaluate: --level none needs --scenarios DIR");
    }
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t.max(1)).build_global().ok();
    }
    let ctx = args.policies.context(catalog, &detector)?;
    let generator = Generator::new(catalog, config);
    // Episodes run on every core, one inference thread each.
    let senses = Senses::new(&detector, catalog, thresholds, 1, false)?;
    let perception = senses.perception(catalog, args.seed)?;
    let robot: Box<RobotFactory> = match args.motion {
        Motion::Teleport => Box::new(roep_agent::eval::sim_robot(catalog, perception)),
        Motion::Drive => Box::new(
            roep_agent::drive_robot::drive_robot(catalog, perception, roep_agent::locomotion::DriveConfig::jittered(), args.seed)
                .context("configuring the drive simulation")?,
        ),
    };
    let traces = match &args.traces {
        Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)),
        None => None,
    };
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(plan.total()) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:24} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut progress = Progress { bar, traces };
    let (reports, outcome) = evaluate(&plan, &ctx, &generator, robot.as_ref(), &mut progress);
    progress.bar.finish_and_clear();
    if outcome.is_err() {
        eprintln!("the evaluation stopped early; what finished follows (and is in --json and --traces)");
    }
    print_table(&reports, args.episodes, args.seed, &args.world, args.motion, &detector.describe());
    if let Some(path) = &args.json {
        let json: Vec<PolicyJson> = reports
            .iter()
            .map(|r| PolicyJson {
                policy: r.name.clone(),
                levels: r.levels.clone(),
                llm: r.llm.clone(),
                scenarios: r
                    .scenarios
                    .iter()
                    .map(|r| ScenarioSummary {
                        file: r.file.clone(),
                        correct: r.correct,
                        moves: r.moves,
                        answer: yes_no(r.answer),
                        truth: yes_no(r.truth),
                    })
                    .collect(),
            })
            .collect();
        let text = if json.len() == 1 { serde_json::to_string_pretty(&json[0])? } else { serde_json::to_string_pretty(&json)? };
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(mut w) = progress.traces {
        w.flush()?;
    }
    Ok(outcome?)
}

fn write_lines<T: Serialize>(w: &mut impl Write, items: &[T]) -> std::io::Result<()> {
    for r in items {
        serde_json::to_writer(&mut *w, r)?;
        writeln!(w)?;
    }
    Ok(())
}

fn print_table(reports: &[PolicyReport], episodes: u64, seed: u64, world: &WorldArgs, motion: Motion, perception: &str) {
    if reports.iter().any(|r| !r.levels.is_empty()) {
        println!(
            "Accuracy (95% interval) and mean moves; {episodes} episodes per level, seed {seed}, objects {:?}, {perception}, {} motion",
            world.objects,
            format!("{motion:?}").to_lowercase()
        );
        let mut header = format!("| {:<11} |", "Test data");
        let mut rule = format!("|{}|", "-".repeat(13));
        for r in reports {
            header += &format!(" {:^30} |", r.name);
            rule += &format!("{}|", "-".repeat(32));
        }
        println!("{header}\n{rule}");
        let n_levels = reports[0].levels.len();
        for i in 0..n_levels {
            let mut row = format!("| {:<11} |", reports[0].levels[i].level.name());
            for rep in reports {
                // A run that stopped early leaves its last policy with fewer levels.
                let Some(r) = rep.levels.get(i) else {
                    row += &format!(" {:^30} |", "not run");
                    continue;
                };
                row += &format!(
                    " {:>6.2}% [{:>5.1}, {:>5.1}] {:>4.2} mv |",
                    100.0 * r.accuracy,
                    100.0 * r.ci95[0],
                    100.0 * r.ci95[1],
                    r.mean_moves
                );
            }
            println!("{row}");
        }
    }
    for rep in reports {
        if rep.llm.is_empty() {
            continue;
        }
        println!("\nLLM calls, policy {}:", rep.name);
        println!("| {:<11} | decisions | completions | scorings | invalid | fallbacks | ms/decision | tokens/s |", "set");
        println!("|-------------|-----------|-------------|----------|---------|-----------|-------------|----------|");
        for (set, st) in &rep.llm {
            println!(
                "| {:<11} | {:>9} | {:>11} | {:>8} | {:>6.1}% | {:>9} | {:>11.1} | {:>8.1} |",
                set,
                st.decisions,
                st.completions,
                st.scorings,
                100.0 * st.invalid_rate(),
                st.fallbacks,
                st.ms_per_decision(),
                st.tokens_per_second()
            );
        }
    }
    for rep in reports {
        if rep.scenarios.is_empty() {
            continue;
        }
        let p = &rep.name;
        println!("\nScenarios, policy {p}:");
        for r in &rep.scenarios {
            let actions: Vec<&str> = r.trace.steps.iter().map(|s| s.output.decision.action_name()).collect();
            println!(
                "  {} {:<26} \"{}\" -> {} (truth {}), {} move(s): {}",
                if r.correct { "ok  " } else { "MISS" },
                std::path::Path::new(&r.file).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                r.question,
                yes_no(r.answer),
                yes_no(r.truth),
                r.moves,
                actions.join(" -> ")
            );
        }
    }
}
