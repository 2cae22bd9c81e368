//! Helpers for the network tests: nodes on their own threads, on a domain of their own.

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use roep_agent::policy::{BuildContext, PolicySpec};
use roep_ros2::{AgentNode, Outcome, Ros2Config, SchematicImage, SimNode, SimOptions, SimScene, SimStats};
use roep_sim::{Catalog, Scenario};
use roep_vision::RayCastPerception;

/// Every network test bounds itself by this.
pub const TEST_LIMIT: Duration = Duration::from_secs(60);

pub fn config(domain_id: u16) -> Ros2Config {
    let mut c = Ros2Config::default();
    c.network.domain_id = domain_id;
    c
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("ros2/ sits in the workspace").to_path_buf()
}

pub fn scenario(file: &str) -> (SimScene, Scenario) {
    let path = repo_root().join("scenarios").join(file);
    let s = Scenario::load(&path, Catalog::embedded()).expect("scenario loads");
    let scene = SimScene { scene: s.scene.clone(), source: file.into(), question: Some(s.question.clone()), answer: Some(s.truth) };
    (scene, s)
}

/// A running node and the flag that stops it.
pub struct Running<T> {
    pub stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<T>>,
}

impl<T> Running<T> {
    pub fn finish(mut self) -> T {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().expect("joined once").join().expect("node thread panicked")
    }
    pub fn is_finished(&self) -> bool {
        self.handle.as_ref().is_none_or(|h| h.is_finished())
    }
    /// Waits for the node to end on its own, within `limit`.
    pub fn join_within(mut self, limit: Duration) -> Option<T> {
        let t0 = Instant::now();
        let h = self.handle.take().expect("joined once");
        while !h.is_finished() {
            if t0.elapsed() > limit {
                self.stop.store(true, Ordering::Relaxed);
                let _ = h.join();
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        h.join().ok()
    }
}

impl<T> Drop for Running<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

pub fn spawn_sim(cfg: Ros2Config, scene: SimScene, opts: SimOptions) -> Running<SimStats> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let handle = std::thread::spawn(move || {
        let mut sim = SimNode::new(cfg, Catalog::embedded(), scene, opts, RayCastPerception::default(), Box::new(SchematicImage))
            .expect("sim node starts");
        sim.run(&s)
    });
    Running { stop, handle: Some(handle) }
}

/// Each question with its answer and moves, or why it failed.
pub type Answers = Vec<(String, Result<(roep_agent::Answer, usize), String>)>;

/// The agent with the `ideal` policy; it ends after `questions` questions.
pub fn spawn_agent(cfg: Ros2Config, questions: u64) -> Running<Answers> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let handle = std::thread::spawn(move || {
        let c = Catalog::embedded();
        let policy = PolicySpec::rule("ideal").prepare(&BuildContext::new(c)).and_then(|m| m.build()).expect("ideal is a baseline");
        let mut agent = AgentNode::new(cfg, policy, c, 0).expect("agent node starts");
        let out: Vec<Outcome> = agent.run(s, Some(questions));
        out.into_iter().map(|o| (o.question, o.result.map(|t| (t.answer, t.moves)))).collect()
    });
    Running { stop, handle: Some(handle) }
}
