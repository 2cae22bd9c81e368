//! The chains with the real embedded model (SmolLM2-135M): few, short decisions, as it is slow.

use std::path::Path;

use roep_agent::policy::llm::{Chain, LlmConfig, LlmPolicy, PromptStyle, Relation, Sizes};
use roep_agent::{EpisodeView, Observation, Policy, Question};
use roep_agent::{Robot, SimRobot};
use roep_llm::{Cached, EmbeddedBackend, EmbeddedConfig, LlmBackend};
use roep_sim::catalog::Category;
use roep_sim::world::PoseIndex;
use roep_sim::{Catalog, Scenario};
use roep_vision::{BBox, Detection};

fn backend(dir: &Path) -> Box<dyn LlmBackend> {
    let cfg = EmbeddedConfig { threads: Some(1), ..EmbeddedConfig::default() };
    Box::new(Cached::new(EmbeddedBackend::load(&cfg).unwrap(), dir).unwrap())
}

#[test]
fn the_paper_chain_decides_table_a1_scenario_1_with_the_model() {
    let c = Catalog::embedded();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/table_a1_1.toml");
    let s = Scenario::load(&path, c).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut config = LlmConfig::new(Chain::Paper);
    config.max_tokens = 48;
    config.max_retries = 1;
    let mut policy = LlmPolicy::new(c, Some(backend(tmp.path())), config);
    let mut robot = SimRobot::ray_cast_default(c, s.scene.clone());
    let obs = vec![robot.observe().unwrap()];
    let q = Question::new(s.question.clone());
    let view = EpisodeView { question: &q, observations: &obs, moves: 0, moves_left: 6 };
    let out = policy.decide(&view).unwrap();
    let stats = policy.stats().snapshot();
    // A readable action, or the declared fallback after the re-ask, both counted.
    assert!(["rotate_left", "rotate_right", "stop_and_predict"].contains(&out.decision.action_name()));
    assert!(!out.reasoning.trim().is_empty());
    assert_eq!(stats.completions, 1 + stats.invalid_replies.min(1));
    assert_eq!(stats.fallbacks == 1, stats.invalid_replies == 2);
    eprintln!("decision {:?}; reasoning: {}", out.decision, out.reasoning);
}

#[test]
fn the_structured_chain_scores_three_size_choices_with_the_model() {
    let c = Catalog::embedded();
    let tmp = tempfile::tempdir().unwrap();
    let mut policy = LlmPolicy::new(c, Some(backend(tmp.path())), LlmConfig::new(Chain::Structured).sizes(Sizes::Ask));
    let j = policy.judge_size("Is there an eraser on the table?", c.by_name("eraser").unwrap(), &seen("laptop", 180.0)).unwrap();
    let scores = j.scores.expect("asked the model");
    assert!(scores.iter().all(|s| s.is_finite() && *s < 0.0), "{scores:?}");
    assert_eq!(j.categories, None);
    assert_eq!(policy.stats().snapshot().scorings, 1);
    eprintln!("laptop vs eraser: {:?} {scores:?}", j.relation);
}

fn seen(label: &str, x: f32) -> Detection {
    Detection { label: label.into(), score: 1.0, bbox: Some(BBox::from_corners(x - 20.0, 100.0, x + 20.0, 160.0)) }
}

/// Through roep's adapter the model is asked sizes in the format it was trained on: the
/// target's category once, then each object's, and the relation is their comparison.
#[test]
fn through_the_adapter_sizes_are_the_models_categories_and_are_recorded_per_decision() {
    let c = Catalog::embedded();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = EmbeddedConfig { threads: Some(1), adapter: Some(roep_llm::locate_adapter().unwrap()), ..EmbeddedConfig::default() };
    let backend = Box::new(Cached::new(EmbeddedBackend::load(&cfg).unwrap(), tmp.path()).unwrap());
    let mut config = LlmConfig::new(Chain::Structured).sizes(Sizes::Ask);
    config.prompt = PromptStyle::Roep;
    let mut policy = LlmPolicy::new(c, Some(backend), config);
    let q = Question::new("Is there an eraser on the table?");
    let obs = vec![Observation {
        pose: PoseIndex::new(0),
        detections: vec![seen("laptop", 180.0), seen("pencil", 60.0)],
        base: None,
        scan: None,
        image_path: None,
        features: None,
        frame: None,
    }];
    let view = EpisodeView { question: &q, observations: &obs, moves: 0, moves_left: 6 };
    let out = policy.decide(&view).unwrap();
    // One call for the eraser's size, one for each object's.
    assert_eq!(policy.stats().snapshot().scorings, 3);
    assert_eq!(out.sizes.len(), 2, "{:?}", out.sizes);
    let laptop = out.sizes.iter().find(|j| j.object == "laptop").unwrap();
    assert_eq!(laptop.categories, Some([Category::Small, Category::Large]), "{laptop:?}");
    assert_eq!(laptop.relation, Relation::Larger);
    let pencil = out.sizes.iter().find(|j| j.object == "pencil").unwrap();
    assert_eq!(pencil.relation, Relation::Similar, "{pencil:?}");
    assert_eq!(out.decision.action_name(), "rotate_right", "{}", out.reasoning);
    assert!(out.reasoning.contains("a laptop (large) is larger"), "{}", out.reasoning);
}
