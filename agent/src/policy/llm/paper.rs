//! Appendix A's loop: the initial prompt and the question, then one reply per decision, each
//! new scene description appended as the next Observation. The prompt is appendix A's own or
//! roep's short one ([`super::PromptStyle`]); with `constrained` every reply is generated under
//! a grammar (reasoning, then one action line), and the action is read from the grammar's
//! parse, with the strict parser as the last guard.

use roep_llm::{CompletionRequest, Message, Prompt, ReplyGrammar};
use roep_sim::world::Direction;
use roep_vision::describe;

use super::parse::parse_reply;
use super::prompts::STOP_SEQUENCES;
use super::{roep_prompt, LlmPolicy, LlmStats, PromptStyle};
use crate::policy::{Answer, Ask, Decision, EpisodeView, PolicyError, PolicyOutput};

/// The four actions a reply to a yes-or-no question may end with, in the grammar's order.
pub const ACTIONS: [&str; 4] = ["rotate_left", "rotate_right", "stop_and_predict => Answer: yes", "stop_and_predict => Answer: no"];

/// The largest count a reply may give: every counting level's tables hold at most six objects.
pub const MAX_COUNT: u8 = 6;

/// The actions a reply to a question of kind `ask` may end with, in the grammar's order: the
/// two moves, then the answers (yes, no; or each count from 0 to [`MAX_COUNT`]).
pub fn actions(ask: Ask) -> Vec<String> {
    match ask {
        Ask::Exists => ACTIONS.iter().map(|s| s.to_string()).collect(),
        Ask::Count => {
            ACTIONS[..2].iter().map(|s| s.to_string()).chain((0..=MAX_COUNT).map(|n| format!("stop_and_predict => Answer: {n}"))).collect()
        }
    }
}

/// The decision of grammar choice `i` of [`actions`]`(ask)`.
pub fn action_of(ask: Ask, i: usize) -> Decision {
    match (i, ask) {
        (0, _) => Decision::Rotate(Direction::Left),
        (1, _) => Decision::Rotate(Direction::Right),
        (2, Ask::Exists) => Decision::Answer(Answer::YES),
        (_, Ask::Exists) => Decision::Answer(Answer::NO),
        (k, Ask::Count) => Decision::Answer(Answer::Count((k - 2).min(MAX_COUNT as usize) as u8)),
    }
}

/// Free reasoning of at most `max_bytes`, then `Action: ` and one of [`actions`]`(ask)`.
pub fn action_grammar(max_bytes: usize, ask: Ask) -> ReplyGrammar {
    ReplyGrammar { max_reasoning: max_bytes.max(1), marker: "\nAction: ".into(), choices: actions(ask) }
}

/// The reply's last action line under `grammar` (after its marker), or the whole reply.
fn action_line<'t>(text: &'t str, grammar: Option<&ReplyGrammar>) -> &'t str {
    grammar.and_then(|g| text.rsplit_once(g.marker.as_str())).map_or(text, |(_, line)| line)
}

