//! The chains with the real embedded model (SmolLM2-135M): few, short decisions, as it is slow.

use std::path::Path;

use roep_agent::policy::llm::{Chain, LlmConfig, LlmPolicy, Sizes};
use roep_agent::{EpisodeView, Policy, Question};
use roep_agent::{Robot, SimRobot};
use roep_llm::{Cached, EmbeddedBackend, EmbeddedConfig, LlmBackend};
use roep_sim::{Catalog, Scenario};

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
    let j = policy.judge_size(c.by_name("eraser").unwrap(), c.by_name("laptop").unwrap()).unwrap();
    let scores = j.scores.expect("asked the model");
    assert!(scores.iter().all(|s| s.is_finite() && *s < 0.0), "{scores:?}");
    assert_eq!(policy.stats().snapshot().scorings, 1);
    eprintln!("laptop vs eraser: {:?} {scores:?}", j.relation);
}
