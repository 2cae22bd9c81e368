//! Appendix A's loop: the initial prompt and the question, then one reply per decision, each
//! new scene description appended as the next Observation.

use roep_llm::{CompletionRequest, Message, Prompt};
use roep_vision::describe;

use super::parse::parse_action;
use super::prompts::STOP_SEQUENCES;
use super::{LlmPolicy, LlmStats};
use crate::policy::{Decision, EpisodeView, PolicyError, PolicyOutput};

impl LlmPolicy<'_> {
    pub(super) fn decide_paper(&mut self, view: &EpisodeView, text: &mut dyn FnMut(&str)) -> Result<PolicyOutput, PolicyError> {
        self.report_observations(view);
        let mut attempt = self.messages.clone();
        let mut notes = Vec::new();
        for tries in 0..=self.config.max_retries {
            let req = CompletionRequest::new(Prompt::Chat(attempt.clone()))
                .max_tokens(self.config.max_tokens)
                .temperature(self.config.temperature)
                // Greedy replies do not depend on the seed; leaving it 0 lets the cache hit
                // across episodes with the same prompt.
                .seed(if self.config.temperature > 0.0 { self.seed.wrapping_add(tries as u64) } else { 0 })
                .stop(STOP_SEQUENCES);
            let completion = self.complete(&req, text)?;
            let reply = completion.text.trim().to_string();
            match parse_action(&reply) {
                Ok(decision) => {
                    // Failed attempts stay out of the conversation: the next turn sees only
                    // the reply that was acted on.
                    self.messages.push(Message::assistant(reply.clone()));
                    let mut reasoning = reply;
                    if !notes.is_empty() {
                        reasoning = format!("{reasoning} [{} invalid replies before this one: {}]", tries, notes.join("; "));
                    }
                    return Ok(PolicyOutput::new(decision, reasoning));
                }
                Err(problem) => {
                    LlmStats::bump(&self.stats.invalid_replies);
                    text(&format!("\n  [no readable action ({problem}); asking again]\n"));
                    notes.push(format!("{problem}: \"{}\"", clip(&reply, 80)));
                    attempt.push(Message::assistant(reply));
                    attempt.push(self.prompts.correction(&problem.to_string()));
                }
            }
        }
        LlmStats::bump(&self.stats.fallbacks);
        let seen = view.question.target(self.catalog).is_some_and(|t| view.seen(&t.name));
        let decision = Decision::Answer(seen);
        let reply = format!("Action: stop_and_predict => Answer: {}", if seen { "yes" } else { "no" });
        self.messages.push(Message::assistant(reply));
        Ok(PolicyOutput::new(
            decision,
            format!(
                "Fallback after {} unreadable replies ({}): answering from what I saw, {}.",
                notes.len(),
                notes.join("; "),
                if seen { "yes" } else { "no" }
            ),
        ))
    }

    /// Opens the conversation on the first decision and appends every observation it lacks.
    fn report_observations(&mut self, view: &EpisodeView) {
        if self.messages.is_empty() || view.observations.len() < self.reported {
            let first = describe(&view.observations[0].detections, self.catalog);
            self.messages = self.prompts.initial_prompt(&view.question.text, &first);
            self.reported = 1;
        }
        for obs in &view.observations[self.reported..] {
            let m = self.prompts.observation(&describe(&obs.detections, self.catalog));
            self.messages.push(m);
        }
        self.reported = view.observations.len();
    }
}

fn clip(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        s.chars().take(n).collect::<String>() + "..."
    }
}
