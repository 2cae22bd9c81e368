//! `roep eval`: accuracy and moves of a policy per level, like the thesis's table 5.4.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

use roep_agent::eval::{evaluate, EpisodeRecord, EvalError, Finished, Observer, Plan, RobotFactory, ScenarioResult};
use roep_agent::report::{merge, read_document, PolicyDocument, RunSpec, Shard};
use roep_sim::generator::Level;
use roep_sim::{Generator, Scenario};

use super::agent_args::{DetectorArgs, PolicyArgs, Senses};
use super::common::{parse_count, parse_seed, Motion, WorldArgs};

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
///   roep eval --policy ideal --level all --episodes 10000 --shard 0/4 --json s0.json
///   roep eval merge s0.json s1.json s2.json s3.json --json all.json
///
/// `--shard K/N` runs the K-th (from 0) of N disjoint parts of the run, episode i of every
/// level (and scenario i) going to part i mod N; `roep eval merge` turns the parts' JSON into
/// the table and JSON of the whole run (docs/scale.md runs them as a Kubernetes indexed job or
/// a Slurm array).
///
/// Ctrl-C (or SIGTERM) lets the episodes in flight finish, prints and writes what is done
/// (marked partial) and exits with status 130; a second Ctrl-C ends it at once. Every trace
/// line is written as its episode ends, so `--resume t.jsonl` with the same flags continues
/// the run and ends with the table an uninterrupted run gives.
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment, args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<EvalCommand>,
    /// Policy or comma-separated policies: passive, random, exhaustive, ideal, rl (see
    /// --checkpoint), llm (see --chain, --sizes, --backend).
    #[arg(long, default_value = "ideal")]
    pub policy: String,
    /// Level: L1-1-vis, L2-2-vis, L3-2-occ, L4-overall (the thesis's; `all`), L5-clutter,
    /// L6-overall (three to six objects; `beyond`), `every` for all six, the counting levels
    /// C1-count, C2-count ("How many X are on the table?"; `count`), L1..L6, C1, C2 for short,
    /// a comma-separated list, or `none` for scenarios only. On a counting level the accuracy
    /// is exact-count accuracy, and the mean absolute error is printed below the table.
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
    /// Write every episode's trace as JSON lines, each as soon as its episode ends (in the
    /// order the worker threads finish them; each line names its level and index; an
    /// existing file is replaced when the first new record is written).
    #[arg(long, value_name = "PATH")]
    pub traces: Option<PathBuf>,
    /// Continue an interrupted run from its traces file (run again with the same flags): its
    /// finished episodes are reused and the new ones are appended to it.
    #[arg(long, value_name = "PATH", conflicts_with = "traces")]
    pub resume: Option<PathBuf>,
    /// Run only part K (from 0) of N of the episodes and scenarios, e.g. `0/4`; merge the
    /// parts' --json documents with `roep eval merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
    /// Episodes in flight at once, one worker thread each (default: all cores). With
    /// `--backend http` this is the number of requests the run keeps in flight
    /// (`--concurrency`); the server's own parallel slots decide how many it serves at once.
    #[arg(long, visible_alias = "concurrency")]
    pub threads: Option<usize>,
    /// Record every episode to this MCAP file, one after another on one clock (docs/viewer.md):
    /// detections, poses, LiDAR and commands (when driving), the camera and depth when the
    /// perception renders (`--detector roep` or `--perception mask`), and each decision.
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "resume")]
    pub record: Option<PathBuf>,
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

#[derive(clap::Subcommand, Debug)]
pub enum EvalCommand {
    /// Merge the --json documents of every shard of one run (`--shard K/N`) into the table and
    /// JSON the whole run gives; shards of different runs, partial, overlapping or missing ones
    /// are refused by name.
    Merge(MergeArgs),
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards' JSON documents, in any order.
    #[arg(required = true, value_name = "SHARD.json")]
    pub documents: Vec<PathBuf>,
    /// Write the merged document here.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
}

pub fn parse_levels(s: &str) -> anyhow::Result<Vec<Level>> {
    Level::parse_list(s).map_err(anyhow::Error::msg)
}

