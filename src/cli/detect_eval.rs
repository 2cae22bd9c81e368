//! `roep detect-eval`: how good the trained detector is on fresh renders, and what its errors
//! cost the ROEP task.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use roep_agent::eval::{run_level, sensing_robot, LevelResult};
use roep_agent::perception::Sensing;
use roep_agent::policy::baseline;
use roep_render::dataset::{plan, DatasetConfig};
use roep_render::{RenderOptions, RendererPool};
use roep_sim::catalog::{Category, ObjectId};
use roep_sim::generator::{Generator, GeneratorConfig, Level};
use roep_sim::Catalog;
use roep_vision::detection::BBox;
use roep_vision::runtime::RuntimeOptions;
use roep_vision::trained::Found;
use roep_vision::{DetectorPool, GroundTruthDetector, RgbImage};
use serde::Serialize;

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

/// Precision and recall of one group of objects.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Rates {
    pub precision: f64,
    pub recall: f64,
    /// Objects at least half visible.
    pub objects: usize,
    pub found: usize,
    pub detections: usize,
    pub wrong: usize,
}

#[derive(Debug, Serialize)]
struct Confusion {
    truth: String,
    detected: String,
    count: usize,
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
struct ClassReport {
    #[serde(flatten)]
    rates: Rates,
    ap50: f64,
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

/// One image's truth and detections.
struct Scored {
    /// (object, box, visible fraction) of every object with a visible pixel.
    truth: Vec<(ObjectId, BBox, f32)>,
    /// Everything down to the AP floor, with whether it clears its class threshold.
    found: Vec<(Found, bool)>,
}

/// Scores below this are not kept for the precision-recall curves.
const AP_FLOOR: f32 = 0.05;
const IOU: f32 = 0.5;
const VISIBLE: f32 = 0.5;

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::embedded();
    let dir = super::agent_args::trained_detector_dir(&args.detector)?;
    let detectors = DetectorPool::new(&dir, catalog, RuntimeOptions { threads: 1 }).with_context(|| format!("loading the detector in {}", dir.display()))?;
    let renderers = RendererPool::new(catalog, RenderOptions::default()).context("starting the renderer")?;
    let cfg = DatasetConfig { n: args.n, seed: args.seed, randomize: args.randomize, ..DatasetConfig::default() };
    let images_bar = progress(args.quiet, args.n, "images");
    let scored = score_images(catalog, &renderers, &detectors, &cfg, &images_bar)?;
    images_bar.finish_and_clear();

    let (per_class, per_category, confusions) = tally(catalog, &scored);
    let aps: Vec<f64> = per_class.values().filter(|c| c.rates.objects > 0).map(|c| c.ap50).collect();
    let map50 = aps.iter().sum::<f64>() / aps.len().max(1) as f64;
    print_detection(&args, &dir, &per_category, &per_class, map50, &confusions);

