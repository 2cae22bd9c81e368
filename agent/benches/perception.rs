//! Ground-truth perception per view: ray-cast visibility (the baseline, what `eval` uses by
//! default) against rendered instance masks (`--perception mask`), each through the
//! ground-truth detector and the scene description. Medians over L4 scenes at all 12 poses, on
//! one thread. `cargo bench -p roep-agent --bench perception`

use roep_render::{RenderOptions, Renderer};
use roep_sim::physics::SceneWorld;
use roep_sim::visibility::Thresholds;
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};
use roep_vision::{describe, GroundTruthDetector};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenes: u64 = std::env::var("ROEP_BENCH_SCENES").ok().and_then(|s| s.parse().ok()).unwrap_or(40);
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let det = GroundTruthDetector::new(Thresholds::default());
    let mut r = Renderer::new(c, &RenderOptions::default())?;
    let samples: Vec<_> = (0..scenes).map(|i| g.sample(3, Level::L4, i).scene).collect();
    let cams: Vec<Camera> = (0..12).map(|k| Camera::of_pose(PoseIndex::new(k), CameraModel::default())).collect();
    let (mut world_ms, mut prep_ms, mut ray, mut mask, mut mask_desc) = (vec![], vec![], vec![], vec![], vec![]);
    let mut seen = 0usize;
    for (i, scene) in samples.iter().enumerate() {
        let t = Instant::now();
        let world = SceneWorld::new(c, scene);
        world_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let prepared = r.prepare(scene)?;
        prep_ms.push(t.elapsed().as_secs_f64() * 1e3);
        for cam in &cams {
            let t = Instant::now();
            let d = det.detect(c, scene, &world.views(cam), &cam.model, i as u64);
            ray.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let (frame, alone) = r.render_with_alone(&prepared, cam, false)?;
            let views = roep_render::views_from(&frame.mask, &alone, cam.model.width);
            let m = det.detect(c, scene, &views, &cam.model, i as u64);
            mask.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            std::hint::black_box(describe(&m, c));
            mask_desc.push(t.elapsed().as_secs_f64() * 1e3 + mask.last().copied().unwrap_or(0.0));
            seen += d.len() + m.len();
        }
    }
    let base = median(ray.clone());
    println!("ground-truth perception on {}, {} L4 scenes x 12 poses, 256x256, one thread ({seen} detections)", r.adapter(), scenes);
    println!("| step | median | views/s | vs ray cast |");
    println!("|---|---|---|---|");
    let row = |name: &str, ms: f64, per_view: bool| {
        let rate = if per_view { format!("{:.0}", 1e3 / ms) } else { "-".into() };
        println!("| {name} | {ms:.3} ms | {rate} | {:.1}x |", ms / base);
    };
    row("ray-cast views + detector (baseline)", base, true);
    row("rendered mask + alone atlas + detector", median(mask), true);
    row("... + scene description", median(mask_desc), true);
    row("per scene: physics world for the ray casts", median(world_ms), false);
    row("per scene: renderer upload", median(prep_ms), false);
    Ok(())
}
