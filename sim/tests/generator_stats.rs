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
            SceneType::Clutter | SceneType::Count => panic!("sample {i}: L4 holds only its three scene types"),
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

/// L5-clutter's rules, on 2,000 samples: three to six distinct objects; the truth matches the
/// scene; every object is visible, partly hidden or hidden from the start pose as the generator
/// promises (anything not visible from the start is visible from some other pose); the hard
/// cases occur often enough to measure: a hidden target, several hidden objects, a hidden
/// target whose occluder is itself partly hidden.
#[test]
fn clutter_tables_follow_their_rules() {
    let c = Catalog::embedded();
    let config = GeneratorConfig::default();
    let t = config.thresholds;
    let g = Generator::new(c, config);
    let model = CameraModel::default();
    let start = Camera::of_pose(PoseIndex::START, model);
    let n = 2_000u64;
    let (mut yes, mut yes_hidden, mut two_hidden, mut chained) = (0u64, 0u64, 0u64, 0u64);
    let mut sizes = [0u64; 7];
    for i in 0..n {
        let s = g.sample(99, Level::L5, i);
        assert_eq!(s.scene_type, SceneType::Clutter);
        let objs = &s.scene.objects;
        assert!((3..=6).contains(&objs.len()), "sample {i}: {} objects", objs.len());
        sizes[objs.len()] += 1;
        let mut ids: Vec<_> = objs.iter().map(|o| o.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), objs.len(), "sample {i}: an object twice");
        assert_eq!(s.scene.contains(s.query), s.truth, "sample {i}: truth must match the scene");
        let w = SceneWorld::new(c, &s.scene);
        let frac: Vec<f32> = (0..objs.len()).map(|k| w.view_of(k, &start).fraction).collect();
        let mut hidden = 0;
        for (k, &f) in frac.iter().enumerate() {
            if f < t.visible {
                let elsewhere = PoseIndex::all().skip(1).any(|p| w.view_of(k, &Camera::of_pose(p, model)).fraction >= t.visible);
                assert!(elsewhere, "sample {i}: object {k} ({f:.2} from the start) is never visible");
            }
            hidden += (f < t.occluded) as u64;
        }
        two_hidden += (hidden >= 2) as u64;
        if s.truth {
            yes += 1;
            let k = objs.iter().position(|o| o.id == s.query).unwrap();
            if frac[k] < t.occluded {
                yes_hidden += 1;
                chained += frac.iter().any(|&f| f >= t.occluded && f < t.visible) as u64;
            }
        }
    }
    let share = |k: u64, of: u64| k as f64 / of.max(1) as f64;
    eprintln!(
        "yes {:.3}, hidden target among yes {:.3}, two or more hidden {:.3}, a partly hidden object beside a hidden target {:.3}, sizes {:?}",
        share(yes, n),
        share(yes_hidden, yes),
        share(two_hidden, n),
        share(chained, yes_hidden),
        &sizes[3..]
    );
    assert!((share(yes, n) - 0.5).abs() < 0.04, "yes rate {}", share(yes, n));
    assert!(share(yes_hidden, yes) > 0.25, "hidden targets {}", share(yes_hidden, yes));
    assert!(share(two_hidden, n) > 0.1, "tables with two hidden objects {}", share(two_hidden, n));
    assert!(share(chained, yes_hidden) > 0.05, "tables with a hidden target and a partly hidden object {}", share(chained, yes_hidden));
    assert!(sizes[3..].iter().all(|&k| k > n / 10), "object counts {:?}", &sizes[3..]);
}

/// L6-overall mixes L4's three scene types and clutter evenly.
#[test]
fn l6_mixes_four_scene_types() {
    let g = Generator::new(Catalog::embedded(), GeneratorConfig::default());
    let mut counts = std::collections::HashMap::new();
    let n = 2_000;
    for i in 0..n {
        *counts.entry(g.sample(5, Level::L6, i).scene_type).or_insert(0u64) += 1;
    }
    assert_eq!(counts.len(), 4);
    for (t, k) in counts {
        assert!((k as f64 / n as f64 - 0.25).abs() < 0.04, "{t:?}: {k}");
    }
}

