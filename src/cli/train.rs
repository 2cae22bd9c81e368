//! `roep train`: train the RL baseline (section 5.5) and evaluate it like table 5.3/5.4.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use roep_agent::eval::{factory, run_level, sim_robot, LevelResult};
use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec};
use roep_agent::rl::checkpoint::{self, CheckpointConfig, DetectorStamp, ObsKind};
use roep_agent::rl::plot::{line_chart, Series};
use roep_agent::rl::train::{Algo, Curriculum, MetricRow, Progress, TrainConfig, TrainOutcome, Trainer};
use roep_agent::rl::{features::Encoding, ModelConfig, QueryInput, Readout, RewardKind, RlModel};
use roep_sim::catalog::ObjectId;
use roep_sim::generator::{held_out_classes, ClassFilter, GeneratorConfig, Holdout, Level, PairFilter};
use roep_sim::{Catalog, Generator, ObjectSet};
use roep_vision::DetectorSpec;

use super::agent_args::Senses;
use super::common::{parse_count, parse_seed};

/// Train the recurrent RL agent with REINFORCE or PPO, then evaluate it on its curriculum's
/// levels (L1-L4; L1-L6 for clutter; C1-count and C2-count for count).
///
/// Writes DIR/model.safetensors, DIR/config.json, DIR/metrics.csv (training curve),
/// DIR/metrics.json (final evaluation) and DIR/curves.svg.
///
/// Observations: `detections` reads the simulator's ray-cast ground-truth detections while
/// training (cheap: no rendering), the same set encoding the trained detector's output gets at
/// evaluation. `pixels` renders every (scene, pose) view once and caches the frozen trained
/// detector's dense class evidence (27 score maps max-pooled to 4x4: 432 floats, no
/// thresholds or boxes), so its pools cost about 10 ms a view: keep --pool and
/// --val-episodes to a few thousand.
///
/// Examples:
///   roep train --algo reinforce --reward ch5 --curriculum thesis --episodes 300000 --out runs/rl
///   roep train --algo ppo --reward clipped-linear --curriculum none --episodes 50000 --seed 2 --out runs/ppo
///   roep train --holdout 21 --holdout-seed 0 --episodes 300000 --out runs/holdout21
///   roep train --curriculum count --obs sizes --algo ppo --reward clipped-linear --episodes 100000 --out runs/count
///   roep train --obs pixels --curriculum thesis --stage-episodes 0,0,200000,500000 --one-pool --requery \
///     --entropy 0.2 --pool 8000 --val-episodes 500 --eval-every 20000 --batch 128 --out runs/pixels
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// reinforce (eq. 5.4-5.6) or ppo.
    #[arg(long, default_value = "reinforce")]
    pub algo: Algo,
    /// ch5 (r_acc + r_lat, eq. 5.2), ch5-exp (roep's: r_acc + 2^-(T+1), each move halves the
    /// latency term), accuracy, log, clipped-log, linear or clipped-linear (chapter 6).
    #[arg(long, default_value = "ch5")]
    pub reward: RewardKind,
    /// thesis (L1 -> L2 -> L3 -> L4, 9:9:4:4), none (L4 only), clutter (the thesis's stages,
    /// then L5-clutter and L6-overall, 9:9:4:4:4:4; the final evaluation covers all six) or
    /// count ("How many X are on the table?": C1-count then C2-count, 1:1; the model gets a
    /// count head over 0..3 instead of yes/no, validates on C2-count and is evaluated on both).
    #[arg(long, default_value = "thesis")]
    pub curriculum: Curriculum,
    /// detections (the detector's output: class, box, score), sizes (box and score, each box's
    /// width, height and distance in metres as the camera's geometry measures them, and of the
    /// class only whether it is the object asked about: what transfers to pairs never trained
    /// on, see --holdout) or pixels (rendered views through the frozen network of --detector:
    /// its per-class score maps, pooled to a 4x4 grid).
    #[arg(long, default_value = "detections")]
    pub obs: ObsKind,
    /// What the agent reads about the object asked about: embedding (a learned vector per
    /// class, the thesis's; a class never trained on keeps a random one) or catalog-size (the
    /// class's width, depth and height from the catalog through a learned map: what the robot
    /// knows about a class it has never seen; see --holdout-class). Default: embedding, or
    /// the --init checkpoint's.
    #[arg(long, value_name = "embedding|catalog-size")]
    pub query: Option<QueryInput>,
    /// How the trained policy's greedy steps (validation, the final evaluation and every later
    /// `roep eval`) pick an action: argmax (the most probable of rotate_left, rotate_right and
    /// stop; the thesis's) or look-or-stop (look when p(left) + p(right) > p(stop), in the
    /// likelier direction: a policy that splits "look" between two equally good sides is not
    /// read as "stop"). Saved in the checkpoint's config.json (`"readout"`). Default: argmax,
    /// or the --init checkpoint's.
    #[arg(long, value_name = "argmax|look-or-stop")]
    pub readout: Option<Readout>,
    /// With --obs pixels: the trained detector whose features the agent reads (`roep`, the
    /// shipped model, or a model directory). The checkpoint records its checksum.
    #[arg(long, default_value = "roep", value_name = "roep|DIR")]
    pub detector: String,
    /// Training episodes over all stages.
    #[arg(long, default_value = "300000", value_parser = parse_count)]
    pub episodes: u64,
    /// Seed of the initialisation and the action sampling.
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub seed: u64,
    /// Seed of the training and validation scenes.
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub data_seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Hold out 21 or 42 cross-category pairs from training (table 5.5).
    #[arg(long, value_name = "21|42")]
    pub holdout: Option<usize>,
    /// Seed that picks the held-out pairs.
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub holdout_seed: u64,
    /// Hold classes out of training entirely (comma-separated names, e.g. `pitcher,mug,dice`):
    /// never asked about, never on a table. The final evaluation then adds L3 and L4 tables
    /// that ask about one (`asked`) and tables where one stands beside the object asked about
    /// (`beside`); `roep eval --holdout-class NAMES --holdout-split asked|beside` repeats them.
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    pub holdout_class: Vec<String>,
    /// Episodes per update.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Adam learning rate (the thesis: 1e-4 over 2.6M episodes).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Entropy bonus weight (0 as in the thesis).
    #[arg(long, default_value_t = 0.0)]
    pub entropy: f64,
    /// Entropy bonus in the curriculum's last stage (default: --entropy): keep exploring
    /// through the stage where the policy learns to look, then settle.
    #[arg(long, value_name = "WEIGHT", value_parser = parse_weight)]
    pub entropy_last: Option<f64>,
    /// Weight of the action loss L_a in the curriculum's last stage (the thesis: 1e-4; the
    /// earlier stages keep 1e-2).
    #[arg(long, default_value_t = 1e-4, value_parser = parse_weight)]
    pub alpha_last: f64,
    /// Cached scenes per curriculum stage at most.
    #[arg(long, default_value_t = 30_000)]
    pub pool: usize,
    /// Episodes between validation rows in metrics.csv.
    #[arg(long, default_value_t = 10_000)]
    pub eval_every: usize,
    /// Validation episodes per row.
    #[arg(long, default_value_t = 1500)]
    pub val_episodes: usize,
    /// Final evaluation: episodes per level through `run_level` (0 skips it).
    #[arg(long, default_value_t = 2000)]
    pub eval_episodes: u64,
    /// Seed of the final evaluation's episodes (`roep eval`'s default is 0).
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub eval_seed: u64,
    /// Episodes of the curriculum's stages, e.g. 20000,20000,100000,140000 for thesis (four) or
    /// six counts for clutter (overrides the proportional split of --episodes, which then is
    /// their sum).
    #[arg(long, value_delimiter = ',')]
    pub stage_episodes: Option<Vec<usize>>,
    /// Ask every training episode a fresh question about its cached scene (yes or no with
    /// probability 1/2, about an object on the table or one that is not, as the generator
    /// draws them): a rendered scene then serves about 27 questions. Validation and the final
    /// evaluation keep the generator's own questions.
    #[arg(long)]
    pub requery: bool,
    /// Cache one L4 pool of --pool scenes and let each curriculum stage draw its level's scene
    /// type from it (L1: one object, L2: two visible, L3: two with one hidden), instead of
    /// caching a pool per stage: one rendering pass instead of four, for --obs pixels.
    #[arg(long)]
    pub one_pool: bool,
    /// PPO: update epochs per batch.
    #[arg(long, default_value_t = 4)]
    pub ppo_epochs: usize,
    /// PPO: minibatches per epoch.
    #[arg(long, default_value_t = 4)]
    pub ppo_minibatches: usize,
    /// Continue from a checkpoint directory instead of a fresh model.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Instead of training: average the runs under DIR (subdirectories named NAME-sSEED) into
    /// OUT-accuracy.svg and OUT-moves.svg (mean ± sd over seeds) and print a table.
    #[arg(long, value_name = "DIR")]
    pub summarize: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Serialize)]
