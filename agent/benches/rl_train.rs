//! Training throughput of the RL baseline: scene-pool generation and episodes per second of
//! REINFORCE and PPO updates, batched on all cores, for the `detections` observation (ray-cast
//! ground truth) and the `pixels` one (rendered views through the shipped detector's score maps).
//! `cargo bench -p roep-agent --bench rl_train` (RL_BENCH_EPISODES sets the episodes per
//! algorithm, default 20000).

use std::time::Instant;

use roep_agent::perception::Perception;
use roep_agent::rl::features::{Encoding, ScenePool};
use roep_agent::rl::train::{Algo, Curriculum, TrainConfig, Trainer};
use roep_agent::rl::{ModelConfig, RewardKind, RlModel};
use roep_render::{RenderOptions, RendererPool};
use roep_sim::generator::{Generator, Level};
use roep_sim::Catalog;
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{DetectorPool, DetectorSpec};

fn main() {
    let episodes: usize = std::env::var("RL_BENCH_EPISODES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let catalog = Catalog::embedded();
    let generator = Generator::new(catalog, Default::default());
    let enc = Encoding::detections(catalog);
    let ray = Perception::ray_cast_default(catalog, Default::default());
    let threads = rayon::current_num_threads();
    println!("RL training throughput ({threads} rayon threads; shared machine: other builds may run)");
    println!("{:<34} {:>10} {:>10} {:>12}", "what", "items", "seconds", "per second");
    let t = Instant::now();
    let pool = ScenePool::generate(&generator, enc, Level::L4, 1, 2000, &ray).expect("ray casts");
    let s = t.elapsed().as_secs_f64();
    println!("{:<34} {:>10} {:>10.2} {:>12.0}", "scene pool (12 views per scene)", pool.len(), s, pool.len() as f64 / s);
    for (algo, batch) in [(Algo::Reinforce, 128), (Algo::Reinforce, 512), (Algo::Ppo, 512)] {
        let cfg = TrainConfig {
            algo,
            reward: RewardKind::Ch5,
            curriculum: Curriculum::None,
            episodes,
            batch,
            pool: 2000,
            val_episodes: 200,
            eval_every: usize::MAX / 2,
            ..Default::default()
        };
        let model = RlModel::new(ModelConfig::thesis(enc, catalog.len()), 0).expect("model");
        let trainer = Trainer::new(cfg, &generator, ray.clone(), enc);
        let out = trainer.run(model, &mut |_| {}).expect("training");
        println!(
            "{:<34} {:>10} {:>10.2} {:>12.0}",
            format!("{algo} updates, batch {batch}"),
            episodes,
            out.train_seconds,
            out.episodes_per_second(episodes)
        );
    }

    // Pixels: each view is rendered and run through the detector once, then cached.
    let renderers = RendererPool::new(catalog, RenderOptions::default()).expect("a renderer (Vulkan or GL)");
    let detectors =
        DetectorPool::new(DetectorSpec::Roep, catalog, RuntimeOptions { threads: 1 }, Default::default()).expect("the detector loads");
    let pixels = Encoding::pixels(detectors.feature_shape().expect("fixed features")).expect("square score maps");
    let sensing = Perception::new(catalog, std::sync::Arc::new(detectors), Some(&renderers)).expect("a renderer is given");
    let scenes = 200;
    let cfg = TrainConfig {
        algo: Algo::Reinforce,
        reward: RewardKind::Ch5,
        curriculum: Curriculum::None,
        episodes,
        batch: 128,
        pool: scenes,
        val_episodes: 20,
        eval_every: usize::MAX / 2,
        ..Default::default()
    };
    let model = RlModel::new(ModelConfig::thesis(pixels, catalog.len()), 0).expect("model");
    let out = Trainer::new(cfg, &generator, sensing, pixels).run(model, &mut |_| {}).expect("training");
    let views = (scenes + 20) * roep_sim::world::N_POSES as usize;
    println!(
        "{:<34} {:>10} {:>10.2} {:>12.0}",
        "pixels: views rendered + detected",
        views,
        out.pool_seconds,
        views as f64 / out.pool_seconds
    );
    println!(
        "{:<34} {:>10} {:>10.2} {:>12.0}",
        "pixels: reinforce updates, b 128",
        episodes,
        out.train_seconds,
        out.episodes_per_second(episodes)
    );
}
