//! The RL agent's `pixels` observation: cached views are the trained detector's class score maps
//! of the rendered view at each pose, one row per grid cell, and a pixels policy refuses views
//! that carry none.

use roep_agent::perception::Perception;
use roep_agent::policy::{EpisodeView, Policy, Question};
use roep_agent::rl::features::{Encoding, ScenePool};
use roep_agent::rl::{ModelConfig, RlModel, RlPolicy};
use roep_agent::robot::Robot;
use roep_agent::sim_robot::SimRobot;
use roep_render::{RenderOptions, RendererPool};
use roep_sim::generator::{Generator, Level};
use roep_sim::world::{Direction, N_POSES};
use roep_sim::Catalog;
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{DetectorPool, DetectorSpec};

#[test]
fn pixel_pools_hold_the_detector_features_of_every_pose_and_policies_need_them() {
    std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    let c = Catalog::embedded();
    let renderers = RendererPool::new(c, RenderOptions::default()).unwrap();
    let detectors = DetectorPool::new(DetectorSpec::Roep, c, RuntimeOptions { threads: 1 }, Default::default()).unwrap();
    let shape = detectors.feature_shape().expect("the trained detector's features have a fixed shape");
    let enc = Encoding::pixels(shape).expect("a square grid of class maps");
    let Encoding::Pixels { channels, grid } = enc else { unreachable!() };
    assert_eq!((channels, grid), (c.len(), 4), "the shipped detector: one 4x4 score map per catalog object");
    let per_view = enc.per_view();
    let generator = Generator::new(c, Default::default());
    let perception = Perception::new(c, std::sync::Arc::new(detectors), Some(&renderers)).unwrap();
    let pool = ScenePool::generate(&generator, enc, Level::L4, 3, 2, &perception).unwrap();
    assert_eq!(pool.len(), 2);
    for (i, cached) in pool.scenes.iter().enumerate() {
        assert_eq!(cached.feats.len(), N_POSES as usize * per_view);
        assert!(cached.mask.iter().all(|&m| m == 1.0));
        // Walking left from the start reaches pose 11, then 10: the same features as the pool's.
        let sample = generator.sample(3, Level::L4, i as u64);
        let mut robot = SimRobot::new(c, sample.scene, &perception).unwrap();
        for p in [0usize, 11, 10] {
            let obs = robot.observe().unwrap();
            assert_eq!(obs.pose.index(), p);
            assert_eq!(obs.features.as_ref().map(Vec::len), Some(channels * grid * grid), "trained perception carries features");
            let (mut f, mut m) = (vec![0.0; per_view], vec![0.0; enc.slots()]);
            enc.encode(c, &obs, &mut f, &mut m).unwrap();
            assert_eq!(&cached.feats[p * per_view..(p + 1) * per_view], &f[..], "scene {i} pose {p}");
            robot.execute(Direction::Left).unwrap();
        }
        let view = |p: usize| &cached.feats[p * per_view..(p + 1) * per_view];
        assert!(view(0).iter().all(|v| (0.0..=1.0).contains(v)), "scores and cell centres lie in [0, 1]");
        assert_ne!(view(0), view(6), "opposite sides of the table look different");
    }

    // A pixels policy on a ray-cast observation: a clear error, not a guess.
    let model = RlModel::new(ModelConfig::thesis(enc, c.len()), 0).unwrap();
    let mut policy = RlPolicy::new(c, model, "untrained (this test)");
    let sample = generator.sample(3, Level::L4, 0);
    let mut blind = SimRobot::ray_cast_default(c, sample.scene.clone());
    let obs = vec![blind.observe().unwrap()];
    let q = Question::about(c.get(sample.query));
    let view = EpisodeView { question: &q, observations: &obs, moves: 0, moves_left: 6 };
    let e = policy.decide(&view).unwrap_err().to_string();
    assert!(e.contains("carries no detector features"), "{e}");
    let mut seeing = SimRobot::new(c, sample.scene, &perception).unwrap();
    let obs = vec![seeing.observe().unwrap()];
    let view = EpisodeView { question: &q, observations: &obs, moves: 0, moves_left: 6 };
    policy.decide(&view).expect("an untrained policy still decides");
}
