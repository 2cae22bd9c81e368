//! Every model call a policy makes, kept in the trace with its prompt and output, and a
//! backend that answers from such a record so an episode can be re-run without the model.

use std::collections::VecDeque;
use std::time::Duration;

use crate::{BackendId, BackendSpec, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Prompt};
use serde::{Deserialize, Serialize};

/// One call to the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModelCall {
    /// A [`LlmBackend::complete`] call.
    Complete {
        /// The request as made.
        request: CompletionRequest,
        /// The completion's text.
        text: String,
        /// [`Completion::prompt_tokens`].
        prompt_tokens: usize,
        /// [`Completion::completion_tokens`].
        completion_tokens: usize,
        /// Why generation ended.
        finish: FinishReason,
        /// Wall time of the call, in milliseconds.
        ms: f64,
        /// Whether the response cache answered it.
        cached: bool,
    },
    /// A [`LlmBackend::score_choices`] call.
    Score {
        /// The prompt the choices continue.
        prompt: Prompt,
        /// The candidate continuations, in the order scored.
        choices: Vec<String>,
        /// Log-probability of each choice, in the same order.
        scores: Vec<f64>,
        /// Wall time of the call, in milliseconds.
        ms: f64,
    },
}

impl ModelCall {
    /// Wall time of the call, in milliseconds.
    pub fn ms(&self) -> f64 {
        match self {
            ModelCall::Complete { ms, .. } | ModelCall::Score { ms, .. } => *ms,
        }
    }
}

/// Answers from recorded calls, in order, and refuses any call that differs from the record:
/// a changed prompt template or a different decision path shows up as an error, not as a
/// silently different episode.
pub struct ReplayBackend {
    id: BackendId,
    spec: BackendSpec,
    calls: VecDeque<ModelCall>,
    served: usize,
}

impl ReplayBackend {
    /// Answers as the backend `spec` recorded in `calls` did.
    pub fn new(spec: BackendSpec, calls: impl IntoIterator<Item = ModelCall>) -> Self {
        let model = match &spec {
            BackendSpec::Embedded { model, .. } => model.as_ref().map_or("default".into(), |m| m.display().to_string()),
            BackendSpec::Http { model, .. } => model.clone(),
        };
        ReplayBackend { id: BackendId { kind: "replay".into(), model, digest: None }, spec, calls: calls.into_iter().collect(), served: 0 }
    }

    /// Recorded calls not asked for (a replay that used all of them has 0).
    pub fn left(&self) -> usize {
        self.calls.len()
    }

    fn next(&mut self, what: &str) -> Result<ModelCall, LlmError> {
        self.served += 1;
        self.calls.pop_front().ok_or_else(|| {
            LlmError::InvalidRequest(format!(
                "replay: call {} ({what}) is not in the trace: the policy asked the model more often than recorded",
                self.served
            ))
        })
    }
}

/// Where two texts first differ, with a little context, for divergence messages.
pub fn first_difference(a: &str, b: &str) -> String {
    let at = a.chars().zip(b.chars()).take_while(|(x, y)| x == y).count();
    let around = |s: &str| s.chars().skip(at.saturating_sub(20)).take(50).collect::<String>();
    format!("at character {at}: recorded \"{}\" vs now \"{}\"", around(a), around(b))
}

impl LlmBackend for ReplayBackend {
    fn id(&self) -> BackendId {
        self.id.clone()
    }
    fn spec(&self) -> BackendSpec {
        self.spec.clone()
    }

    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        let n = self.served + 1;
        match self.next("completion")? {
            ModelCall::Complete { request, text, prompt_tokens, completion_tokens, finish, .. } => {
                if &request != req {
                    let (a, b) = (serde_json::to_string(&request).unwrap_or_default(), serde_json::to_string(req).unwrap_or_default());
                    return Err(LlmError::InvalidRequest(format!("replay: call {n} differs from the trace {}", first_difference(&a, &b))));
                }
                on_token(&text);
                let parsed = request.grammar.as_ref().and_then(|g| g.parse(&text));
                Ok(Completion { text, prompt_tokens, completion_tokens, finish, elapsed: Duration::ZERO, cached: true, parsed })
            }
            ModelCall::Score { .. } => {
                Err(LlmError::InvalidRequest(format!("replay: call {n} was a scoring in the trace, now a completion")))
            }
        }
    }

    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        let n = self.served + 1;
        match self.next("scoring")? {
            ModelCall::Score { prompt: p, choices: c, scores, .. } => {
                if &p != prompt || c != choices {
                    let (a, b) = (
                        serde_json::to_string(&(&p, &c)).unwrap_or_default(),
                        serde_json::to_string(&(prompt, choices)).unwrap_or_default(),
                    );
                    return Err(LlmError::InvalidRequest(format!("replay: call {n} differs from the trace {}", first_difference(&a, &b))));
                }
                Ok(scores)
            }
            ModelCall::Complete { .. } => {
                Err(LlmError::InvalidRequest(format!("replay: call {n} was a completion in the trace, now a scoring")))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    fn call(text: &str) -> ModelCall {
        ModelCall::Complete {
            request: CompletionRequest::new(Prompt::Chat(vec![Message::user("hi")])),
            text: text.into(),
            prompt_tokens: 3,
            completion_tokens: 2,
            finish: FinishReason::Stop,
            ms: 1.0,
            cached: false,
        }
    }

    #[test]
    fn replays_in_order_and_refuses_a_different_prompt() {
        let mut b = ReplayBackend::new(BackendSpec::default(), [call("one"), call("two")]);
        let req = CompletionRequest::new(Prompt::Chat(vec![Message::user("hi")]));
        assert_eq!(b.complete(&req, &mut |_| {}).unwrap().text, "one");
        let other = CompletionRequest::new(Prompt::Chat(vec![Message::user("ho")]));
        let e = b.complete(&other, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("call 2 differs"), "{e}");
        let e = b.complete(&req, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("not in the trace"), "{e}");
    }

    #[test]
    fn a_call_round_trips_through_json() {
        let c = call("Action: rotate_left");
        let back: ModelCall = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