struct FinalMetrics {
    algo: String,
    reward: String,
    curriculum: String,
    seed: u64,
    episodes: usize,
    train_seconds: f64,
    pool_seconds: f64,
    episodes_per_second: f64,
    threads: usize,
    eval_seed: u64,
    levels: Vec<LevelResult>,
    #[serde(skip_serializing_if = "Option::is_none")]
    holdout: Option<HoldoutMetrics>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    class_holdout: Vec<ClassHoldoutMetrics>,
}

/// Tables involving a class held out of training entirely, by the class's role.
#[derive(Serialize)]
struct ClassHoldoutMetrics {
    class: String,
    /// L3 and L4, asking about the class (present or not).
    asked: Vec<LevelResult>,
    /// L3 and L4, the class on the table beside the object asked about.
    beside: Vec<LevelResult>,
}

#[derive(Serialize)]
struct HoldoutMetrics {
    pairs: usize,
    seed: u64,
    /// L3 with only the held-out pairs.
    l3_holdout: LevelResult,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.summarize {
        return summarize(dir, &args.out);
    }
    let catalog = Catalog::embedded();
    let (senses, stamp) = pixels_input(&args, catalog)?;
    let perception = match &senses {
        Some(s) => s.perception(catalog, 0)?,
        None => Perception::ray_cast_default(catalog, Default::default()),
    };
    let enc = match senses.as_ref().map(|s| s.detectors.feature_shape()) {
        Some(Some(shape)) => Encoding::pixels(shape)
            .with_context(|| format!("the detector's `features` output is {shape:?}: --obs pixels needs [channels, n, n] score maps (re-export it with vision/train/train.py)"))?,
        Some(None) => bail!("--obs pixels needs a detector whose features have a fixed shape"),
        // Cluttered tables hold up to six objects; the thesis's at most two.
        None if args.curriculum == Curriculum::Clutter => Encoding::detections_with_slots(catalog, *roep_sim::generator::CLUTTER_OBJECTS.end()),
        // Counting tables hold up to six objects too (three of the class asked about, three others).
        None if args.curriculum == Curriculum::Count => {
            Encoding::detections_with_slots(catalog, Level::COUNTING.iter().map(|l| l.max_objects()).max().unwrap_or(6))
        }
        None => Encoding::detections(catalog),
    };
    let enc = if args.obs == ObsKind::Sizes { enc.with_sizes() } else { enc };
    let held = args.holdout.map(|n| Holdout::thesis(catalog, ObjectSet::Thesis, n, args.holdout_seed)).transpose()?;
    let held_classes = held_out_classes(catalog, ObjectSet::Thesis, &args.holdout_class)?;
    let classes = if held_classes.is_empty() { ClassFilter::Any } else { ClassFilter::Exclude(held_classes.clone()) };
    let train_gen = Generator::new(
        catalog,
        GeneratorConfig { pairs: held.clone().map(PairFilter::Exclude).unwrap_or_default(), classes, ..Default::default() },
    );
    for &level in args.curriculum.evaluation_levels() {
        train_gen.check_level(level).map_err(anyhow::Error::msg)?;
    }
    let config = train_config(&args)?;
    let mut model = match &args.init {
        Some(dir) => {
            let model = checkpoint::load(dir, catalog).with_context(|| format!("loading {}", dir.display()))?.0;
            if let Some(q) = args.query.filter(|&q| q != model.config.query) {
                bail!("--query {q:?} differs from the --init checkpoint's ({:?}): leave --query out to keep it", model.config.query);
            }
            model
        }
        None => RlModel::for_catalog(
            ModelConfig { head: args.curriculum.head(), query: args.query.unwrap_or_default(), ..ModelConfig::thesis(enc, catalog.len()) },
            args.seed,
            catalog,
        )?,
    };
    if let Some(r) = args.readout {
        model.config.readout = r;
    }
    let outcome = train(&args, &config, Trainer::new(config.clone(), &train_gen, perception.clone(), enc), model)?;
    let ck = CheckpointConfig {
        obs: args.obs,
        model: outcome.model.config,
        train: config.clone(),
        classes: catalog.objects().iter().map(|o| o.name.clone()).collect(),
        episodes: config.episodes,
        detector: stamp,
    };
    checkpoint::save(&args.out, &outcome.model, &ck)?;
    std::fs::write(args.out.join("curves.svg"), curves_svg(&outcome.rows, config.curriculum))?;
    let eps = outcome.episodes_per_second(config.episodes);
    eprintln!(
        "trained {} episodes in {:.1} s of updates ({:.0} episodes/s) + {:.1} s caching scenes; {} parameters",
        config.episodes,
        outcome.train_seconds,
        eps,
        outcome.pool_seconds,
        outcome.model.parameter_count()
    );
    let (levels, holdout, class_holdout) = final_evaluation(&args, catalog, &perception, senses.as_ref(), held, &held_classes)?;
    let metrics = FinalMetrics {
        algo: config.algo.to_string(),
        reward: config.reward.to_string(),
        curriculum: config.curriculum.to_string(),
        seed: config.seed,
        episodes: config.episodes,
        train_seconds: outcome.train_seconds,
        pool_seconds: outcome.pool_seconds,
        episodes_per_second: eps,
        threads: rayon::current_num_threads(),
        eval_seed: args.eval_seed,
        levels,
        holdout,
        class_holdout,
    };
    std::fs::write(args.out.join("metrics.json"), serde_json::to_string_pretty(&metrics)? + "\n")?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// With `--obs pixels`: the renderer and the detector whose class score maps are the input,
/// and its stamp for the checkpoint.
fn pixels_input<'c>(args: &Args, catalog: &'c Catalog) -> anyhow::Result<(Option<Senses<'c>>, Option<DetectorStamp>)> {
    if args.obs != ObsKind::Pixels {
        anyhow::ensure!(
            args.detector == "roep",
            "--detector applies to --obs pixels (detections and sizes training read ray-cast ground truth)"
        );
        return Ok((None, None));
    }
    let spec: DetectorSpec = args.detector.parse()?;
    let dir = spec.require_trained("--obs pixels")?;
    let senses = Senses::new(&spec, catalog, Default::default(), 1, true)?;
    let sha256 = roep_vision::model_checksum(&dir)?;
    Ok((Some(senses), Some(DetectorStamp { dir: dir.display().to_string(), sha256 })))
}

