//! The paper chain and its prompts without a model: the assembled initial prompt against a
//! golden file, and the loop (observations appended, re-asks, fallback) with a scripted backend.

use std::path::Path;
use std::sync::{Arc, Mutex};

use roep_agent::policy::llm::{Chain, LlmConfig, LlmPolicy, PromptSet};
use roep_agent::{run_episode, Decision, Question};
use roep_agent::{Robot, SimRobot};
use roep_llm::{BackendId, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Message, Prompt};
use roep_sim::{Catalog, Scenario};
use roep_vision::describe;

fn scenario(n: u32) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/table_a1_{n}.toml"));
    Scenario::load(&path, Catalog::embedded()).unwrap()
}

fn render(messages: &[Message]) -> String {
    messages.iter().map(|m| format!("### {}\n{}\n", m.role.as_str(), m.content)).collect()
}

#[test]
fn initial_prompt_of_table_a1_scenario_2_matches_the_golden_file() {
    let c = Catalog::embedded();
    let s = scenario(2);
    let mut robot = SimRobot::ray_cast_default(c, s.scene.clone());
    let first = robot.observe().unwrap();
    let description = describe(&first.detections, c);
    assert!(!description.contains("eraser"), "the eraser starts hidden: {description}");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../prompts");
    let text = render(&PromptSet::from_dir(&dir).initial_prompt(&s.question, &description));
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/llm_golden/table_a1_2_initial.txt");
    if std::env::var_os("ROEP_BLESS").is_some() {
        std::fs::write(&golden, &text).unwrap();
    }
    let want = std::fs::read_to_string(&golden).expect("golden file missing: run with ROEP_BLESS=1 to write it");
    assert_eq!(text, want, "the assembled prompt changed; if on purpose, rerun with ROEP_BLESS=1");
}

/// Replies from a script, recording every prompt it was given.
struct Scripted {
    replies: Vec<&'static str>,
    seen: Arc<Mutex<Vec<CompletionRequest>>>,
}

impl LlmBackend for Scripted {
    fn id(&self) -> BackendId {
        BackendId { kind: "scripted".into(), model: "test".into(), digest: None }
    }
    fn spec(&self) -> roep_llm::BackendSpec {
        roep_llm::BackendSpec::Http {
            base_url: "scripted".into(),
            model: "test".into(),
            api_key_env: None,
            constrain: Default::default(),
            timeout_ms: 1000,
        }
    }
    fn complete(&mut self, req: &CompletionRequest, _: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        let mut seen = self.seen.lock().unwrap();
        let text = self.replies.get(seen.len()).copied().unwrap_or("I am not sure.").to_string();
        seen.push(req.clone());
        Ok(Completion {
            text,
            prompt_tokens: 0,
            completion_tokens: 0,
            finish: FinishReason::Stop,
            elapsed: Default::default(),
            cached: false,
            parsed: None,
        })
    }
    fn score_choices(&mut self, _: &Prompt, _: &[String]) -> Result<Vec<f64>, LlmError> {
        Err(LlmError::Unsupported("scripted".into()))
    }
}

fn run(n: u32, replies: Vec<&'static str>) -> (roep_agent::Trace, Vec<CompletionRequest>, roep_agent::policy::llm::LlmStatsSnapshot) {
    let c = Catalog::embedded();
    let s = scenario(n);
    let seen = Arc::new(Mutex::new(Vec::new()));
    let backend = Scripted { replies, seen: seen.clone() };
    let mut policy = LlmPolicy::new(c, Some(Box::new(backend)), LlmConfig::new(Chain::Paper));
    let mut robot = SimRobot::ray_cast_default(c, s.scene.clone());
    let trace = run_episode(&mut robot, &mut policy, &Question::new(s.question.clone()), c, 1).unwrap();
    let stats = policy.stats().snapshot();
    let seen = seen.lock().unwrap().clone();
    (trace, seen, stats)
}

fn chat(req: &CompletionRequest) -> &[Message] {
    match &req.prompt {
        Prompt::Chat(m) => m,
        Prompt::Raw(_) => panic!("the paper chain sends chats"),
    }
}

#[test]
fn each_move_appends_the_new_observation_and_the_reply_acted_on() {
    let (trace, reqs, stats) =
        run(2, vec!["The eraser is smaller than the laptop. Action: rotate_right", "Action: stop_and_predict => Answer: yes"]);
    assert_eq!(trace.moves, 1);
    assert_eq!(trace.steps[0].output.decision, Decision::Rotate(roep_sim::world::Direction::Right));
    assert_eq!(trace.answer, roep_agent::Answer::YES);
    let second = chat(&reqs[1]);
    assert_eq!(second.len(), 4, "system, question, reply, observation");
    assert_eq!(second[2].content, "The eraser is smaller than the laptop. Action: rotate_right");
    assert!(second[3].content.starts_with("Observation: I see "), "{}", second[3].content);
    assert!(reqs[0].stop.iter().any(|s| s == "Observation:"));
    assert_eq!((stats.completions, stats.invalid_replies, stats.fallbacks), (2, 0, 0));
}

#[test]
fn an_unreadable_reply_is_asked_again_then_falls_back() {
    // One bad reply, then a good one.
    let (trace, reqs, stats) = run(1, vec!["Hmm.", "Action: stop_and_predict => Answer: yes"]);
    assert_eq!(trace.answer, roep_agent::Answer::YES);
    assert_eq!((stats.invalid_replies, stats.fallbacks), (1, 0));
    let retry = chat(&reqs[1]);
    assert!(retry.last().unwrap().content.contains("could not read an action"), "{:?}", retry.last());
    assert!(trace.steps[0].output.reasoning.contains("invalid"), "{}", trace.steps[0].output.reasoning);
    // Never a readable reply: two re-asks, then the fallback answers from the sightings
    // (scenario 1 asks for the pencil, which is in view).
    let (trace, reqs, stats) = run(1, vec![]);
    assert_eq!(reqs.len(), 3);
    assert_eq!((stats.invalid_replies, stats.fallbacks), (3, 1));
    assert_eq!(trace.answer, roep_agent::Answer::YES);
    assert!(trace.steps[0].output.reasoning.starts_with("Fallback"));
    // Scenario 3 asks for a laptop that is not there: the fallback says no.
    let (trace, _, _) = run(3, vec![]);
    assert_eq!(trace.answer, roep_agent::Answer::NO);
}