/// The traces file: opened at the first record (a fresh run replaces an older file only then),
/// or appended after the last whole record of a resumed run.
struct TraceFile {
    path: PathBuf,
    /// `Some(len)`: resume, keeping the first `len` bytes.
    keep: Option<u64>,
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl TraceFile {
    fn write<T: Serialize>(&mut self, item: &T) -> std::io::Result<()> {
        if self.out.is_none() {
            let f = match self.keep {
                None => std::fs::File::create(&self.path)?,
                Some(len) => {
                    let f = std::fs::OpenOptions::new().write(true).open(&self.path)?;
                    // Drops a last line cut mid-record, so the next one starts on its own line.
                    f.set_len(len)?;
                    let mut f = f;
                    std::io::Seek::seek(&mut f, std::io::SeekFrom::End(0))?;
                    f
                }
            };
            self.out = Some(std::io::BufWriter::new(f));
        }
        let w = self.out.as_mut().expect("opened above");
        serde_json::to_writer(&mut *w, item)?;
        writeln!(w)?;
        // One record per flush: an interruption or crash loses at most the episode in flight.
        w.flush()
    }
}

/// The progress bar, the traces file and the recording, fed by the evaluation as it goes.
struct Progress<'c> {
    bar: ProgressBar,
    /// Looks up the objects a recording draws.
    catalog: &'c roep_sim::Catalog,
    traces: Option<std::sync::Mutex<TraceFile>>,
    /// `--record`: episodes written in their order within each level by the recorder's own
    /// thread, so that workers do not wait for one another's writes.
    recording: Option<roep_record::BackgroundRecorder>,
}

impl Progress<'_> {
    fn record<T: Serialize>(&self, item: &T) -> std::io::Result<()> {
        match &self.traces {
            Some(t) => t.lock().unwrap_or_else(|p| p.into_inner()).write(item),
            None => Ok(()),
        }
    }
}

