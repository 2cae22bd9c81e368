//! Agreement of mask visibility (pixels seen / pixels alone) with `roep_sim`'s ray-cast
//! visibility (surface samples seen / seen alone) over L4 scenes from all 12 poses: the share
//! of objects on which both agree about visible-or-not at the 0.5 threshold, and the mean
//! absolute difference of the fractions.
//!
//! `cargo run --release -p roep-render --example mask_agreement -- [scenes=834] [seed=0]`

use roep_render::{mask_views, RenderOptions, Renderer};
use roep_sim::physics::SceneWorld;
use roep_sim::visibility::Thresholds;
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let scenes: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(834);
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(0);
    let catalog = Catalog::embedded();
    let generator = Generator::new(catalog, GeneratorConfig::default());
    let mut renderer = Renderer::new(catalog, &RenderOptions::default())?;
    let threshold = Thresholds::default().visible;
    let model = CameraModel::default();
    let (mut n, mut agree, mut abs_sum) = (0u64, 0u64, 0f64);
    // Confusion counts: [ray visible][mask visible].
    let mut confusion = [[0u64; 2]; 2];
    let (mut t_mask, mut t_ray) = (0f64, 0f64);
    let mut worst: Vec<(f32, String)> = Vec::new();
    let mut scene_poses = 0u64;
    for index in 0..scenes {
        let sample = generator.sample(seed, Level::L4, index);
        let world = SceneWorld::new(catalog, &sample.scene);
        let prepared = renderer.prepare(&sample.scene)?;
        for pose in PoseIndex::all() {
            let cam = Camera::of_pose(pose, model);
            let t0 = Instant::now();
            let masks = mask_views(&mut renderer, &prepared, &cam)?;
            let t1 = Instant::now();
            let rays = world.views(&cam);
            t_ray += t1.elapsed().as_secs_f64();
            t_mask += (t1 - t0).as_secs_f64();
            scene_poses += 1;
            for (i, (m, r)) in masks.iter().zip(&rays).enumerate() {
                let (vm, vr) = (m.fraction >= threshold, r.fraction >= threshold);
                confusion[vr as usize][vm as usize] += 1;
                agree += (vm == vr) as u64;
                let d = (m.fraction - r.fraction).abs();
                abs_sum += d as f64;
                n += 1;
                if d > 0.3 {
                    worst.push((
                        d,
                        format!(
                            "scene {index} {pose} object {i} ({}): mask {:.2} ray {:.2}",
                            catalog.get(sample.scene.objects[i].id).name,
                            m.fraction,
                            r.fraction
                        ),
                    ));
                }
            }
        }
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("mask vs ray-cast visibility on {} ({scene_poses} scene-poses, {n} object views, L4 seed {seed})", renderer.adapter());
    println!("| measure | value |");
    println!("|---|---|");
    println!("| visible/not agreement at {threshold} | {:.2}% |", 100.0 * agree as f64 / n.max(1) as f64);
    println!("| mean abs fraction difference | {:.4} |", abs_sum / n.max(1) as f64);
    println!("| ray visible, mask not | {} |", confusion[1][0]);
    println!("| mask visible, ray not | {} |", confusion[0][1]);
    println!("| both visible / both hidden | {} / {} |", confusion[1][1], confusion[0][0]);
    println!("| views with abs difference > 0.3 | {} |", worst.len());
    println!("| ms per scene-pose, masks (scene + alone atlas) | {:.2} |", 1e3 * t_mask / scene_poses.max(1) as f64);
    println!("| ms per scene-pose, ray casts | {:.2} |", 1e3 * t_ray / scene_poses.max(1) as f64);
    for (_, w) in worst.iter().take(8) {
        println!("  largest: {w}");
    }
    Ok(())
}
