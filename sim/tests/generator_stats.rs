//! The generator's distribution over 30,000 L4 samples, checked against section 5.4.2.

use roep_sim::physics::SceneWorld;
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, SceneType};

#[test]
fn thirty_thousand_samples_follow_the_thesis_rules() {
    let c = Catalog::embedded();
    let config = GeneratorConfig::default();
    let t = config.thresholds;
    let g = Generator::new(c, config);
    let model = CameraModel::default();
    let n = 30_000u64;
    let (mut counts, mut yes) = ([0u64; 3], 0u64);
    for i in 0..n {
        let s = g.sample(2024, Level::L4, i);
        yes += s.truth as u64;
        assert_eq!(s.scene.contains(s.query), s.truth, "sample {i}: truth must match the scene");
        let w = SceneWorld::new(c, &s.scene);
        let start = Camera::of_pose(PoseIndex::START, model);
        match s.scene_type {
            SceneType::One => {
                counts[0] += 1;
                assert_eq!(s.scene.objects.len(), 1);
            }
            SceneType::TwoVisible => {
                counts[1] += 1;
                assert_eq!(s.scene.objects.len(), 2);
                for k in 0..2 {
                    assert!(w.view_of(k, &start).fraction >= t.visible, "sample {i}: object {k} not visible");
                }
            }
            SceneType::TwoOccluded => {
                counts[2] += 1;
                let hidden = w.view_of(1, &start).fraction;
                assert!(hidden < t.visible && hidden < t.occluded, "sample {i}: hidden object at {hidden}");
                let elsewhere = PoseIndex::all().skip(1).any(|p| w.view_of(1, &Camera::of_pose(p, model)).fraction >= t.visible);
                assert!(elsewhere, "sample {i}: hidden object never visible");
                let (big, small) = (c.get(s.scene.objects[0].id), c.get(s.scene.objects[1].id));
                assert!(big.category > small.category, "sample {i}: the larger object occludes");
            }
        }
    }
    for (k, &cnt) in counts.iter().enumerate() {
        let share = cnt as f64 / n as f64;
        assert!((share - 1.0 / 3.0).abs() < 0.015, "scene type {k} share {share}");
    }
    let rate = yes as f64 / n as f64;
    assert!((rate - 0.5).abs() < 0.015, "yes rate {rate}");
    eprintln!("type shares {:?}, yes rate {rate:.4}", counts.map(|c| c as f64 / n as f64));
}