/// A loss weight: a finite number in [0, 1].
fn parse_weight(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(w) if (0.0..=1.0).contains(&w) => Ok(w),
        _ => Err(format!("`{s}` is not a loss weight: expected a number from 0 to 1, e.g. 1e-4")),
    }
}

/// The trainer's settings from the flags.
fn train_config(args: &Args) -> anyhow::Result<TrainConfig> {
    let stage_episodes = match &args.stage_episodes {
        Some(v) if args.curriculum == Curriculum::Thesis && v.len() != 4 => {
            bail!("--stage-episodes needs four counts with --curriculum thesis (L1,L2,L3,L4), got {}", v.len())
        }
        Some(v) if args.curriculum == Curriculum::Clutter && v.len() != 6 => {
            bail!("--stage-episodes needs six counts with --curriculum clutter (L1,L2,L3,L4,L5,L6), got {}", v.len())
        }
        Some(v) if args.curriculum == Curriculum::Count && v.len() != 2 => {
            bail!("--stage-episodes needs two counts with --curriculum count (C1-count,C2-count), got {}", v.len())
        }
        Some(_) if args.curriculum == Curriculum::None => bail!("--stage-episodes needs --curriculum thesis, clutter or count"),
        Some(v) => Some(v.clone()),
        None => None,
    };
    if args.one_pool && matches!(args.curriculum, Curriculum::Clutter | Curriculum::Count) {
        bail!(
            "--one-pool draws every stage from one L4 pool, which holds no {} tables: leave it out with --curriculum {}",
            if args.curriculum == Curriculum::Count { "counting" } else { "cluttered" },
            args.curriculum
        );
    }
    let episodes = stage_episodes.as_ref().map(|s| s.iter().sum::<usize>() as u64).unwrap_or(args.episodes);
    Ok(TrainConfig {
        algo: args.algo,
        reward: args.reward,
        curriculum: args.curriculum,
        episodes: episodes as usize,
        stage_episodes,
        ppo: roep_agent::rl::train::PpoConfig {
            epochs: args.ppo_epochs.max(1),
            minibatches: args.ppo_minibatches.max(1),
            ..Default::default()
        },
        seed: args.seed,
        data_seed: args.data_seed,
        batch: args.batch.max(1),
        lr: args.lr,
        entropy: args.entropy,
        entropy_last: args.entropy_last,
        alpha_last: args.alpha_last,
        pool: args.pool.max(1),
        val_episodes: args.val_episodes.max(1),
        eval_every: args.eval_every.max(1),
        holdout: args.holdout.map(|n| (n, args.holdout_seed)),
        holdout_classes: args.holdout_class.clone(),
        requery: args.requery,
        one_pool: args.one_pool,
        ..Default::default()
    })
}

