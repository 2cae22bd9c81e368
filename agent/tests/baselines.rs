//! The baselines against the thesis's pattern (table 5.4) on moderately sized runs.

use roep_agent::eval::{factory, run_level, sim_robot, LevelResult};
use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};

fn result(policy: &str, level: Level, n: u64) -> LevelResult {
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let robot = sim_robot(c, Perception::ray_cast_default(c, Default::default()));
    let maker = PolicySpec::rule(policy).with_max_objects(Some(2)).prepare(&BuildContext::new(c)).unwrap();
    let records = run_level(&g, level, n, 77, &factory(&maker), &robot, &|| {}).unwrap();
    LevelResult::from_records(level, &records)
}

#[test]
fn ideal_is_near_perfect_with_few_moves() {
    for level in Level::ALL {
        let r = result("ideal", level, 1500);
        assert!(r.accuracy >= 0.995, "{level}: {r:?}");
        if level == Level::L4 {
            assert!(r.mean_moves <= 0.5, "{r:?}");
        }
        if level == Level::L2 {
            assert_eq!(r.mean_moves, 0.0, "two visible objects: predict directly");
        }
    }
}

#[test]
fn passive_fails_on_occlusion_and_exhaustive_does_not() {
    let passive = result("passive", Level::L3, 1500);
    let exhaustive = result("exhaustive", Level::L3, 600);
    assert!(passive.accuracy < 0.85, "{passive:?}");
    assert!(exhaustive.accuracy >= 0.97, "{exhaustive:?}");
    assert_eq!(exhaustive.mean_moves, 6.0);
    assert_eq!(passive.mean_moves, 0.0);
    let random = result("random", Level::L1, 1500);
    assert!((random.mean_moves - 1.82).abs() < 0.12, "{random:?}");
}
