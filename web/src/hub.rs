//! Where live updates meet the pages watching them: the state of the current episode and
//! evaluation, and a broadcast of every change, numbered, so a tab that joins late gets the
//! state so far and then only what is new.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use serde::Serialize;
use tokio::sync::broadcast;

use crate::evaluation::EvalState;
use crate::live::{AnswerInfo, EpisodeState, StepInfo, ViewInfo};

/// Messages a slow tab may fall behind by before it is sent the whole state again. A view's
/// message holds its PNG (about 10 KB for a 256x256 render), so this also bounds what the
/// backlog keeps: a few MB.
const BACKLOG: usize = 1024;
/// Episodes whose views are kept in memory (the current one and the one before).
const EPISODES_KEPT: usize = 2;

/// A change as sent: its number and its JSON.
pub type Message = Arc<(u64, String)>;

/// The PNGs of one episode's views, by number.
type EpisodeViews = (u64, Vec<Option<Arc<Vec<u8>>>>);

/// One change, as the pages receive it.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// A new episode started.
    Episode {
        /// The episode as it starts.
        state: Box<EpisodeState>,
    },
    /// The robot looked.
    View {
        /// The episode's id.
        episode: u64,
        /// The view.
        view: ViewInfo,
        /// The PNG, base64: sent with the event so a watching page needs no second request
        /// (a tab that joins later fetches it from the view's URL).
        #[serde(skip_serializing_if = "Option::is_none")]
        png: Option<String>,
        /// The table drawn top-down with the robot where it is now.
        topdown: String,
    },
    /// A decision is being made.
    Thinking {
        /// The episode's id.
        episode: u64,
        /// The decision's number, from 0.
        step: usize,
    },
    /// A piece of reasoning as the model writes it.
    Token {
        /// The episode's id.
        episode: u64,
        /// The text.
        text: String,
    },
    /// A decision was made.
    Decision {
        /// The episode's id.
        episode: u64,
        /// The decision.
        step: StepInfo,
    },
    /// The robot moved.
    Move {
        /// The episode's id.
        episode: u64,
        /// How the move went.
        report: roep_agent::robot::MoveReport,
        /// The table drawn top-down with the robot's path so far.
        topdown: String,
    },
    /// The robot answered.
    Answer {
        /// The episode's id.
        episode: u64,
        /// The answer and the truth.
        answer: AnswerInfo,
    },
    /// The episode could not be finished.
    Failed {
        /// The episode's id.
        episode: u64,
        /// What went wrong.
        error: String,
    },
    /// The evaluation's state changed.
    Eval {
        /// All of it (a few KB).
        state: Box<EvalState>,
    },
}

#[derive(Serialize)]
struct Numbered<'a> {
    seq: u64,
    #[serde(flatten)]
    event: &'a Event,
}

#[derive(Serialize)]
struct Snapshot<'a> {
    seq: u64,
    r#type: &'static str,
    episode: &'a Option<EpisodeState>,
    eval: &'a Option<EvalState>,
}

#[derive(Default)]
struct State {
    seq: u64,
    episode: Option<EpisodeState>,
    eval: Option<EvalState>,
}

/// The live state and its watchers.
pub struct Hub {
    state: Mutex<State>,
    tx: broadcast::Sender<Message>,
    views: Mutex<VecDeque<EpisodeViews>>,
    clients: AtomicUsize,
    max_clients: usize,
    /// Set while an episode runs: one at a time per robot.
    pub busy: AtomicBool,
    /// Set while an evaluation runs.
    pub evaluating: AtomicBool,
}

