//! `roep detect`: run a detector on one image, print what it found and the scene description.

use std::path::PathBuf;

use anyhow::Context;
use roep_render::provenance::ViewRecord;
use roep_render::{RenderOptions, Renderer};
use roep_sim::visibility::Thresholds;
use roep_sim::Catalog;
use roep_vision::description::describe;
use roep_vision::owl::{OwlConfig, OwlDetector};
use roep_vision::runtime::RuntimeOptions;
use roep_vision::text::{Resolution, TextEmbedder, Vocabulary};
use roep_vision::{Corruption, Detection, DetectorSpec, GroundTruthDetector, Query, RgbImage, TrainedDetector, Visibility};

/// Detect objects in an image and describe the scene.
///
/// `--detector roep` (the default) is roep's own detector, trained on its renders
/// (vision/models/roep-det). Queries are catalog words ("mug", "bank card", "cup") or other
/// words that all-MiniLM-L6-v2 finds close enough to one ("toy bear" -> teddy_bear); a word
/// below the similarity threshold is reported as unknown, not guessed. `--detector gt` is ground truth: it reads the scene and camera that `roep render --out`,
/// `roep dataset`, `roep ask --views` and `roep chat` store in their PNGs, renders the instance
/// masks again and reports every queried object whose visible fraction reaches the threshold
/// (optionally with deliberate errors, --miss-rate and friends). `owl` runs an OWL-ViT ONNX
/// export.
///
/// Examples:
///   roep render --scenario scenarios/table_a1_2.toml --pose 1 --out view.png
///   roep detect view.png --queries "laptop computer,bank card,giraffe" --out boxes.png
///   roep detect view.png --detector gt --queries all --out boxes.png
///   roep detect view.png --detector gt --queries "eraser,laptop" --miss-rate 0.3 --seed 4
///   roep detect view.png --detector owl --queries mug --model-dir models/owlvit-base-patch32 --out boxes.png
///   roep detect view.png --queries "bank_card" --detector exports/owlv2/model.onnx --threads 4
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// The image (PNG).
    pub image: PathBuf,
    /// Comma-separated catalog names to look for, e.g. "mug,laptop,bank_card", or `all`.
    #[arg(long, short)]
    pub queries: String,
    #[command(flatten)]
    pub detector: super::agent_args::DetectorArgs,
    /// Directory of the OWL-ViT export: `model.onnx` (as `optimum-cli export onnx` writes it),
    /// or `text_model.onnx` + `image_model.onnx` (split; text embeddings cached per query).
    #[arg(long, default_value = "models/owlvit-base-patch32")]
    pub model_dir: PathBuf,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Minimum score (0..1) a detection needs [default: owl 0.1; roep its per-class thresholds
    /// from config.json]. (gt reports objects at least half visible, the task's threshold.)
    #[arg(long)]
    pub threshold: Option<f32>,
    /// roep: similarity (0..1) a word needs to a catalog word to stand for that object.
    #[arg(long, default_value_t = roep_vision::text::vocabulary::DEFAULT_THRESHOLD)]
    pub similarity: f32,
    /// Write a copy of the image with the detections' boxes drawn.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// gt: seed of the deliberate errors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Box colours, one per query in order.
const PALETTE: [[u8; 3]; 8] =
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240], [240, 50, 230]];

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::embedded();
    let mut queries = if args.queries.trim() == "all" {
        catalog.objects().iter().map(|o| Query::new(&o.name)).collect()
    } else {
        Query::parse_list(&args.queries)
    };
    anyhow::ensure!(!queries.is_empty(), "--queries is empty: give object names such as --queries \"mug,laptop\", or `all`");
    let image = RgbImage::load(&args.image).context("reading the input image")?;
    let spec = args.detector.spec(Visibility::Masks)?;
    let t = std::time::Instant::now();
    let detections = match &spec {
        DetectorSpec::GroundTruth { visibility, corruption } => ground_truth(&args, catalog, &image, &queries, *visibility, *corruption)?,
        DetectorSpec::Roep | DetectorSpec::Model { .. } => {
            let dir = spec.require_trained("roep detect")?;
            queries = resolve(catalog, &queries, args.similarity)?;
            if queries.is_empty() {
                Vec::new()
            } else {
                let mut d = TrainedDetector::load(&dir, catalog, RuntimeOptions { threads: args.threads.max(1) })
                    .with_context(|| format!("loading the detector in {}", dir.display()))?;
                if let Some(t) = args.threshold {
                    d.set_threshold(t);
                }
                d.detect_image(&image, &queries).context("running the detector")?
            }
        }
        DetectorSpec::Owl { path } => {
            // `--detector owl` names no export of its own: --model-dir does.
            let path = if path.as_path() == std::path::Path::new(roep_vision::spec::OWL_DEFAULT_DIR) {
                args.model_dir.clone()
            } else {
                path.clone()
            };
            owl(&args, &path, &image, &queries)?
        }
    };
    tracing::info!(ms = t.elapsed().as_secs_f64() * 1e3, n = detections.len(), "detected");

    println!("{:<16} {:>6}  box (x0, y0, x1, y1) px", "label", "score");
    for d in &detections {
        match d.bbox {
            Some(b) => println!("{:<16} {:>6.3}  ({:.0}, {:.0}, {:.0}, {:.0})", d.label, d.score, b.x0, b.y0, b.x1, b.y1),
            None => println!("{:<16} {:>6.3}  -", d.label, d.score),
        }
    }
    println!("\n{}", describe(&detections, catalog));

    if let Some(out) = &args.out {
        let mut annotated = image.clone();
        for d in &detections {
            let i = queries.iter().position(|q| q.label == d.label).unwrap_or(0);
            if let Some(b) = &d.bbox {
                annotated.draw_box(b, PALETTE[i % PALETTE.len()], 2);
            }
        }
        annotated.save_png(out).context("writing the annotated image")?;
        let legend: Vec<String> = detections
            .iter()
            .map(|d| {
                let i = queries.iter().position(|q| q.label == d.label).unwrap_or(0);
                format!("{} rgb{:?}", d.label, PALETTE[i % PALETTE.len()])
            })
            .collect();
        println!("wrote {} (box colours: {})", out.display(), legend.join(", "));
    }
    Ok(())
}

