//! The structured chain with catalog sizes is table 5.2's rule: it must decide as the ideal
//! policy does, and it must not need a model to do so.

use roep_agent::eval::{factory, run_level, sim_robot, LevelResult};
use roep_agent::perception::Perception;
use roep_agent::policy::llm::{Chain, LlmConfig, LlmPolicy, Sizes};
use roep_agent::policy::{BuildContext, Policy, PolicySpec, SpecError};
use roep_agent::Decision;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};

#[test]
fn structured_with_catalog_sizes_decides_as_the_ideal_policy_on_200_l4_episodes() {
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let robot = sim_robot(c, Perception::ray_cast_default(c, Default::default()));
    let maker = PolicySpec::rule("ideal").with_max_objects(Some(2)).prepare(&BuildContext::new(c)).unwrap();
    let ideal = factory(&maker);
    // No backend: any step that asked the model would fail the episode.
    let structured = || -> Result<Box<dyn Policy + Send>, SpecError> {
        Ok(Box::new(LlmPolicy::new(c, None, LlmConfig::new(Chain::Structured).sizes(Sizes::Catalog).max_objects(Some(2)))))
    };
    let a = run_level(&g, Level::L4, 200, 5, &ideal, &robot, &|| {}).unwrap();
    let b = run_level(&g, Level::L4, 200, 5, &structured, &robot, &|| {}).unwrap();
    for (x, y) in a.iter().zip(&b) {
        let dx: Vec<Decision> = x.trace.steps.iter().map(|s| s.output.decision).collect();
        let dy: Vec<Decision> = y.trace.steps.iter().map(|s| s.output.decision).collect();
        assert_eq!(dx, dy, "episode {}: {:?}", x.index, y.trace.steps.last().map(|s| &s.output.reasoning));
    }
    let (ra, rb) = (LevelResult::from_records(Level::L4, &a), LevelResult::from_records(Level::L4, &b));
    assert_eq!(ra.accuracy, rb.accuracy);
    assert_eq!(ra.mean_moves, rb.mean_moves);
    assert!(ra.mean_moves > 0.0, "some episodes must move for the comparison to mean much");
    assert!(b.iter().any(|r| r.trace.steps[0].output.reasoning.contains("could hide")), "a readable chain");
}

#[test]
fn without_a_backend_the_model_steps_fail_cleanly() {
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let robot = sim_robot(c, Perception::ray_cast_default(c, Default::default()));
    let asking = || -> Result<Box<dyn Policy + Send>, SpecError> {
        Ok(Box::new(LlmPolicy::new(c, None, LlmConfig::new(Chain::Structured).sizes(Sizes::Ask))))
    };
    // L2 always shows two objects, none of them the target half the time: sizes must be asked.
    let r = run_level(&g, Level::L2, 20, 5, &asking, &robot, &|| {});
    assert!(r.is_err());
}

#[test]
fn a_size_asked_about_a_label_the_catalog_lacks_is_an_error_naming_it() {
    let c = Catalog::embedded();
    let mut policy = LlmPolicy::new(c, None, LlmConfig::new(Chain::Structured).sizes(Sizes::Catalog));
    let seen = roep_vision::Detection { label: "giraffe".into(), score: 0.9, bbox: None };
    let e = policy.judge_size("Is there an eraser on the table?", c.by_name("eraser").unwrap(), &seen).unwrap_err();
    assert!(e.to_string().contains("\"giraffe\""), "{e}");
    let laptop = roep_vision::Detection { label: "laptop".into(), score: 0.9, bbox: None };
    let j = policy.judge_size("Is there an eraser on the table?", c.by_name("eraser").unwrap(), &laptop).unwrap();
    assert_eq!((j.relation, j.by_model()), (roep_agent::policy::llm::Relation::Larger, false));
}