/// Runs the trainer with a progress bar, writing each validation row to OUT/metrics.csv.
fn train(args: &Args, config: &TrainConfig, trainer: Trainer, model: RlModel) -> anyhow::Result<TrainOutcome> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let csv_path = args.out.join("metrics.csv");
    let mut csv = std::io::BufWriter::new(std::fs::File::create(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?);
    writeln!(csv, "{}", MetricRow::CSV_HEADER)?;
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(config.episodes as u64) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:40} [{bar:30}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut csv_err = None;
    let outcome = trainer.run(model, &mut |p| match p {
        Progress::Generating { level, scenes, done } => bar.set_message(format!("caching {level} scenes {done}/{scenes}")),
        Progress::Episodes { done, .. } => bar.set_position(done as u64),
        Progress::Row(r) => {
            bar.set_message(format!("{} val acc {:.3} moves {:.2}", r.stage, r.val_accuracy, r.val_moves));
            if let Err(e) = writeln!(csv, "{}", r.csv()).and_then(|_| csv.flush()) {
                csv_err.get_or_insert(e);
            }
        }
    })?;
    if let Some(e) = csv_err {
        return Err(e).context("writing metrics.csv");
    }
    csv.flush()?;
    bar.finish_and_clear();
    Ok(outcome)
}