impl Hub {
    /// A hub that lets `max_clients` event streams be open at once.
    pub fn new(max_clients: usize) -> Self {
        Hub {
            state: Mutex::new(State::default()),
            tx: broadcast::channel(BACKLOG).0,
            views: Mutex::new(VecDeque::new()),
            clients: AtomicUsize::new(0),
            max_clients,
            busy: AtomicBool::new(false),
            evaluating: AtomicBool::new(false),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        // A panicking episode thread must not take the pages down with it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Applies `event` to the state and sends it to every watcher. Numbering and sending happen
    /// under the state's lock, so every watcher sees the changes in the order they were made.
    pub fn publish(&self, event: Event) {
        let mut s = self.lock();
        match &event {
            Event::Episode { state } => s.episode = Some((**state).clone()),
            Event::Eval { state } => s.eval = Some((**state).clone()),
            other => {
                if let Some(e) = s.episode.as_mut().filter(|e| Some(e.id) == other.episode()) {
                    e.apply(other);
                }
            }
        }
        s.seq += 1;
        let seq = s.seq;
        match serde_json::to_string(&Numbered { seq, event: &event }) {
            // No receiver is fine: nobody is watching.
            Ok(text) => drop(self.tx.send(Arc::new((seq, text)))),
            Err(e) => tracing::error!("serialising an event: {e}"),
        }
    }

    /// The state now, as one message, and a receiver of every change after it.
    pub fn subscribe(&self) -> (u64, String, broadcast::Receiver<Message>) {
        let s = self.lock();
        let rx = self.tx.subscribe();
        let text = serde_json::to_string(&Snapshot { seq: s.seq, r#type: "snapshot", episode: &s.episode, eval: &s.eval })
            .unwrap_or_else(|e| format!("{{\"type\":\"snapshot\",\"error\":\"{e}\"}}"));
        (s.seq, text, rx)
    }

    /// The state now, as one message (for a tab that fell behind).
    pub fn snapshot(&self) -> (u64, String) {
        let (seq, text, _) = self.subscribe();
        (seq, text)
    }

    /// The current episode, if any.
    pub fn episode(&self) -> Option<EpisodeState> {
        self.lock().episode.clone()
    }

    /// The current evaluation, if any.
    pub fn eval(&self) -> Option<EvalState> {
        self.lock().eval.clone()
    }

    /// A watcher joins; `None` when as many watch as allowed. The watcher leaves when the
    /// returned guard is dropped (the tab closed, the stream ended).
    pub fn join(self: &Arc<Self>) -> Option<Watcher> {
        let n = self.clients.fetch_add(1, Ordering::SeqCst);
        if n >= self.max_clients {
            self.clients.fetch_sub(1, Ordering::SeqCst);
            return None;
        }
        Some(Watcher(self.clone()))
    }

    /// How many watchers there are now.
    #[cfg(test)]
    pub fn watchers(&self) -> usize {
        self.clients.load(Ordering::SeqCst)
    }

    /// Keeps view `k` of `episode` (PNG bytes) for the pages to fetch.
    pub fn keep_view(&self, episode: u64, k: usize, png: Vec<u8>) {
        let mut v = self.views.lock().unwrap_or_else(|p| p.into_inner());
        if v.back().map(|(id, _)| *id) != Some(episode) {
            v.push_back((episode, Vec::new()));
            while v.len() > EPISODES_KEPT {
                v.pop_front();
            }
        }
        if let Some((_, views)) = v.back_mut() {
            // Bounded by the episode's views (at most one per move, and the first).
            if k <= roep_sim::world::MAX_MOVES {
                if views.len() <= k {
                    views.resize(k + 1, None);
                }
                views[k] = Some(Arc::new(png));
            }
        }
    }

    /// View `k` of `episode`, while it is kept.
    pub fn view(&self, episode: u64, k: usize) -> Option<Arc<Vec<u8>>> {
        let v = self.views.lock().unwrap_or_else(|p| p.into_inner());
        v.iter().find(|(id, _)| *id == episode).and_then(|(_, views)| views.get(k).cloned().flatten())
    }
}

impl Event {
    fn episode(&self) -> Option<u64> {
        match self {
            Event::Episode { state } => Some(state.id),
            Event::View { episode, .. }
            | Event::Thinking { episode, .. }
            | Event::Token { episode, .. }
            | Event::Decision { episode, .. }
            | Event::Move { episode, .. }
            | Event::Answer { episode, .. }
            | Event::Failed { episode, .. } => Some(*episode),
            Event::Eval { .. } => None,
        }
    }
}

/// One open event stream; dropping it lets another tab watch.
pub struct Watcher(Arc<Hub>);

impl Drop for Watcher {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchers_are_bounded_and_leave_when_dropped() {
        let hub = Arc::new(Hub::new(2));
        let a = hub.join().unwrap();
        let _b = hub.join().unwrap();
        assert!(hub.join().is_none());
        drop(a);
        assert_eq!(hub.watchers(), 1);
        assert!(hub.join().is_some());
    }

    #[test]
    fn a_late_subscriber_gets_the_state_then_only_newer_changes() {
        let hub = Hub::new(4);
        hub.publish(Event::Failed { episode: 9, error: "before".into() });
        let (seq, snapshot, mut rx) = hub.subscribe();
        assert_eq!(seq, 1);
        assert!(snapshot.contains("\"snapshot\""));
        hub.publish(Event::Token { episode: 9, text: "after".into() });
        let m = rx.try_recv().unwrap();
        assert_eq!(m.0, 2);
        assert!(m.1.contains("\"type\":\"token\"") && m.1.contains("after"));
        assert!(rx.try_recv().is_err());
    }

    #[test]
    fn views_of_old_episodes_are_let_go() {
        let hub = Hub::new(1);
        for e in 0..3 {
            hub.keep_view(e, 0, vec![e as u8]);
        }
        assert!(hub.view(0, 0).is_none());
        assert_eq!(hub.view(2, 0).unwrap().as_slice(), [2]);
        assert!(hub.view(2, 1).is_none());
    }
}
