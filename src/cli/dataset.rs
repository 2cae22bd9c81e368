//! `roep dataset`: write rendered views with COCO annotations for detector training.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use roep_render::dataset::{self, DatasetConfig};
use roep_render::{Backend, RenderOptions, RendererPool};
use roep_sim::{Catalog, ObjectSet};

/// Write a detector-training set: PNG views of one to several catalog objects (partial
/// occlusions included) from all 12 poses, and COCO annotations (`annotations.json`) whose
/// boxes, areas and visible fractions come from instance masks. Categories are catalog names.
///
/// Each image is a pure function of (--seed, image index), so shards written with --first
/// by several processes merge by image id.
///
/// Examples:
///   roep dataset --n 1000 --seed 0 --out data/train
///   roep dataset --n 5000 --seed 1 --out data/train_dr --randomize
///   roep dataset --n 500 --first 500 --seed 0 --out data/shard1
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Number of images.
    #[arg(long)]
    pub n: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (images/ and annotations.json go inside).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Index of the first image, for shards.
    #[arg(long, default_value_t = 0)]
    pub first: u64,
    /// Domain randomisation: light, room and object colours, jittered camera poses.
    #[arg(long)]
    pub randomize: bool,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256")]
    pub size: String,
    /// At most this many objects per image.
    #[arg(long, default_value_t = 4)]
    pub max_objects: usize,
    /// Object set: `all` (every catalog object) or `thesis` (table 5.1's 21).
    #[arg(long, default_value = "all")]
    pub objects: String,
    /// Graphics backend: auto, vulkan or gl.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// Rendering threads, each with its own renderer (the output does not depend on it).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=8))]
    pub renderers: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.n > 0, "--n must be at least 1");
    anyhow::ensure!(args.max_objects >= 1, "--max-objects must be at least 1");
    let (width, height) = super::render::parse_size(&args.size)?;
    let objects: ObjectSet = args.objects.parse().map_err(anyhow::Error::msg)?;
    let backend: Backend = args.backend.parse().map_err(anyhow::Error::msg)?;
    let catalog = Catalog::embedded();
    let pool = RendererPool::new(catalog, RenderOptions { backend }).context("starting the renderer")?;
    let cfg = DatasetConfig {
        n: args.n,
        first: args.first,
        seed: args.seed,
        width,
        height,
        randomize: args.randomize,
        max_objects: args.max_objects,
        objects,
        renderers: args.renderers as usize,
        ..DatasetConfig::default()
    };
    let bar = ProgressBar::new(args.n);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} images {per_sec} eta {eta}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let summary = dataset::write(&pool, &cfg, &args.out, &|k| bar.set_position(k))
        .with_context(|| format!("writing the dataset to {}", args.out.display()))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "wrote {} images and {} annotations to {} in {secs:.1} s ({:.0} images/s, {})",
        summary.images,
        summary.annotations,
        summary.annotations_file.display(),
        summary.images as f64 / secs.max(1e-9),
        pool.adapter()
    );
    Ok(())
}