/// The saved (F16) checkpoint evaluated through the same path as every other policy, on the
/// curriculum's levels (`Curriculum::evaluation_levels`) and (with --holdout) L3 restricted to
/// the held-out pairs; printed as a table.
fn final_evaluation(
    args: &Args,
    catalog: &'static Catalog,
    perception: &Perception,
    senses: Option<&Senses>,
    held: Option<Holdout>,
    held_classes: &BTreeSet<ObjectId>,
) -> anyhow::Result<(Vec<LevelResult>, Option<HoldoutMetrics>, Vec<ClassHoldoutMetrics>)> {
    if args.eval_episodes == 0 {
        return Ok((Vec::new(), None, Vec::new()));
    }
    let mut ctx = BuildContext::new(catalog);
    ctx.detector_dir = senses.and_then(|s| s.detectors.dir());
    let maker = PolicySpec::Rl { checkpoint: args.out.clone(), counting: None }.prepare(&ctx)?;
    let robot = sim_robot(catalog, perception.clone());
    let run = |gen: &Generator, levels: &[Level]| -> anyhow::Result<Vec<LevelResult>> {
        let mut out = Vec::new();
        for &level in levels {
            let records = run_level(gen, level, args.eval_episodes, args.eval_seed, &factory(&maker), &robot, &|| {})?;
            out.push(LevelResult::from_records(level, &records));
        }
        Ok(out)
    };
    let levels = run(&Generator::new(catalog, GeneratorConfig::default()), args.curriculum.evaluation_levels())?;
    let hold = match held {
        Some(h) => {
            let n = h.pairs.len();
            let gen = Generator::new(catalog, GeneratorConfig { pairs: PairFilter::Only(h), ..Default::default() });
            run(&gen, &[Level::L3])?.into_iter().next().map(|l3| HoldoutMetrics { pairs: n, seed: args.holdout_seed, l3_holdout: l3 })
        }
        None => None,
    };
    let mut class_hold = Vec::new();
    for &id in held_classes {
        let with = |classes| Generator::new(catalog, GeneratorConfig { classes, ..Default::default() });
        let one = BTreeSet::from([id]);
        class_hold.push(ClassHoldoutMetrics {
            class: catalog.get(id).name.clone(),
            asked: run(&with(ClassFilter::Asked(one.clone())), &[Level::L3, Level::L4])?,
            beside: run(&with(ClassFilter::Beside(one)), &[Level::L3, Level::L4])?,
        });
    }
    println!("{:<12} {:>9} {:>8}", "level", "accuracy", "moves");
    for l in &levels {
        let mae = l.count_mae.map(|m| format!("   count MAE {m:.3}")).unwrap_or_default();
        println!("{:<12} {:>8.1}% {:>8.2}{mae}", l.level.name(), 100.0 * l.accuracy, l.mean_moves);
    }
    if let Some(h) = &hold {
        println!(
            "{:<12} {:>8.1}% {:>8.2}   ({} held-out pairs)",
            "L3-holdout",
            100.0 * h.l3_holdout.accuracy,
            h.l3_holdout.mean_moves,
            h.pairs
        );
    }
    for c in &class_hold {
        for (role, results) in [("asked", &c.asked), ("beside", &c.beside)] {
            for l in results {
                let name = format!("{}-{role}", l.level.name().split('-').next().unwrap_or_default());
                println!("{name:<12} {:>8.1}% {:>8.2}   (held-out class {})", 100.0 * l.accuracy, l.mean_moves, c.class);
            }
        }
    }
    Ok((levels, hold, class_hold))
}

