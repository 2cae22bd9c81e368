//! `cargo bench -p roep-render`: frame times of the renderer and the dataset writer's rate,
//! as a table of medians, each against a baseline measured in the same run (a frame of the
//! empty room, same targets and readback).

use roep_render::dataset::{self, DatasetConfig};
use roep_render::{mask_views, RenderOptions, Renderer};
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::var("ROEP_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(200);
    let catalog = Catalog::embedded();
    let t0 = Instant::now();
    let mut r = Renderer::new(catalog, &RenderOptions::default())?;
    let cold = t0.elapsed().as_secs_f64() * 1e3;
    let generator = Generator::new(catalog, GeneratorConfig::default());
    let scenes: Vec<_> = (0..24).map(|i| generator.sample(1, Level::L4, i).scene).collect();
    let prepared: Vec<_> = scenes.iter().map(|s| r.prepare(s)).collect::<Result<_, _>>()?;
    println!("roep-render bench on {} ({frames} frames per row, L4 scenes, poses 0..11)", r.adapter());
    println!("| measurement | median | vs baseline |");
    println!("|---|---|---|");
    println!("| cold start: device, pipelines, catalog meshes | {cold:.1} ms | |");
    for (w, h) in [(256u32, 256u32), (640, 480)] {
        let model = CameraModel { width: w, height: h, ..CameraModel::default() };
        let cam = |k: usize| Camera::of_pose(PoseIndex::new(k as i64), model);
        // Warm up the targets of this size.
        r.render(&prepared[0], &cam(0))?;
        let time = |f: &mut dyn FnMut(usize) -> Result<(), roep_render::RenderError>| -> Result<f64, roep_render::RenderError> {
            let mut v = Vec::with_capacity(frames);
            for k in 0..frames {
                let t = Instant::now();
                f(k)?;
                v.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Ok(median(v))
        };
        let base = time(&mut |k| r.render_room(&prepared[k % 24], &cam(k)).map(|_| ()))?;
        let full = time(&mut |k| r.render(&prepared[k % 24], &cam(k)).map(|_| ()))?;
        let masks = time(&mut |k| mask_views(&mut r, &prepared[k % 24], &cam(k)).map(|_| ()))?;
        println!("| {w}x{h} baseline: empty room, RGB+depth+mask read back | {base:.2} ms | 1.00 |");
        println!("| {w}x{h} frame: RGB+depth+mask | {full:.2} ms | {:.2} |", full / base);
        println!("| {w}x{h} mask views: mask + alone atlas | {masks:.2} ms | {:.2} |", masks / base);
    }
    let n = std::env::var("ROEP_BENCH_IMAGES").ok().and_then(|s| s.parse().ok()).unwrap_or(600u64);
    let dir = std::env::temp_dir().join(format!("roep-bench-dataset-{}", std::process::id()));
    let cfg = DatasetConfig { n, seed: 7, ..DatasetConfig::default() };
    let t = Instant::now();
    let summary = dataset::write(&mut r, catalog, &cfg, &dir, &|_| {})?;
    let secs = t.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    println!("| dataset writer, 256x256, {n} images ({} annotations) | {:.0} images/s | |", summary.annotations, n as f64 / secs);
    Ok(())
}
