//! The asking side: publish a question, collect the reasoning and statuses, wait for the
//! answer. Used by `roep ros2 ask` and by the end-to-end tests.

use std::time::{Duration, Instant};

use roep_msgs::{type_names, StringMsg};
use ros2_client::{Publisher, Subscription};

use crate::error::Ros2Error;
use crate::node::{Ros2Node, Topic};
use crate::topics::Ros2Config;

/// A ROS 2 node that asks the agent questions and collects its replies.
pub struct AskClient {
    node: Ros2Node,
    question: Topic<Publisher<StringMsg>>,
    answer: Topic<Subscription<StringMsg>>,
    reasoning: Topic<Subscription<StringMsg>>,
    status: Topic<Subscription<StringMsg>>,
    ground_truth: Topic<Subscription<StringMsg>>,
}

/// What came back for one question.
#[derive(Debug, Clone, Default)]
pub struct Reply {
    /// `yes` or `no`; `None` when the agent reported a failure instead.
    pub answer: Option<String>,
    /// The agent's reasoning sentences (each decision's, and why it stopped), in arrival order.
    pub reasoning: Vec<String>,
    /// JSON statuses, in arrival order.
    pub statuses: Vec<String>,
    /// The error of a `failed` / `estop` status, when the agent gave up.
    pub error: Option<String>,
    /// Wall seconds from publishing the question to the answer or failure.
    pub seconds: f64,
}

impl AskClient {
    /// Validates `cfg` and creates the `roep_ask` node with its question, answer, reasoning, status and ground-truth endpoints.
    pub fn new(cfg: &Ros2Config) -> Result<Self, Ros2Error> {
        cfg.validate()?;
        let mut node = Ros2Node::new("roep_ask", &cfg.network)?;
        let (t, q) = (&cfg.topics, &cfg.qos);
        let question = node.publisher(&t.question, type_names::STRING, &q.text)?;
        let answer = node.subscription(&t.answer, type_names::STRING, &q.text)?;
        let reasoning = node.subscription(&t.reasoning, type_names::STRING, &q.text)?;
        let status = node.subscription(&t.status, type_names::STRING, &q.text)?;
        let ground_truth = node.subscription(&t.ground_truth, type_names::STRING, &q.latched)?;
        Ok(AskClient { node, question, answer, reasoning, status, ground_truth })
    }

    /// Waits until the agent is heard (its periodic status), then asks and waits for the
    /// answer or a failure, all within `timeout`.
    pub fn ask(&mut self, text: &str, timeout: Duration) -> Result<Reply, Ros2Error> {
        let t0 = Instant::now();
        let mut reply = Reply::default();
        let timed_out = |what: &str| Ros2Error::Timeout(format!("{what} within {:.0} s", timeout.as_secs_f64()));
        // A volatile question is lost if sent before the agent subscribes; its status says it is up.
        while reply.statuses.is_empty() {
            if t0.elapsed() > timeout {
                return Err(timed_out("no agent status heard"));
            }
            self.node.wait(Duration::from_millis(20));
            reply.statuses.extend(self.status.drain().into_iter().map(|m| m.data));
        }
        self.answer.drain();
        self.reasoning.drain();
        self.question.publish(StringMsg { data: text.to_string() })?;
        let asked = Instant::now();
        loop {
            if t0.elapsed() > timeout {
                return Err(timed_out(&format!("no answer to \"{text}\"")));
            }
            self.node.wait(Duration::from_millis(20));
            reply.reasoning.extend(self.reasoning.drain().into_iter().map(|m| m.data));
            for s in self.status.drain() {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&s.data) {
                    let state = v["state"].as_str().unwrap_or_default();
                    if (state == "failed" || state == "estop") && v["question"] == text {
                        reply.error = Some(v["error"].as_str().unwrap_or("failed").to_string());
                    }
                }
                reply.statuses.push(s.data);
            }
            if let Some(a) = self.answer.latest() {
                reply.answer = Some(a.data);
            }
            if reply.answer.is_some() || reply.error.is_some() {
                // The last reasoning may trail the answer by a moment.
                self.node.wait(Duration::from_millis(50));
                reply.reasoning.extend(self.reasoning.drain().into_iter().map(|m| m.data));
                reply.seconds = asked.elapsed().as_secs_f64();
                return Ok(reply);
            }
        }
    }

    /// The simulator's ground truth (JSON), if one is published within `timeout`.
    pub fn ground_truth(&mut self, timeout: Duration) -> Option<serde_json::Value> {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            self.node.wait(Duration::from_millis(20));
            if let Some(m) = self.ground_truth.latest() {
                return serde_json::from_str(&m.data).ok();
            }
        }
        None
    }
}
