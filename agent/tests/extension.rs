//! Each extension point is one file and one registration line: a new rule policy (registered
//! in the rules the specs are parsed and built against) and a new detector (handed to the
//! robot's perception) work through the same paths as the built-in ones.

#[path = "extension/half_blind.rs"]
mod half_blind;
#[path = "extension/look_left.rs"]
mod look_left;

use std::sync::Arc;

use roep_agent::eval::{factory, run_level, sim_robot, LevelResult};
use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec, Rules};
use roep_agent::robot::Robot;
use roep_agent::SimRobot;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario};

#[test]
fn a_new_rule_policy_is_one_file_and_one_registration_line() {
    let c = Catalog::embedded();
    let mut ctx = BuildContext::new(c);
    ctx.rules = Rules::default().with(look_left::RULE); // the registration line
    let spec = PolicySpec::parse("look-left", &ctx.rules).expect("the new name parses");
    assert!(PolicySpec::parse("look-left", &Rules::default()).is_err(), "unregistered, it is unknown");
    let maker = spec.prepare(&ctx).unwrap();
    let g = Generator::new(c, GeneratorConfig::default());
    let robot = sim_robot(c, Perception::ray_cast_default(c, Default::default()));
    let records = run_level(&g, Level::L4, 50, 3, &factory(&maker), &robot, &|| {}).unwrap();
    let r = LevelResult::from_records(Level::L4, &records);
    assert_eq!(r.mean_moves, 1.0, "exactly one look left per episode");
    assert!(records.iter().all(|e| e.trace.spec == spec && e.trace.policy == "look-left"), "traces record the new spec");
}

#[test]
fn a_new_detector_is_one_file_and_one_registration_line() {
    let c = Catalog::embedded();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/table_a1_1.toml");
    let s = Scenario::load(&path, c).unwrap();
    let seeing = SimRobot::ray_cast_default(c, s.scene.clone()).observe().unwrap();
    let perception = Perception::new(c, Arc::new(half_blind::HalfBlind), None).unwrap(); // the registration line
    let half = SimRobot::new(c, s.scene, &perception).unwrap().observe().unwrap();
    assert!(
        !half.detections.is_empty() && half.detections.len() < seeing.detections.len(),
        "{:?} vs {:?}",
        half.detections,
        seeing.detections
    );
    assert!(half.detections.iter().all(|d| d.bbox.unwrap().center().0 >= 128.0));
}