fn curves_svg(rows: &[MetricRow], curriculum: Curriculum) -> String {
    let pts = |f: fn(&MetricRow) -> f64| rows.iter().map(|r| (r.episodes as f64, f(r))).collect::<Vec<_>>();
    let s = |name: &str, f: fn(&MetricRow) -> f64| Series { name: name.into(), points: pts(f), band: vec![] };
    if curriculum == Curriculum::Count {
        return line_chart(
            "validation exact-count accuracy (C2-count) vs training episodes",
            "episodes",
            "exact-count accuracy",
            &[s("C2-count", |r| r.val_accuracy)],
            Some((0.0, 1.0)),
        );
    }
    line_chart(
        "validation accuracy (L4 mix) vs training episodes",
        "episodes",
        "accuracy",
        &[
            s("L4 overall", |r| r.val_accuracy),
            s("one object", |r| r.val_accuracy_one),
            s("two visible", |r| r.val_accuracy_two_visible),
            s("two occluded", |r| r.val_accuracy_two_occluded),
        ],
        Some((0.4, 1.0)),
    )
}

/// Groups `dir/NAME-sSEED/metrics.csv` by NAME and plots mean ± sd curves.
fn summarize(dir: &Path, out: &Path) -> anyhow::Result<()> {
    use roep_agent::rl::plot::{mean_sd, read_curve};
    use std::collections::BTreeMap;
    type Curve = Vec<(f64, f64, f64)>;
    let mut groups: BTreeMap<String, Vec<Curve>> = BTreeMap::new();
    let mut entries: Vec<_> = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.flatten().collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let name = e.file_name().to_string_lossy().to_string();
        let csv = e.path().join("metrics.csv");
        if !csv.exists() {
            continue;
        }
        let group = match name.rsplit_once("-s") {
            Some((g, seed)) if seed.chars().all(|c| c.is_ascii_digit()) => g.to_string(),
            _ => name.clone(),
        };
        let text = std::fs::read_to_string(&csv).with_context(|| format!("reading {}", csv.display()))?;
        groups.entry(group).or_default().push(read_curve(&text).map_err(anyhow::Error::msg).with_context(|| csv.display().to_string())?);
    }
    anyhow::ensure!(!groups.is_empty(), "no NAME-sSEED/metrics.csv under {}", dir.display());
    let series = |k: usize| -> Vec<Series> {
        groups
            .iter()
            .map(|(g, runs)| {
                let r: Vec<Vec<(f64, f64)>> =
                    runs.iter().map(|c| c.iter().map(|p| (p.0, if k == 1 { p.1 } else { p.2 })).collect()).collect();
                mean_sd(&format!("{g} ({})", runs.len()), &r)
            })
            .collect()
    };
    let base = out.to_string_lossy().to_string();
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent).ok();
    }
    std::fs::write(
        format!("{base}-accuracy.svg"),
        line_chart(
            "validation accuracy (L4 mix; C2-count exact counts for --curriculum count), mean ± sd over seeds",
            "training episodes",
            "accuracy",
            &series(1),
            Some((0.4, 1.0)),
        ),
    )?;
    std::fs::write(
        format!("{base}-moves.svg"),
        line_chart(
            "validation mean moves (L4 mix; C2-count for --curriculum count), mean ± sd over seeds",
            "training episodes",
            "mean moves",
            &series(2),
            Some((0.0, 6.0)),
        ),
    )?;
    println!("| run | seeds | final val accuracy | final val moves |");
    println!("|---|---|---|---|");
    for (g, runs) in &groups {
        let last: Vec<(f64, f64)> = runs.iter().filter_map(|c| c.last().map(|p| (p.1, p.2))).collect();
        let n = last.len() as f64;
        let (ma, mm) = (last.iter().map(|p| p.0).sum::<f64>() / n, last.iter().map(|p| p.1).sum::<f64>() / n);
        let sa = (last.iter().map(|p| (p.0 - ma).powi(2)).sum::<f64>() / n).sqrt();
        let sm = (last.iter().map(|p| (p.1 - mm).powi(2)).sum::<f64>() / n).sqrt();
        println!("| {g} | {} | {:.1}% ± {:.1} | {:.2} ± {:.2} |", runs.len(), 100.0 * ma, 100.0 * sa, mm, sm);
    }
    eprintln!("wrote {base}-accuracy.svg and {base}-moves.svg");
    Ok(())
}