/// C1/C2's rules, on 1,500 samples each: counts spread evenly over 0..=max; the count and truth
/// match the scene; the other objects are distinct, in view from the start and at least one is
/// larger than the goal; each instance is either in view from the start or hidden (and then in
/// view from some other pose), about 80% hidden; instances keep their gap. And what makes
/// counting possible: from every pose that sees an instance, its ray-cast box locates it on the
/// table within a few centimetres, well under the gap that separates instances.
#[test]
fn counting_tables_follow_their_rules() {
    use roep_sim::generator::INSTANCE_GAP;
    let c = Catalog::embedded();
    let config = GeneratorConfig::default();
    let t = config.thresholds;
    let g = Generator::new(c, config);
    let model = CameraModel::default();
    let start = Camera::of_pose(PoseIndex::START, model);
    let mut errors = Vec::new();
    for level in Level::COUNTING {
        let max = level.max_count().unwrap();
        let n = 1_500u64;
        let (mut by_count, mut hidden, mut instances) = (vec![0u64; max + 1], 0u64, 0u64);
        for i in 0..n {
            let s = g.sample(11, level, i);
            assert_eq!(s.scene_type, SceneType::Count);
            let count = s.count.expect("counting samples carry their count");
            by_count[count] += 1;
            let objs = &s.scene.objects;
            assert_eq!(objs.iter().filter(|o| o.id == s.query).count(), count, "{level} {i}");
            assert_eq!(s.truth, count > 0);
            let others: Vec<_> = objs.iter().filter(|o| o.id != s.query).collect();
            let mut ids: Vec<_> = others.iter().map(|o| o.id).collect();
            ids.sort();
            ids.dedup();
            assert_eq!(ids.len(), others.len(), "{level} {i}: another object twice");
            assert!(others.iter().any(|o| c.get(o.id).category > c.get(s.query).category), "{level} {i}: nothing larger");
            let w = SceneWorld::new(c, &s.scene);
            for (k, o) in objs.iter().enumerate() {
                let f = w.view_of(k, &start).fraction;
                if o.id != s.query {
                    assert!(f >= t.visible, "{level} {i}: other object {k} at {f}");
                    continue;
                }
                instances += 1;
                if f < t.visible {
                    assert!(f < t.occluded, "{level} {i}: instance {k} half hidden at {f}");
                    hidden += 1;
                    let elsewhere = PoseIndex::all().skip(1).any(|p| w.view_of(k, &Camera::of_pose(p, model)).fraction >= t.visible);
                    assert!(elsewhere, "{level} {i}: instance {k} never in view");
                }
                for (j, p) in objs.iter().enumerate().skip(k + 1) {
                    if p.id == s.query {
                        assert!(roep_sim::scene::apart(c, o, p, INSTANCE_GAP - 1e-4), "{level} {i}: instances {k} and {j} too close");
                    }
                }
                if i < 200 {
                    for pose in PoseIndex::all() {
                        let cam = Camera::of_pose(pose, model);
                        let v = w.view_of(k, &cam);
                        if let (true, Some(b)) = (v.fraction >= t.visible, v.bbox.filter(|b| !roep_sim::world::at_edge(*b, &model))) {
                            let [x, y] = cam.table_point(b).expect("a box on the table is below the horizon");
                            errors.push((x - o.x).hypot(y - o.y));
                        }
                    }
                }
            }
        }
        eprintln!("{level}: counts {by_count:?}, hidden {:.3} of {instances} instances", hidden as f64 / instances.max(1) as f64);
        for (k, &m) in by_count.iter().enumerate() {
            let share = m as f64 / n as f64;
            assert!((share - 1.0 / (max + 1) as f64).abs() < 0.04, "{level}: count {k} share {share}");
        }
        let share = hidden as f64 / instances as f64;
        assert!((share - 0.8).abs() < 0.05, "{level}: hidden share {share}");
    }
    errors.sort_by(f32::total_cmp);
    let q = |p: f64| errors[((errors.len() - 1) as f64 * p) as usize];
    eprintln!(
        "table_point error over {} sightings: median {:.3} m, 95% {:.3} m, 99% {:.3} m, max {:.3} m",
        errors.len(),
        q(0.5),
        q(0.95),
        q(0.99),
        q(1.0)
    );
    assert!(q(0.95) < 0.5 * INSTANCE_GAP, "95th percentile {}", q(0.95));
}