    let mut levels = Vec::new();
    let mut ideal = None;
    if args.episodes > 0 {
        let generator = Generator::new(catalog, GeneratorConfig::default());
        let bar = progress(args.quiet, args.episodes * 8, "episodes");
        for level in Level::ALL {
            let run = |sensing: Sensing<'_>| -> anyhow::Result<LevelResult> {
                let policy = || baseline("ideal", catalog, Some(2)).expect("ideal is a baseline");
                let robot = sensing_robot(catalog, sensing);
                let records = run_level(&generator, level, args.episodes, args.seed, &policy, &robot, &|| bar.inc(1))?;
                Ok(LevelResult::from_records(level, &records))
            };
            let detector = run(Sensing::trained(&renderers, &detectors).seed(args.seed))?;
            let ground_truth = run(Sensing::rendered(GroundTruthDetector::default(), &renderers).seed(args.seed))?;
            levels.push(LevelRow { level: level.to_string(), detector, ground_truth });
        }
        bar.finish_and_clear();
        println!("\nROEP with the ideal policy, {} episodes per level, seed {} (ground truth from the same rendered views):", args.episodes, args.seed);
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
            per_category,
            per_class,
            map50,
            confusions,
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

/// Renders and detects every image on two threads, each with its own renderer and detector.
fn score_images(catalog: &Catalog, renderers: &RendererPool, detectors: &DetectorPool, cfg: &DatasetConfig, bar: &ProgressBar) -> anyhow::Result<Vec<Scored>> {
    let threads = 2u64;
    let stop = AtomicBool::new(false);
    let parts: Vec<anyhow::Result<Vec<(u64, Scored)>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let stop = &stop;
                s.spawn(move || -> anyhow::Result<Vec<(u64, Scored)>> {
                    let mut renderer = renderers.take()?;
                    let mut detector = detectors.take()?;
                    let mut out = Vec::new();
                    for k in (t..cfg.n).step_by(threads as usize) {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        let one = (|| -> anyhow::Result<Scored> {
                            let p = plan(catalog, cfg, cfg.first + k);
                            let prepared = renderer.prepare_with(&p.scene, &p.look)?;
                            let (frame, alone) = renderer.render_with_alone(&prepared, &p.camera, true)?;
                            let views = roep_render::views_from(&frame.mask, &alone, frame.width);
                            let truth = p
                                .scene
                                .objects
                                .iter()
                                .zip(&views)
                                .filter_map(|(o, v)| v.bbox.map(|b| (o.id, BBox::from_corners(b[0], b[1], b[2], b[3]), v.fraction)))
                                .collect();
                            let image = RgbImage::new(frame.width, frame.height, frame.rgb)?;
                            let found = detector
                                .find(&image, AP_FLOOR)?
                                .into_iter()
                                .map(|f| {
                                    let t = detector.threshold(f.object).unwrap_or(1.0);
                                    (f, f.score >= t)
                                })
                                .collect();
                            Ok(Scored { truth, found })
                        })();
                        match one {
                            Ok(sc) => out.push((k, sc)),
                            Err(e) => {
                                stop.store(true, Ordering::Relaxed);
                                return Err(e.context(format!("image {}", cfg.first + k)));
                            }
                        }
                        bar.inc(1);
                    }
                    Ok(out)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a scoring thread panicked")))).collect()
    });
    let mut all = Vec::with_capacity(cfg.n as usize);
    for p in parts {
        all.extend(p?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, s)| s).collect())
}

/// How one detection matched: to an object of its class (`Some(visible enough)`), or not at all.
fn match_image(sc: &Scored, confident_only: bool) -> Vec<(usize, Option<(usize, bool)>)> {
    let mut order: Vec<usize> = (0..sc.found.len()).filter(|&i| !confident_only || sc.found[i].1).collect();
    order.sort_by(|&a, &b| sc.found[b].0.score.total_cmp(&sc.found[a].0.score));
    let mut taken = vec![false; sc.truth.len()];
    let mut out = Vec::with_capacity(order.len());
    for i in order {
        let f = &sc.found[i].0;
        let best = sc
            .truth
            .iter()
            .enumerate()
            .filter(|(j, (id, _, _))| !taken[*j] && *id == f.object)
            .map(|(j, (_, b, _))| (j, f.bbox.iou(b)))
            .filter(|(_, iou)| *iou >= IOU)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((j, _)) => {
                taken[j] = true;
                out.push((i, Some((j, sc.truth[j].2 >= VISIBLE))));
            }
            None => out.push((i, None)),
        }
    }
    out
}

type Tally = (BTreeMap<String, ClassReport>, BTreeMap<String, Rates>, Vec<Confusion>);