impl LlmPolicy<'_> {
    pub(super) fn decide_paper(&mut self, view: &EpisodeView, text: &mut dyn FnMut(&str)) -> Result<PolicyOutput, PolicyError> {
        self.report_observations(view);
        let mut attempt = self.messages.clone();
        let mut notes = Vec::new();
        // About four bytes a token: the reasoning ends where max_tokens would.
        let ask = view.question.asks();
        let grammar = self.config.constrained.then(|| action_grammar(self.config.max_tokens * 4, ask));
        for tries in 0..=self.config.max_retries {
            let mut req = CompletionRequest::new(Prompt::Chat(attempt.clone()))
                .max_tokens(self.config.max_tokens)
                .temperature(self.config.temperature)
                // Greedy replies do not depend on the seed; leaving it 0 lets the cache hit
                // across episodes with the same prompt.
                .seed(if self.config.temperature > 0.0 { self.seed.wrapping_add(tries as u64) } else { 0 });
            req = match &grammar {
                Some(g) => req.grammar(g.clone()),
                None => req.stop(STOP_SEQUENCES),
            };
            let completion = self.complete(&req, text)?;
            let reply = completion.text.trim().to_string();
            // The grammar's parse decides; the strict parser must agree on the action line the
            // grammar guarantees (the last guard). The reasoning before it may name any action
            // while it weighs them, so it is not parsed.
            let decided = match completion.parsed.as_ref() {
                Some(p) => match parse_reply(action_line(&completion.text, grammar.as_ref()), ask) {
                    Ok(d) if d == action_of(ask, p.choice) => Ok(d),
                    Ok(d) => Err(format!("the grammar read {:?} but the parser {d:?}", action_of(ask, p.choice))),
                    Err(e) => Err(format!("the grammar read {:?} but the parser found {e}", action_of(ask, p.choice))),
                },
                None => parse_reply(&reply, ask).map_err(|e| e.to_string()),
            };
            match decided {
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
                    attempt.push(self.prompts.correction(&problem));
                }
            }
        }
        LlmStats::bump(&self.stats.fallbacks);
        let answer = crate::policy::sightings_answer(view, self.catalog);
        self.messages.push(Message::assistant(format!("Action: stop_and_predict => Answer: {answer}")));
        Ok(PolicyOutput::new(
            Decision::Answer(answer),
            format!("Fallback after {} unreadable replies ({}): answering from what I saw, {answer}.", notes.len(), notes.join("; ")),
        ))
    }

    /// Opens the conversation on the first decision and appends every observation it lacks.
    fn report_observations(&mut self, view: &EpisodeView) {
        let catalog = self.catalog;
        if self.messages.is_empty() || view.observations.len() < self.reported {
            let first = &view.observations[0].detections;
            self.messages = match self.config.prompt {
                PromptStyle::AppendixA => self.prompts.initial_prompt(&view.question.text, &describe(first, catalog)),
                PromptStyle::Roep => vec![
                    Message::system(roep_prompt::SYSTEM),
                    roep_prompt::first_message(&view.question.text, first, catalog, self.config.max_objects),
                ],
            };
            self.reported = 1;
        }
        for (k, obs) in view.observations.iter().enumerate().skip(self.reported) {
            let m = match self.config.prompt {
                PromptStyle::AppendixA => self.prompts.observation(&describe(&obs.detections, catalog)),
                PromptStyle::Roep => roep_prompt::later_message(k, &obs.detections, catalog),
            };
            self.messages.push(m);
        }
        self.reported = view.observations.len();
    }

    /// The conversation the next paper-chain request would send for `view` (for `roep prompt
    /// show` and for writing training dialogues).
    pub fn conversation(&mut self, view: &EpisodeView) -> Vec<Message> {
        self.report_observations(view);
        self.messages.clone()
    }
}

fn clip(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        s.chars().take(n).collect::<String>() + "..."
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_grammars_action_line_is_parsed() {
        let g = action_grammar(100, Ask::Exists);
        // A base-model reply that weighs both turns before the action line.
        let reply = "The action rotate_left or the action rotate_right could work.\nAction: rotate_right";
        assert_eq!(action_line(reply, Some(&g)), "rotate_right");
        assert_eq!(parse_reply(action_line(reply, Some(&g)), Ask::Exists), Ok(Decision::Rotate(roep_sim::world::Direction::Right)));
        assert!(parse_reply(reply, Ask::Exists).is_err(), "the whole reply names two actions");
        // Without a grammar the strict parser reads the whole reply.
        assert_eq!(action_line(reply, None), reply);
    }

    #[test]
    fn every_choice_of_a_counting_grammar_parses_to_its_own_decision() {
        for ask in [Ask::Exists, Ask::Count] {
            let g = action_grammar(100, ask);
            assert_eq!(g.choices.len(), if ask == Ask::Count { 2 + MAX_COUNT as usize + 1 } else { 4 });
            for (i, c) in g.choices.iter().enumerate() {
                let d = parse_reply(c, ask).unwrap();
                assert_eq!(d, action_of(ask, i), "{c}");
                if let Decision::Answer(a) = d {
                    assert_eq!(a.ask(), ask);
                }
            }
        }
    }
}
