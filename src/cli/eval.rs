//! `roep eval`: accuracy and moves of a policy per level, like the thesis's table 5.4.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

use std::sync::Arc;

use roep_agent::eval::{run_level, run_scenario, sensing_robot, EpisodeRecord, LevelResult, ScenarioResult};
use roep_agent::llm::{LlmStats, LlmStatsSnapshot};
use roep_agent::policy::Policy;
use roep_sim::generator::Level;
use roep_sim::{Generator, Scenario};

use super::agent_args::{check_policies, rule_policy, LlmArgs, PerceptionArgs, Unavailable};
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
    /// With `--policy rl`: the checkpoint directory (default: the shipped
    /// agent/models/rl-detections). A `pixels` checkpoint (roep train --obs pixels) reads the
    /// trained detector's features of the rendered view and needs the detector it was trained with.
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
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
    pub perception: PerceptionArgs,
    #[command(flatten)]
    pub llm: LlmArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    Teleport,
    Drive,
}

#[derive(Serialize)]
struct PolicyReport {
    policy: String,
    levels: Vec<LevelResult>,
    scenarios: Vec<ScenarioSummary>,
    /// LLM counters per level (and `scenarios`), for `--policy llm`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    llm: Vec<(String, LlmStatsSnapshot)>,
}