fn tally(catalog: &Catalog, scored: &[Scored]) -> Tally {
    let n = catalog.len();
    let mut rates = vec![Rates::default(); n];
    let mut curves: Vec<Vec<(f32, bool)>> = vec![Vec::new(); n];
    let mut confusions: BTreeMap<(ObjectId, ObjectId), usize> = BTreeMap::new();
    for sc in scored {
        for (id, _, vf) in &sc.truth {
            if *vf >= VISIBLE {
                rates[id.index()].objects += 1;
            }
        }
        for (i, m) in match_image(sc, true) {
            let f = &sc.found[i].0;
            let r = &mut rates[f.object.index()];
            match m {
                Some((_, true)) => {
                    r.detections += 1;
                    r.found += 1;
                }
                Some((_, false)) => {} // a barely visible object: neither right nor wrong
                None => {
                    r.detections += 1;
                    r.wrong += 1;
                    let other = sc.truth.iter().filter(|(id, b, _)| *id != f.object && f.bbox.iou(b) >= IOU).max_by(|a, b| f.bbox.iou(&a.1).total_cmp(&f.bbox.iou(&b.1)));
                    if let Some((truth, _, _)) = other {
                        *confusions.entry((*truth, f.object)).or_default() += 1;
                    }
                }
            }
        }
        for (i, m) in match_image(sc, false) {
            let f = &sc.found[i].0;
            match m {
                Some((_, false)) => {}
                Some((_, true)) => curves[f.object.index()].push((f.score, true)),
                None => curves[f.object.index()].push((f.score, false)),
            }
        }
    }
    let finish = |r: &mut Rates| {
        r.precision = if r.detections == 0 { 1.0 } else { (r.detections - r.wrong) as f64 / r.detections as f64 };
        r.recall = if r.objects == 0 { 1.0 } else { r.found as f64 / r.objects as f64 };
    };
    let mut per_class = BTreeMap::new();
    let mut per_category: BTreeMap<String, Rates> = BTreeMap::new();
    for o in catalog.objects() {
        let mut r = rates[o.id.index()].clone();
        finish(&mut r);
        let ap = average_precision(&mut curves[o.id.index()], r.objects);
        let c = per_category.entry(category_name(o.category)).or_default();
        c.objects += r.objects;
        c.found += r.found;
        c.detections += r.detections;
        c.wrong += r.wrong;
        per_class.insert(o.name.clone(), ClassReport { rates: r, ap50: ap });
    }
    per_category.values_mut().for_each(finish);
    let mut conf: Vec<Confusion> = confusions
        .into_iter()
        .map(|((t, d), count)| Confusion { truth: catalog.get(t).name.clone(), detected: catalog.get(d).name.clone(), count })
        .collect();
    conf.sort_by(|a, b| b.count.cmp(&a.count).then_with(|| a.truth.cmp(&b.truth)));
    (per_class, per_category, conf)
}

fn category_name(c: Category) -> String {
    let n = c.name();
    let mut s = n[..1].to_uppercase();
    s.push_str(&n[1..]);
    s
}

/// VOC's all-point interpolated average precision of scored detections against `objects`.
pub fn average_precision(scored: &mut [(f32, bool)], objects: usize) -> f64 {
    if objects == 0 {
        return 0.0;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut points) = (0usize, Vec::with_capacity(scored.len()));
    for (k, (_, ok)) in scored.iter().enumerate() {
        tp += *ok as usize;
        points.push((tp as f64 / objects as f64, tp as f64 / (k + 1) as f64));
    }
    // Precision made monotone from the right, then summed over recall steps.
    for k in (0..points.len().saturating_sub(1)).rev() {
        points[k].1 = points[k].1.max(points[k + 1].1);
    }
    let (mut ap, mut last_recall) = (0.0, 0.0);
    for (r, p) in points {
        if r > last_recall {
            ap += (r - last_recall) * p;
            last_recall = r;
        }
    }
    ap
}

fn print_detection(args: &Args, dir: &std::path::Path, per_category: &BTreeMap<String, Rates>, per_class: &BTreeMap<String, ClassReport>, map50: f64, confusions: &[Confusion]) {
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
    let list: Vec<String> = worst.iter().take(5).map(|(n, c)| format!("{n} AP {:.2} (P {:.0}%, R {:.0}%)", c.ap50, 100.0 * c.rates.precision, 100.0 * c.rates.recall)).collect();
    println!("weakest classes: {}", list.join("; "));
    if confusions.is_empty() {
        println!("no confusions between classes");
    } else {
        let list: Vec<String> = confusions.iter().take(6).map(|c| format!("{} seen as {} ({})", c.truth, c.detected, c.count)).collect();
        println!("worst confusions: {}", list.join("; "));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn average_precision_follows_voc() {
        // Two objects; detections right, wrong, right: P/R points (0.5,1) (0.5,0.5) (1,0.67).
        let mut s = vec![(0.9, true), (0.8, false), (0.7, true)];
        let ap = average_precision(&mut s, 2);
        assert!((ap - (0.5 * 1.0 + 0.5 * 2.0 / 3.0)).abs() < 1e-9, "{ap}");
        assert_eq!(average_precision(&mut [], 3), 0.0);
        assert_eq!(average_precision(&mut [(0.5, true)], 1), 1.0);
    }
}
