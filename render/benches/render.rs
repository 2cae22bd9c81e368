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
    // Where a dataset image's time goes, phase by phase (same plans as the writer's).
    let cfg = DatasetConfig { seed: 7, ..DatasetConfig::default() };
    let plans: Vec<_> = (0..frames as u64).map(|i| dataset::plan(catalog, &cfg, i)).collect();
    let time_plans =
        |f: &mut dyn FnMut(&dataset::ImagePlan) -> Result<(), roep_render::RenderError>| -> Result<f64, roep_render::RenderError> {
            let mut v = Vec::with_capacity(plans.len());
            for p in &plans {
                let t = Instant::now();
                f(p)?;
                v.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Ok(median(v))
        };
    let plan_ms = {
        let mut v: Vec<f64> = (0..frames as u64)
            .map(|i| {
                let t = Instant::now();
                std::hint::black_box(dataset::plan(catalog, &cfg, i));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let prep_ms = time_plans(&mut |p| r.prepare_with(&p.scene, &p.look).map(|_| ()))?;
    let prepared_plans: Vec<_> = plans.iter().map(|p| r.prepare_with(&p.scene, &p.look)).collect::<Result<_, _>>()?;
    let mut i = 0;
    let base = time_plans(&mut |p| {
        i += 1;
        r.render_room(&prepared_plans[i - 1], &p.camera).map(|_| ())
    })?;
    let mut i = 0;
    let frame_alone = time_plans(&mut |p| {
        i += 1;
        r.render_with_alone(&prepared_plans[i - 1], &p.camera, true).map(|_| ())
    })?;
    let rgb = r.render(&prepared_plans[0], &plans[0].camera)?.rgb;
    let png_ms = time_plans(&mut |_| {
        roep_render::image::encode_png(cfg.width, cfg.height, png::ColorType::Rgb, png::BitDepth::Eight, &rgb, true)
            .map(|_| ())
            .map_err(|e| roep_render::RenderError::BadOption(e.to_string()))
    })?;
    println!("| dataset phase: plan an image | {plan_ms:.3} ms | {:.2} |", plan_ms / base);
    println!("| dataset phase: prepare its scene | {prep_ms:.3} ms | {:.2} |", prep_ms / base);
    println!("| dataset phase: frame + alone atlas (the writer's read-back) | {frame_alone:.2} ms | {:.2} |", frame_alone / base);
    println!("| dataset phase: PNG encode (fastest) | {png_ms:.2} ms | {:.2} |", png_ms / base);
    let n = std::env::var("ROEP_BENCH_IMAGES").ok().and_then(|s| s.parse().ok()).unwrap_or(600u64);
    drop(r);
    let pool = roep_render::RendererPool::new(catalog, RenderOptions::default())?;
    let mut one = 0.0;
    for renderers in [1usize, 2] {
        let dir = std::env::temp_dir().join(format!("roep-bench-dataset-{}-{renderers}", std::process::id()));
        let cfg = DatasetConfig { n, seed: 7, renderers, ..DatasetConfig::default() };
        let t = Instant::now();
        let summary = dataset::write(&pool, &cfg, &dir, &|_| {})?;
        let rate = n as f64 / t.elapsed().as_secs_f64();
        let _ = std::fs::remove_dir_all(&dir);
        if renderers == 1 {
            one = rate;
        }
        println!(
            "| dataset writer, 256x256, {n} images ({} annotations), {renderers} renderer(s) | {rate:.0} images/s | {:.2} of 1 renderer |",
            summary.annotations,
            rate / one
        );
    }
    Ok(())
}
