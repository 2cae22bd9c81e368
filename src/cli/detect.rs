//! `roep detect`: run a detector on one image, print what it found and the scene description.

use std::path::PathBuf;

use anyhow::Context;
use roep_vision::description::{describe, PhraseTable};
use roep_vision::owl::{OwlConfig, OwlDetector};
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{Detector, Query, RgbImage};

/// Detect objects in an image and describe the scene.
///
/// Examples:
///   roep detect view.png --queries "mug,laptop,eraser"
///   roep detect view.png --queries mug --model-dir models/owlvit-base-patch32 --out boxes.png
///   roep detect view.png --queries "bank_card" --detector exports/owlv2/model.onnx --threads 4
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// The image (PNG).
    pub image: PathBuf,
    /// Comma-separated catalog names to look for, e.g. "mug,laptop,bank_card".
    #[arg(long, short)]
    pub queries: String,
    /// `owl` (the OWL-ViT export in --model-dir) or the path of an OWL-ViT ONNX file or export directory.
    #[arg(long, default_value = "owl")]
    pub detector: String,
    /// Directory of the OWL-ViT export (`model.onnx`, as `optimum-cli export onnx` writes it).
    #[arg(long, default_value = "models/owlvit-base-patch32")]
    pub model_dir: PathBuf,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Minimum score (0..1) a detection needs.
    #[arg(long, default_value_t = 0.1)]
    pub threshold: f32,
    /// Write a copy of the image with the detections' boxes drawn.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Box colours, one per query in order.
const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
];

pub fn run(args: Args) -> anyhow::Result<()> {
    let queries = Query::parse_list(&args.queries);
    anyhow::ensure!(
        !queries.is_empty(),
        "--queries is empty: give object names such as --queries \"mug,laptop\""
    );
    let image = RgbImage::load(&args.image).context("reading the input image")?;

    let mut config = match args.detector.as_str() {
        "owl" => OwlConfig::from_dir(&args.model_dir),
        path => {
            let p = PathBuf::from(path);
            if p.is_dir() {
                OwlConfig::from_dir(&p)
            } else {
                OwlConfig::new(p)
            }
        }
    };
    config.runtime = RuntimeOptions {
        threads: args.threads.max(1),
    };
    config.score_threshold = args.threshold;
    let mut detector = OwlDetector::new(config).context("loading the OWL-ViT detector")?;

    let t = std::time::Instant::now();
    let detections = detector
        .detect(&image, &queries)
        .context("running the detector")?;
    tracing::info!(
        ms = t.elapsed().as_secs_f64() * 1e3,
        n = detections.len(),
        "detected"
    );

    println!("{:<16} {:>6}  box (x0, y0, x1, y1) px", "label", "score");
    for d in &detections {
        match d.bbox {
            Some(b) => println!(
                "{:<16} {:>6.3}  ({:.0}, {:.0}, {:.0}, {:.0})",
                d.label, d.score, b.x0, b.y0, b.x1, b.y1
            ),
            None => println!("{:<16} {:>6.3}  -", d.label, d.score),
        }
    }
    // The sim catalog's phrases replace this empty table once `--detector gt` lands; until then
    // phrases are derived from the labels.
    println!("\n{}", describe(&detections, &PhraseTable::default()));

    if let Some(out) = &args.out {
        let mut annotated = image.clone();
        for d in &detections {
            let i = queries.iter().position(|q| q.label == d.label).unwrap_or(0);
            if let Some(b) = &d.bbox {
                annotated.draw_box(b, PALETTE[i % PALETTE.len()], 2);
            }
        }
        annotated
            .save_png(out)
            .context("writing the annotated image")?;
        let legend: Vec<String> = queries
            .iter()
            .enumerate()
            .map(|(i, q)| format!("{} rgb{:?}", q.label, PALETTE[i % PALETTE.len()]))
            .collect();
        println!(
            "wrote {} (box colours: {})",
            out.display(),
            legend.join(", ")
        );
    }
    Ok(())
}