/// Ground truth for an image that carries its view record.
fn ground_truth(
    args: &Args,
    catalog: &Catalog,
    image: &RgbImage,
    queries: &[Query],
    visibility: Visibility,
    corruption: Corruption,
) -> anyhow::Result<Vec<Detection>> {
    for q in queries {
        anyhow::ensure!(
            catalog.by_name(&q.label).is_some(),
            "--queries: `{}` is not a catalog object; ground truth knows only catalog names: {}",
            q.label,
            catalog.objects().iter().map(|o| o.name.as_str()).collect::<Vec<_>>().join(", ")
        );
    }
    let path = &args.image;
    let record = ViewRecord::read(path)?;
    let scene = record.scene(catalog, path)?;
    let model = record.camera.model;
    anyhow::ensure!(
        (image.width(), image.height()) == (model.width, model.height),
        "{} is {}x{}, but its record's camera is {}x{}: the image was resized after it was rendered",
        path.display(),
        image.width(),
        image.height(),
        model.width,
        model.height
    );
    let detector = GroundTruthDetector::new(Thresholds::default()).with_corruption(corruption);
    let views = match visibility {
        Visibility::Masks => {
            let mut renderer = Renderer::new(catalog, &RenderOptions::default()).context("starting the renderer for ground truth")?;
            let prepared = renderer.prepare(&scene)?;
            roep_render::mask_views(&mut renderer, &prepared, &record.camera)?
        }
        Visibility::RayCast => roep_sim::physics::SceneWorld::new(catalog, &scene).views(&record.camera),
    };
    let mut dets = detector.detect(catalog, &scene, &views, &model, args.seed);
    dets.retain(|d| queries.iter().any(|q| q.label == d.label));
    Ok(dets)
}

fn owl(args: &Args, path: &std::path::Path, image: &RgbImage, queries: &[Query]) -> anyhow::Result<Vec<Detection>> {
    let mut config = if path.is_dir() { OwlConfig::from_dir(path) } else { OwlConfig::new(path) };
    config.runtime = RuntimeOptions { threads: args.threads.max(1) };
    config.score_threshold = args.threshold.unwrap_or(0.1);
    let mut detector = OwlDetector::new(config).context("loading the OWL-ViT detector")?;
    detector.detect_image(image, queries).context("running the detector")
}

/// Each query mapped to the catalog object it means, printed; unknown words are reported and
/// dropped.
fn resolve(catalog: &Catalog, queries: &[Query], similarity: f32) -> anyhow::Result<Vec<Query>> {
    let needs_model = queries.iter().any(|q| catalog.lookup(&q.text).is_none());
    let embedder = if needs_model {
        let dir = TextEmbedder::locate()?;
        Some(TextEmbedder::new(&dir, RuntimeOptions { threads: 1 }).context("loading all-MiniLM-L6-v2 for words outside the catalog")?)
    } else {
        None
    };
    let mut vocabulary = Vocabulary::new(catalog, embedder).with_threshold(similarity);
    let mut out: Vec<Query> = Vec::new();
    for q in queries {
        match vocabulary.resolve(&q.text)? {
            Resolution::Named { object } => {
                let name = &catalog.get(object).name;
                if q.text != *name {
                    println!("\"{}\" -> {name} (a catalog word)", q.text);
                }
                push_unique(&mut out, Query::with_text(name.clone(), q.text.clone()));
            }
            Resolution::Similar { object, phrase, similarity } => {
                let name = &catalog.get(object).name;
                println!("\"{}\" -> {name} (like \"{phrase}\", similarity {similarity:.2})", q.text);
                push_unique(&mut out, Query::with_text(name.clone(), q.text.clone()));
            }
            Resolution::Unknown { closest } => match closest {
                Some((_, phrase, s)) => println!(
                    "\"{}\": unknown: not a word roep knows (closest \"{phrase}\", similarity {s:.2} < {:.2})",
                    q.text,
                    vocabulary.threshold()
                ),
                None => println!("\"{}\": unknown: not a word roep knows", q.text),
            },
        }
    }
    Ok(out)
}

fn push_unique(out: &mut Vec<Query>, q: Query) {
    if !out.iter().any(|x| x.label == q.label) {
        out.push(q);
    }
}