impl Observer for Progress<'_> {
    fn set(&self, policy: &str, set: &str) {
        self.bar.set_message(format!("{policy} {set}"));
        if let Some(r) = &self.recording {
            r.new_set();
        }
    }
    fn episode(&self, record: &EpisodeRecord) -> std::io::Result<()> {
        self.bar.inc(1);
        if let Some(r) = &self.recording {
            let info = roep_record::EpisodeInfo {
                label: format!("{} #{}", record.level.name(), record.index),
                truth: Some(record.truth),
                scene: record.scene.as_ref().map(|s| roep_record::SceneMarkers::new(self.catalog, s)),
            };
            r.push(record.index, record.trace.clone(), info);
        }
        self.record(record)
    }
    fn ahead(&self) -> Option<usize> {
        self.recording.as_ref().map(|r| r.window())
    }
    fn reused(&self, n: u64) {
        self.bar.inc(n);
    }
    fn scenario(&mut self, result: &ScenarioResult) -> std::io::Result<()> {
        self.bar.inc(1);
        if let Some(r) = &self.recording {
            let info = roep_record::EpisodeInfo {
                label: result.file.clone(),
                truth: Some(result.truth),
                scene: result.scene.as_ref().map(|s| roep_record::SceneMarkers::new(self.catalog, s)),
            };
            r.now(result.trace.clone(), info);
        }
        self.record(result)
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(EvalCommand::Merge(m)) = args.command {
        return run_merge(m);
    }
    let catalog = args.world.catalog()?;
    let levels = parse_levels(&args.level)?;
    let config = args.world.generator_config(catalog, &levels)?;
    let thresholds = config.thresholds;
    let detector = args.detector.spec(roep_vision::Visibility::RayCast)?;
    // Episodes run on every core: one kernel thread per model unless told otherwise.
    let mut policy_args = args.policies.clone();
    policy_args.llm.llm_threads = policy_args.llm.llm_threads.or(Some(1));
    let plan = Plan {
        policies: policy_args.specs(&args.policy)?,
        levels,
        episodes: args.episodes,
        seed: args.seed,
        shard: args.shard.unwrap_or(Shard::WHOLE),
        scenarios: match &args.scenarios {
            Some(dir) => {
                let all = Scenario::load_dir(dir, catalog).with_context(|| format!("loading scenarios from {}", dir.display()))?;
                if all.is_empty() {
                    bail!("{} holds no scenario files (*.toml); see scenarios/ for examples", dir.display());
                }
                all
            }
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
    let perception = senses.perception(catalog, args.seed)?.capture(args.record.is_some());
    if args.record.is_some() && !perception.captures() && !args.quiet {
        eprintln!("note: this perception renders no views, so the recording holds no camera images (--detector roep or --perception mask renders them)");
    }
    let recording = match &args.record {
        Some(path) => {
            let window = 2 * rayon::current_num_threads();
            let out = super::narrate::open_recording(path)?;
            Some(roep_record::BackgroundRecorder::start(out, window).context("starting the recording thread")?)
        }
        None => None,
    };
    let robot: Box<RobotFactory> = match args.motion {
        Motion::Teleport => Box::new(roep_agent::eval::sim_robot(catalog, perception)),
        Motion::Drive => Box::new(
            roep_agent::drive_robot::drive_robot(catalog, perception, roep_agent::locomotion::DriveConfig::jittered(), args.seed)
                .context("configuring the drive simulation")?,
        ),
    };
    let (finished, traces) = match (&args.traces, &args.resume) {
        (_, Some(p)) => {
            let (finished, keep) = Finished::read(p)?;
            eprintln!("resuming from {}: {} finished records reused", p.display(), finished.len());
            (finished, Some(TraceFile { path: p.clone(), keep: Some(keep), out: None }))
        }
        (Some(p), None) => (Finished::default(), Some(TraceFile { path: p.clone(), keep: None, out: None })),
        (None, None) => (Finished::default(), None),
    };
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(plan.total()) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:24} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut progress = Progress { bar, catalog, traces: traces.map(std::sync::Mutex::new), recording };
    let stop = super::common::stop_on_signals();
    let (reports, outcome) = evaluate(&plan, &ctx, &generator, robot.as_ref(), &mut progress, &stop, &finished);
    progress.bar.finish_and_clear();
    if let (Some(r), Some(path)) = (progress.recording.take(), &args.record) {
        let out = r.finish().with_context(|| format!("recording to {}", path.display()))?;
        super::narrate::finish_recording(out, path, args.quiet)?;
    }
    let partial = outcome.is_err();
    if let Err(e) = &outcome {
        let how = if matches!(e, EvalError::Interrupted { .. }) { "was interrupted" } else { "stopped early" };
        let resume = match (&args.traces, &args.resume) {
            (Some(p), _) | (_, Some(p)) => format!("; continue it with --resume {}", p.display()),
            _ => String::new(),
        };
        eprintln!("the evaluation {how}; what finished follows, marked partial{resume}");
    }
    let run = RunSpec {
        levels: plan.levels.clone(),
        episodes: args.episodes,
        seed: args.seed,
        scenarios: plan.scenarios.iter().map(|s| s.file.clone()).collect(),
        setup: format!(
            "objects {:?}{}, {}, {} motion",
            args.world.objects,
            args.world.describe_holdout(),
            detector.describe(),
            format!("{:?}", args.motion).to_lowercase()
        ),
        shard: args.shard,
    };
    let docs: Vec<PolicyDocument> = reports.iter().map(|r| PolicyDocument::of(r, &run, partial)).collect();
    print_table(&docs);
    if let Some(path) = &args.json {
        write_documents(path, &docs)?;
    }
    match outcome {
        Ok(()) => Ok(()),
        Err(e @ EvalError::Interrupted { .. }) => {
            eprintln!("{e}");
            Err(super::common::Exit(130).into())
        }
        Err(e) => Err(e.into()),
    }
}

/// One policy's document, or an array of them when a run has several (as it always was).
fn write_documents(path: &std::path::Path, docs: &[PolicyDocument]) -> anyhow::Result<()> {
    let text = if docs.len() == 1 { serde_json::to_string_pretty(&docs[0])? } else { serde_json::to_string_pretty(docs)? };
    super::common::write_atomic(path, (text + "\n").as_bytes())
}

fn run_merge(args: MergeArgs) -> anyhow::Result<()> {
    let docs = args.documents.iter().map(|p| Ok((p.clone(), read_document(p)?))).collect::<anyhow::Result<Vec<_>>>()?;
    let merged = merge(&docs)?;
    eprintln!("merged {} shards", docs.len());
    print_table(&merged);
    if let Some(path) = &args.json {
        write_documents(path, &merged)?;
    }
    Ok(())
}

fn print_table(reports: &[PolicyDocument]) {
    if reports.iter().any(|r| !r.levels.is_empty()) {
        let run = &reports[0].run;
        let part = match run.shard {
            Some(s) => format!("shard {s} of "),
            None => String::new(),
        };
        println!("Accuracy (95% interval) and mean moves; {part}{} episodes per level, seed {}, {}", run.episodes, run.seed, run.setup);
        let mut header = format!("| {:<11} |", "Test data");
        let mut rule = format!("|{}|", "-".repeat(13));
        for r in reports {
            header += &format!(" {:^30} |", r.policy);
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
        let counted: Vec<_> = reports[0].levels.iter().enumerate().filter(|(_, l)| l.count_mae.is_some()).collect();
        if !counted.is_empty() {
            println!("\nCounting levels (accuracy above is exact-count accuracy): mean absolute error of the count");
            for (i, l) in counted {
                let row: Vec<String> = reports
                    .iter()
                    .map(|rep| rep.levels.get(i).and_then(|r| r.count_mae).map_or("not run".into(), |m| format!("{}: {m:.3}", rep.policy)))
                    .collect();
                println!("  {:<11} {}", l.level.name(), row.join(", "));
            }
        }
        for rep in reports {
            let expected = rep.run.shard.unwrap_or(Shard::WHOLE).size_of(rep.run.episodes);
            for r in rep.levels.iter().filter(|r| (r.episodes as u64) < expected) {
                println!("partial: {} {} holds {} of {expected} episodes", rep.policy, r.level.name(), r.episodes);
            }
        }
    }
    for rep in reports {
        if rep.llm.is_empty() {
            continue;
        }
        println!("\nLLM calls, policy {} ({}):", rep.policy, describe_backend(&rep.spec));
        println!("| {:<11} | decisions | completions | scorings | cached | invalid | fallbacks | ms/decision mean | median | tokens/s | reasoning matches action |", "set");
        println!("|-------------|-----------|-------------|----------|--------|---------|-----------|------------------|--------|----------|--------------------------|");
        for (set, st) in &rep.llm {
            let median = rep.decision_ms.iter().find(|(s, _)| s == set).map_or("-".to_string(), |(_, m)| format!("{m:.0}"));
            let reasoning = rep
                .reasoning
                .iter()
                .find(|(s, _)| s == set)
                .map_or("-".to_string(), |(_, c)| format!("{:.1}% of {}", 100.0 * c.rate(), c.decisions));
            println!(
                "| {:<11} | {:>9} | {:>11} | {:>8} | {:>6} | {:>6.1}% | {:>9} | {:>16.1} | {:>6} | {:>8.1} | {:>24} |",
                set,
                st.decisions,
                st.completions,
                st.scorings,
                st.cached,
                100.0 * st.invalid_rate(),
                st.fallbacks,
                st.ms_per_decision(),
                median,
                st.tokens_per_second(),
                reasoning
            );
        }
    }
    for rep in reports {
        for (set, c) in &rep.sizes {
            println!(
                "\nSize judgements of {} on {set} against the catalog's categories: {:.1}% of {} agree",
                rep.policy,
                100.0 * c.agreement(),
                c.total()
            );
            println!("| catalog \\ model | larger | similar | smaller |");
            println!("|---|---|---|---|");
            for (i, name) in ["larger", "similar", "smaller"].iter().enumerate() {
                println!("| {name} | {} | {} | {} |", c.counts[i][0], c.counts[i][1], c.counts[i][2]);
            }
        }
    }
    for rep in reports {
        if rep.scenarios.is_empty() {
            continue;
        }
        let p = &rep.policy;
        println!("\nScenarios, policy {p}:");
        for r in &rep.scenarios {
            println!(
                "  {} {:<26} \"{}\" -> {} (truth {}), {} move(s): {}",
                if r.correct { "ok  " } else { "MISS" },
                std::path::Path::new(&r.file).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                r.question,
                r.answer,
                r.truth,
                r.moves,
                r.actions.join(" -> ")
            );
        }
    }
}

/// Which model answered an LLM policy, for its table's heading.
fn describe_backend(spec: &roep_agent::policy::PolicySpec) -> String {
    match spec {
        roep_agent::policy::PolicySpec::Llm { config, backend } => {
            let b = match backend {
                roep_llm::BackendSpec::Embedded { model, adapter, threads } => format!(
                    "embedded {} with adapter {}, {threads} thread(s)",
                    model.as_ref().map_or("SmolLM2-135M-Instruct".into(), |m| m.display().to_string()),
                    match adapter {
                        roep_llm::Adapter::Roep => "roep".to_string(),
                        roep_llm::Adapter::None => "none".to_string(),
                        roep_llm::Adapter::File(p) => p.display().to_string(),
                    }
                ),
                roep_llm::BackendSpec::Http { base_url, model, constrain, .. } => {
                    format!("http {model} at {base_url}, --constrain {}", constrain.name())
                }
            };
            format!(
                "{b}; {} prompt, {}",
                if config.prompt == roep_agent::policy::llm::PromptStyle::Roep { "roep's" } else { "appendix A's" },
                if config.constrained { "replies under the action grammar" } else { "free replies" }
            )
        }
        _ => String::new(),
    }
}