/// One policy's results.
struct Report {
    name: String,
    levels: Vec<LevelResult>,
    scenarios: Vec<ScenarioResult>,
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = args.world.catalog()?;
    let config = args.world.generator_config(catalog)?;
    let thresholds = config.thresholds;
    let levels = parse_levels(&args.level)?;
    let policies: Vec<String> = args.policy.split(',').map(|p| p.trim().to_string()).collect();
    check_policies(&policies)?;
    let rl_model = match policies.iter().any(|p| p == "rl") {
        true => {
            let dir = args.checkpoint.clone().unwrap_or_else(roep_agent::rl::default_checkpoint_dir);
            let (model, ck) = roep_agent::rl::checkpoint::load(&dir, catalog).with_context(|| format!("loading the RL checkpoint {}", dir.display()))?;
            if ck.obs == roep_agent::rl::ObsKind::Pixels {
                match args.perception.choice()? {
                    super::agent_args::DetectorChoice::Trained(det) => ck.check_detector(&det).with_context(|| format!("checking {}", dir.display()))?,
                    super::agent_args::DetectorChoice::GroundTruth(_) => {
                        bail!("{} reads the trained detector's features of rendered views; it cannot run with --detector gt", dir.display())
                    }
                }
            }
            Some(model)
        }
        false => None,
    };
    if policies.iter().any(|p| p == "llm") && args.llm.needs_model() {
        // Load once here so that a missing model or server is one clear error, not one per worker.
        args.llm.backend()?;
    }
    let llm_stats = Arc::new(LlmStats::default());
    let make = |name: &str, max_objects: Option<usize>| -> Box<dyn Policy + Send + '_> {
        match (name, &rl_model) {
            ("rl", Some(m)) => Box::new(roep_agent::rl::RlPolicy::new(catalog, m.clone())),
            ("llm", _) => match args.llm.policy(catalog, max_objects, llm_stats.clone()) {
                Ok(p) => Box::new(p),
                Err(e) => Box::new(Unavailable(format!("{e:#}"))),
            },
            _ => rule_policy(name, catalog, max_objects),
        }
    };
    let scenarios = match &args.scenarios {
        Some(dir) => Scenario::load_dir(dir, catalog).with_context(|| format!("loading scenarios from {}", dir.display()))?,
        None => Vec::new(),
    };
    if levels.is_empty() && scenarios.is_empty() {
        bail!("nothing to evaluate: --level none needs --scenarios DIR");
    }
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t.max(1)).build_global().ok();
    }
    let generator = Generator::new(catalog, config);
    let pool = args.perception.pool(catalog)?;
    // Episodes run on every core, one inference thread each.
    let detectors = args.perception.detectors(catalog, 1)?;
    let sensing = args.perception.sensing(thresholds, pool.as_ref(), detectors.as_ref(), args.seed)?;
    let robot: Box<roep_agent::eval::RobotFactory> = match args.motion {
        Motion::Teleport => Box::new(sensing_robot(catalog, sensing)),
        Motion::Drive => Box::new(
            roep_agent::drive_robot::drive_robot(catalog, sensing, roep_agent::locomotion::DriveConfig::jittered(), args.seed)
                .context("configuring the drive simulation")?,
        ),
    };
    let mut traces_out = match &args.traces {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };

    let total = (args.episodes * levels.len() as u64 + scenarios.len() as u64) * policies.len() as u64;
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:24} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut reports: Vec<Report> = Vec::new();
    // A failure (a server gone, say) ends the run, but what finished is still printed and
    // written below: a long evaluation loses at most the level it was in.
    let outcome = (|| -> anyhow::Result<()> {
        for name in &policies {
            // The generated levels hold at most two objects; the task says so, the ideal uses it.
            let factory = || make(name.as_str(), Some(2));
            let label = if name == "llm" { args.llm.label() } else { name.clone() };
            reports.push(Report { name: label, levels: Vec::new(), scenarios: Vec::new(), llm: Vec::new() });
            let report = reports.last_mut().expect("just pushed");
            for &level in &levels {
                bar.set_message(format!("{name} {level}"));
                let before = llm_stats.snapshot();
                let tick = || bar.inc(1);
                let records = run_level(&generator, level, args.episodes, args.seed, &factory, &robot, &tick)
                    .with_context(|| format!("policy {name} on {}", level.name()))?;
                if let Some(w) = traces_out.as_mut() {
                    write_traces(w, &records)?;
                }
                report.levels.push(LevelResult::from_records(level, &records));
                if name == "llm" {
                    report.llm.push((level.name().to_string(), delta(&llm_stats.snapshot(), &before)));
                }
            }
            let before = llm_stats.snapshot();
            for s in &scenarios {
                bar.set_message(format!("{name} scenarios"));
                let mut pol: Box<dyn Policy + Send> = make(name.as_str(), None);
                let r: ScenarioResult =
                    run_scenario(catalog, s, pol.as_mut(), &robot, args.seed).with_context(|| format!("policy {name} on scenario {}", s.file))?;
                bar.inc(1);
                if let Some(w) = traces_out.as_mut() {
                    serde_json::to_writer(&mut *w, &r)?;
                    writeln!(w)?;
                }
                report.scenarios.push(r);
            }
            if name == "llm" && !scenarios.is_empty() {
                report.llm.push(("scenarios".to_string(), delta(&llm_stats.snapshot(), &before)));
            }
        }
        Ok(())
    })();
    bar.finish_and_clear();
    if outcome.is_err() {
        eprintln!("the evaluation stopped early; what finished follows (and is in --json and --traces)");
    }

    print_table(&reports, args.episodes, args.seed, &args.world, args.motion, &args.perception.describe());
    if let Some(path) = &args.json {
        let json: Vec<PolicyReport> = reports
            .iter()
            .map(|r| PolicyReport {
                policy: r.name.clone(),
                levels: r.levels.clone(),
                llm: r.llm.clone(),
                scenarios: r
                    .scenarios
                    .iter()
                    .map(|r| ScenarioSummary { file: r.file.clone(), correct: r.correct, moves: r.moves, answer: yes_no(r.answer), truth: yes_no(r.truth) })
                    .collect(),
            })
            .collect();
        let text = if json.len() == 1 { serde_json::to_string_pretty(&json[0])? } else { serde_json::to_string_pretty(&json)? };
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(mut w) = traces_out {
        w.flush()?;
    }
    outcome
}

fn write_traces(w: &mut impl Write, records: &[EpisodeRecord]) -> anyhow::Result<()> {
    for r in records {
        serde_json::to_writer(&mut *w, r)?;
        writeln!(w)?;
    }
    Ok(())
}

/// Counters of `after` minus `before`.
fn delta(after: &LlmStatsSnapshot, before: &LlmStatsSnapshot) -> LlmStatsSnapshot {
    LlmStatsSnapshot {
        decisions: after.decisions - before.decisions,
        completions: after.completions - before.completions,
        scorings: after.scorings - before.scorings,
        invalid_replies: after.invalid_replies - before.invalid_replies,
        fallbacks: after.fallbacks - before.fallbacks,
        model_targets: after.model_targets - before.model_targets,
        prompt_tokens: after.prompt_tokens - before.prompt_tokens,
        completion_tokens: after.completion_tokens - before.completion_tokens,
        model_micros: after.model_micros - before.model_micros,
    }
}

fn print_table(reports: &[Report], episodes: u64, seed: u64, world: &WorldArgs, motion: Motion, perception: &str) {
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
