//! `roep ros2 agent`: questions in, answers out. Each question on the question topic runs one
//! episode of the same loop as the simulator ([`run_episode`] with a [`Policy`]), with the
//! ROS 2 robot behind the `Robot` interface.
//!
//! Out: the answer (`yes` / `no`), each step's reasoning (for a robot's text-to-speech) and a
//! JSON status (`idle`, `thinking`, `moving`, `answered`, `failed`, `estop`).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use roep_agent::episode::{run_episode, Trace};
use roep_agent::policy::{Decision, DecisionObserver, EpisodeView, Observed, Policy, PolicyOutput, Question};
use roep_msgs::{type_names, StringMsg};
use roep_sim::Catalog;
use ros2_client::{Publisher, Subscription};
use serde_json::json;

use crate::error::Ros2Error;
use crate::node::Topic;
use crate::robot::Ros2Robot;
use crate::topics::Ros2Config;

/// How often the idle status is repeated, s.
const STATUS_PERIOD_S: f64 = 1.0;
/// How long the node stays up after its last question, ms.
const LINGER_MS: u64 = 500;

/// The agent as a ROS 2 node: answers each question on the question topic by running an episode on a [`Ros2Robot`].
pub struct AgentNode<'c> {
    robot: Ros2Robot,
    policy: Box<dyn Policy + 'c>,
    catalog: &'c Catalog,
    question: Topic<Subscription<StringMsg>>,
    answer: Topic<Publisher<StringMsg>>,
    reasoning: Topic<Publisher<StringMsg>>,
    status: Topic<Publisher<StringMsg>>,
    seed: u64,
    episodes: u64,
    on_outcome: Option<OnOutcome<'c>>,
}

/// What [`AgentNode::on_outcome`] calls.
pub type OnOutcome<'c> = Box<dyn FnMut(&Outcome) + 'c>;

/// One answered (or failed) question.
#[derive(Debug)]
pub struct Outcome {
    /// The question as received, trimmed.
    pub question: String,
    /// The episode's trace, or why the question was not answered.
    pub result: Result<Trace, String>,
}

impl<'c> AgentNode<'c> {
    /// Creates the robot and the agent's topics; episode `k` is seeded with `seed + k`.
    pub fn new(cfg: Ros2Config, policy: Box<dyn Policy + 'c>, catalog: &'c Catalog, seed: u64) -> Result<Self, Ros2Error> {
        let mut robot = Ros2Robot::new(cfg)?;
        let (t, q) = (robot.config().topics.clone(), robot.config().qos.clone());
        let node = robot.node_mut();
        let question = node.subscription(&t.question, type_names::STRING, &q.text)?;
        let answer = node.publisher(&t.answer, type_names::STRING, &q.text)?;
        let reasoning = node.publisher(&t.reasoning, type_names::STRING, &q.text)?;
        let status = node.publisher(&t.status, type_names::STRING, &q.text)?;
        Ok(AgentNode { robot, policy, catalog, question, answer, reasoning, status, seed, episodes: 0, on_outcome: None })
    }

    /// Calls `f` with each question's outcome as soon as it is known (to record it).
    pub fn on_outcome(&mut self, f: OnOutcome<'c>) {
        self.on_outcome = Some(f);
    }

    /// The ROS 2 robot the episodes drive.
    pub fn robot(&self) -> &Ros2Robot {
        &self.robot
    }

