//! The whole loop over DDS on loopback, in one process: the simulator node drives its base
//! from the agent's /cmd_vel, and the agent answers a question that needs a move.

mod common;

use std::time::Duration;

use common::*;
use roep_ros2::{AskClient, SimOptions};

#[test]
fn the_agent_drives_around_the_occluder_and_answers_over_dds() {
    let cfg = config(91);
    // Scenario 2: the eraser hides behind the laptop from the start pose.
    let (scene, scenario) = scenario("table_a1_2.toml");
    assert!(scenario.truth);
    // On the nominal start pose the laptop stands right of the image centre, so `ideal` turns right,
    // which reveals the eraser in one move (a 5 degree start jitter can flip that choice).
    let sim = spawn_sim(cfg.clone(), scene, SimOptions { seed: 1, jitter: false, ..SimOptions::default() });
    let agent = spawn_agent(cfg.clone(), 1);
    let mut client = AskClient::new(&cfg).unwrap();
    let truth = client.ground_truth(Duration::from_secs(10)).expect("the sim publishes its ground truth");
    let reply = client.ask(&scenario.question, TEST_LIMIT).expect("an answer within the limit");
    let outcomes = agent.join_within(Duration::from_secs(5)).expect("the agent ends after one question");
    let stats = sim.finish();

    assert_eq!(reply.error, None, "{reply:?}");
    assert_eq!(reply.answer.as_deref(), truth["answer"].as_str(), "{reply:?}");
    assert_eq!(reply.answer.as_deref(), Some("yes"));
    let (answer, moves) = outcomes[0].1.clone().expect("answered");
    assert_eq!(answer, roep_agent::Answer::YES);
    assert!(moves >= 1, "the eraser is only seen after a move");
    assert!(reply.statuses.iter().any(|s| s.contains("\"state\":\"moving\"")), "{:?}", reply.statuses);
    assert!(reply.reasoning.len() >= 2, "reasoning for each decision: {:?}", reply.reasoning);
    assert!(stats.commands > 100, "the base was driven from /cmd_vel: {stats:?}");
    assert_eq!(stats.stale_stops, 0, "{stats:?}");
}
