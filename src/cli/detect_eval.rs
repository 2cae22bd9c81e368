//! `roep detect-eval`: how good the trained detector is on fresh renders, and what its errors
//! cost the ROEP task.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use roep_agent::detect_eval::{score_images, task_effect};
use roep_agent::eval::LevelResult;
use roep_render::dataset::DatasetConfig;
use roep_sim::generator::Level;
use roep_sim::Catalog;
use roep_vision::scoring::{tally, ClassReport, Confusion, Rates, IOU, VISIBLE};
use roep_vision::DetectorSpec;
use serde::Serialize;

use super::agent_args::Senses;

/// Score the trained detector on renders it has not seen, and in the ROEP task (ideal policy).
///
/// Renders `--n` images the way `roep dataset` does (one to four objects, partial occlusions,
/// every pose) from `--seed` (the training sets used seeds 101-106: pick another), runs the
/// detector and matches its boxes to the instance-mask boxes at IoU 0.5. Recall counts objects
/// at least half visible (the task's visible threshold); a detection of a less visible object
/// is neither right nor wrong (VOC's "difficult"). Then the ideal policy answers `--episodes`
/// questions per level with this detector and with ground truth from the same rendered views.
///
/// Examples:
///   roep detect-eval --n 2000 --seed 7
///   roep detect-eval --n 2000 --seed 8 --randomize --episodes 0 --json det.json
///   roep detect-eval --detector target/det/v3 --n 500 --seed 9
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Images to render and score.
    #[arg(long, default_value_t = 2000)]
    pub n: u64,
    /// Seed of the images (and of the ROEP episodes).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Domain-randomised images (light, colours, jittered camera) instead of the robot's own views.
    #[arg(long)]
    pub randomize: bool,
    /// `roep` (the shipped model) or a trained detector's directory.
    #[arg(long, default_value = "roep", value_name = "roep|DIR")]
    pub detector: String,
    /// ROEP episodes per level with each perception (0 skips the task).
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    detector: String,
    images: u64,
    seed: u64,
    randomized: bool,
    per_category: BTreeMap<String, Rates>,
    per_class: BTreeMap<String, ClassReport>,
    map50: f64,
    confusions: Vec<Confusion>,
    ideal_accuracy: Option<Ideal>,
    levels: Vec<LevelRow>,
}

#[derive(Debug, Serialize)]
struct Ideal {
    detector: f64,
    ground_truth: f64,
}

#[derive(Debug, Serialize)]
struct LevelRow {
    level: String,
    detector: LevelResult,
    ground_truth: LevelResult,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::embedded();
    let spec: DetectorSpec = args.detector.parse()?;
    let dir = spec.require_trained("roep detect-eval")?;
    let senses = Senses::new(&spec, catalog, Default::default(), 1, true)?;
    let renderers = senses.renderers.as_ref().context("detect-eval renders every image")?;
    let cfg = DatasetConfig { n: args.n, seed: args.seed, randomize: args.randomize, ..DatasetConfig::default() };
    let images_bar = progress(args.quiet, args.n, "images");
    let scored = score_images(catalog, renderers, &dir, &cfg, 2, &|| images_bar.inc(1))?;
    images_bar.finish_and_clear();
    let t = tally(catalog, &scored);
    print_detection(&args, &dir, &t.per_category, &t.per_class, t.map50, &t.confusions);

    let mut levels = Vec::new();
    let mut ideal = None;
    if args.episodes > 0 {
        let bar = progress(args.quiet, args.episodes * 8, "episodes");
        let detectors: std::sync::Arc<dyn roep_vision::DetectorSource + '_> = senses.detectors.clone();
        let effects = task_effect(catalog, renderers, detectors, args.episodes, args.seed, &|| bar.inc(1))?;
        bar.finish_and_clear();
        levels = effects
            .into_iter()
            .map(|e| LevelRow { level: e.level.to_string(), detector: e.detector, ground_truth: e.ground_truth })
            .collect();
        println!(
            "\nROEP with the ideal policy, {} episodes per level, seed {} (ground truth from the same rendered views):",
            args.episodes, args.seed
        );
        println!("| level      | trained detector      | ground truth          |");
        println!("|------------|-----------------------|-----------------------|");
        for r in &levels {
            let cell = |l: &LevelResult| format!("{:6.2}% {:4.2} moves", 100.0 * l.accuracy, l.mean_moves);
            println!("| {:<10} | {:<21} | {:<21} |", r.level, cell(&r.detector), cell(&r.ground_truth));
        }
        let l4 = levels.iter().find(|r| r.level == Level::L4.to_string()).expect("L4 ran");
        ideal = Some(Ideal { detector: l4.detector.accuracy, ground_truth: l4.ground_truth.accuracy });
    }

    if let Some(path) = &args.json {
        let report = Report {
            detector: dir.display().to_string(),
            images: args.n,
            seed: args.seed,
            randomized: args.randomize,
            per_category: t.per_category,
            per_class: t.per_class,
            map50: t.map50,
            confusions: t.confusions,
            ideal_accuracy: ideal,
            levels,
        };
        std::fs::write(path, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn progress(quiet: bool, n: u64, what: &str) -> ProgressBar {
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(n) };
    bar.set_style(
        ProgressStyle::with_template(&format!("{{spinner}} [{{bar:40}}] {{pos}}/{{len}} {what} ({{per_sec}}, eta {{eta}})"))
            .expect("static template")
            .progress_chars("=> "),
    );
    bar
}

fn print_detection(
    args: &Args,
    dir: &std::path::Path,
    per_category: &BTreeMap<String, Rates>,
    per_class: &BTreeMap<String, ClassReport>,
    map50: f64,
    confusions: &[Confusion],
) {
    println!(
        "Detector {} on {} {} renders, seed {} (IoU {IOU}, recall over objects at least {:.0}% visible)",
        dir.display(),
        args.n,
        if args.randomize { "domain-randomised" } else { "nominal" },
        args.seed,
        100.0 * VISIBLE
    );
    println!("| category | precision | recall  | objects | detections |");
    println!("|----------|-----------|---------|---------|------------|");
    for k in ["Large", "Medium", "Small"] {
        if let Some(r) = per_category.get(k) {
            println!("| {k:<8} | {:8.2}% | {:6.2}% | {:>7} | {:>10} |", 100.0 * r.precision, 100.0 * r.recall, r.objects, r.detections);
        }
    }
    println!("mAP@0.5 {:.3} over {} classes", map50, per_class.values().filter(|c| c.rates.objects > 0).count());
    let mut worst: Vec<(&String, &ClassReport)> = per_class.iter().filter(|(_, c)| c.rates.objects > 0).collect();
    worst.sort_by(|a, b| a.1.ap50.total_cmp(&b.1.ap50));
    let list: Vec<String> = worst
        .iter()
        .take(5)
        .map(|(n, c)| format!("{n} AP {:.2} (P {:.0}%, R {:.0}%)", c.ap50, 100.0 * c.rates.precision, 100.0 * c.rates.recall))
        .collect();
    println!("weakest classes: {}", list.join("; "));
    if confusions.is_empty() {
        println!("no confusions between classes");
    } else {
        let list: Vec<String> = confusions.iter().take(6).map(|c| format!("{} seen as {} ({})", c.truth, c.detected, c.count)).collect();
        println!("worst confusions: {}", list.join("; "));
    }
}