    /// Answers questions until `stop` is set or `max_questions` have been handled.
    pub fn run(&mut self, stop: Arc<AtomicBool>, max_questions: Option<u64>) -> Vec<Outcome> {
        self.robot.set_shutdown(stop.clone());
        let mut queue: VecDeque<String> = VecDeque::new();
        let mut outcomes = Vec::new();
        let mut last_status: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            if max_questions.is_some_and(|n| outcomes.len() as u64 >= n) {
                break;
            }
            self.robot.spin(Duration::from_millis(20));
            queue.extend(self.question.drain().into_iter().map(|m| m.data));
            let Some(text) = queue.pop_front() else {
                if last_status.is_none_or(|t| t.elapsed().as_secs_f64() >= STATUS_PERIOD_S) {
                    let state = if self.robot.estopped() { "estop" } else { "idle" };
                    publish_status(&self.status, json!({ "state": state, "pose": self.robot.pose().index() }));
                    last_status = Some(Instant::now());
                }
                continue;
            };
            let text = text.trim().to_string();
            tracing::info!(question = %text, "question");
            let outcome = self.answer_one(&text);
            if let Some(f) = &mut self.on_outcome {
                f(&outcome);
            }
            last_status = Some(Instant::now());
            outcomes.push(outcome);
        }
        // DDS sends asynchronously: linger so the last answer and status reach subscribers
        // before the participant goes away.
        let until = Instant::now() + Duration::from_millis(LINGER_MS);
        while Instant::now() < until {
            self.robot.spin(Duration::from_millis(20));
        }
        outcomes
    }

    fn answer_one(&mut self, text: &str) -> Outcome {
        let question = Question::new(text);
        if question.target(self.catalog).is_none() {
            let why = format!("I do not know the object in \"{text}\".");
            self.reasoning.publish_or_warn(StringMsg { data: why.clone() });
            publish_status(&self.status, json!({ "state": "failed", "question": text, "error": why }));
            return Outcome { question: text.into(), result: Err(why) };
        }
        if self.robot.estopped() {
            let why = "The emergency stop is engaged; release it to ask me.".to_string();
            publish_status(&self.status, json!({ "state": "estop", "question": text, "error": why }));
            return Outcome { question: text.into(), result: Err(why) };
        }
        publish_status(&self.status, json!({ "state": "thinking", "question": text, "pose": self.robot.pose().index() }));
        let seed = self.seed.wrapping_add(self.episodes);
        self.episodes += 1;
        let observer = Narrated { reasoning: &self.reasoning, status: &self.status, question: text };
        let mut narrated = Observed { inner: self.policy.as_mut(), observer };
        let result = run_episode(&mut self.robot, &mut narrated, &question, self.catalog, seed);
        match result {
            Ok(trace) => {
                let answer = trace.answer.to_string();
                self.answer.publish_or_warn(StringMsg { data: answer.clone() });
                publish_status(
                    &self.status,
                    json!({ "state": "answered", "question": text, "answer": answer, "moves": trace.moves,
                            "pose": trace.final_pose.index() }),
                );
                tracing::info!(answer, moves = trace.moves, "answered");
                Outcome { question: text.into(), result: Ok(trace) }
            }
            Err(e) => {
                let state = if self.robot.estopped() { "estop" } else { "failed" };
                let why = e.to_string();
                self.reasoning.publish_or_warn(StringMsg { data: format!("I had to stop: {why}") });
                publish_status(&self.status, json!({ "state": state, "question": text, "error": why }));
                tracing::warn!("episode failed: {why}");
                Outcome { question: text.into(), result: Err(why) }
            }
        }
    }
}

fn publish_status(p: &Topic<Publisher<StringMsg>>, v: serde_json::Value) {
    p.publish_or_warn(StringMsg { data: v.to_string() });
}

/// Says what the policy decided and why, as it decides.
struct Narrated<'a> {
    reasoning: &'a Topic<Publisher<StringMsg>>,
    status: &'a Topic<Publisher<StringMsg>>,
    question: &'a str,
}

impl DecisionObserver for Narrated<'_> {
    fn after(&mut self, view: &EpisodeView, out: &PolicyOutput) {
        self.reasoning.publish_or_warn(StringMsg { data: out.reasoning.clone() });
        if let Decision::Rotate(d) = out.decision {
            publish_status(
                self.status,
                json!({ "state": "moving", "question": self.question, "action": d.action_name(), "moves": view.moves }),
            );
        }
    }
}
