//! The structured chain for small models. A 135M-parameter model rarely writes a usable
//! reasoning chain, but it can rank a few short answers, so each judgement is a choice scored
//! by log-probability and the decision is table 5.2's rule (as in [`crate::policy::Ideal`]),
//! written out as a readable reasoning chain.
//!
//! The target: the catalog lookup (`Catalog::find_in_text`) when the question names a catalog
//! object, since an exact match of a name or synonym is certain and free; the model ranks the
//! catalog's nouns only when the lookup finds nothing (a paraphrase the catalog lacks).

use std::collections::HashMap;

use roep_llm::{Message, Prompt};
use roep_sim::ObjectSpec;
use roep_vision::Detection;
use serde::Serialize;

use super::prompts::fill;
use super::{LlmPolicy, LlmStats, Sizes};
use crate::policy::ideal::capitalise;
use crate::policy::table52::{next_step, Step};
use crate::policy::{answer_from_sightings, Decision, EpisodeView, PolicyError, PolicyOutput};

/// How an observed object compares in size with the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Relation {
    /// Larger than the target: it could hide it.
    Larger,
    /// About the same size.
    Similar,
    /// Smaller than the target.
    Smaller,
}

impl Relation {
    /// Every relation, in the order of [`SizeJudgement::scores`].
    pub const ALL: [Relation; 3] = [Relation::Larger, Relation::Similar, Relation::Smaller];
    /// The answer the model is scored on.
    pub fn word(self) -> &'static str {
        match self {
            Relation::Larger => "Larger",
            Relation::Similar => "Similar",
            Relation::Smaller => "Smaller",
        }
    }
    fn prose(self) -> &'static str {
        match self {
            Relation::Larger => "larger",
            Relation::Similar => "about the same size",
            Relation::Smaller => "smaller",
        }
    }
}

/// One size comparison: the object in view against the target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SizeJudgement {
    /// The catalog name of the object in view.
    pub object: String,
    /// How it compares: from the catalog's categories, or the model's highest-scored answer.
    pub relation: Relation,
    /// Log-probabilities of [`Relation::ALL`] when the model was asked.
    pub scores: Option<[f64; 3]>,
}

/// What the chain remembers within an episode, so the model is asked each thing once.
#[derive(Debug, Default)]
pub(super) struct Memory {
    target: Option<String>,
    target_note: Option<String>,
    sizes: HashMap<String, SizeJudgement>,
}

impl<'c> LlmPolicy<'c> {
    /// Compares `object` with `target` as the configured [`Sizes`] say.
    pub fn judge_size(&mut self, target: &ObjectSpec, object: &ObjectSpec) -> Result<SizeJudgement, PolicyError> {
        let hint = match self.config.sizes {
            Sizes::Catalog => {
                let relation = match object.category.cmp(&target.category) {
                    std::cmp::Ordering::Greater => Relation::Larger,
                    std::cmp::Ordering::Equal => Relation::Similar,
                    std::cmp::Ordering::Less => Relation::Smaller,
                };
                return Ok(SizeJudgement { object: object.name.clone(), relation, scores: None });
            }
            Sizes::Ask => String::new(),
            Sizes::Hint => format!(
                "Sizes from the catalog: {} is {:.0} cm tall ({}); {} is {:.0} cm tall ({}).\n",
                target.phrase,
                target.height() * 100.0,
                target.category.name(),
                object.phrase,
                object.height() * 100.0,
                object.category.name()
            ),
        };
        let text = fill(
            &self.prompts.structured_size,
            &[("hint", hint.as_str()), ("target", target.phrase.as_str()), ("object", object.phrase.as_str())],
        );
        let prompt = Prompt::Chat(vec![Message::user(text.trim_end())]);
        let choices: Vec<String> = Relation::ALL.iter().map(|r| r.word().to_string()).collect();
        let s = self.score(&prompt, &choices)?;
        let scores = [s[0], s[1], s[2]];
        let best = (0..3).max_by(|&a, &b| scores[a].total_cmp(&scores[b])).unwrap_or(0);
        Ok(SizeJudgement { object: object.name.clone(), relation: Relation::ALL[best], scores: Some(scores) })
    }

    /// The catalog object the question asks about (see the module comment for the order).
    fn structured_target(&mut self, view: &EpisodeView) -> Result<&'c ObjectSpec, PolicyError> {
        let catalog = self.catalog;
        if let Some(t) = self.memory.target.as_deref().and_then(|n| catalog.by_name(n)) {
            return Ok(t);
        }
        let target = match view.question.target(catalog) {
            Some(t) => t,
            None if self.backend.is_some() => {
                let text = fill(&self.prompts.structured_target, &[("question", view.question.text.as_str())]);
                let prompt = Prompt::Chat(vec![Message::user(text.trim_end())]);
                let choices: Vec<String> = catalog.objects().iter().map(|o| o.noun().to_string()).collect();
                let s = self.score(&prompt, &choices)?;
                LlmStats::bump(&self.stats.model_targets);
                let best = (0..s.len()).max_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap_or(0);
                let t = &catalog.objects()[best];
                self.memory.target_note = Some(format!("The question names no object I know by name; the model reads it as {}.", t.phrase));
                t
            }
            None => return Err(PolicyError::UnknownTarget(view.question.text.clone())),
        };
        self.memory.target = Some(target.name.clone());
        Ok(target)
    }

    pub(super) fn decide_structured(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = self.structured_target(view)?;
        let mut chain: Vec<String> = self.memory.target_note.iter().cloned().collect();
        chain.push(format!("The question asks about {}.", target.phrase));
        let seen = view.seen(&target.name);
        if seen || view.moves_left == 0 {
            chain.push(answer_from_sightings(view, target).reasoning);
            return Ok(PolicyOutput::new(Decision::Answer(seen), chain.join(" ")));
        }
        chain.push(format!("I have not seen {}.", target.phrase));
        // What could hide the target: every known object seen so far (the first view's on a
        // thesis table; on a cluttered one objects that came into view later count too),
        // each judged once.
        let mut known: Vec<&Detection> = Vec::new();
        for d in view.observations.iter().flat_map(|o| &o.detections) {
            if self.catalog.by_name(&d.label).is_some() && !known.iter().any(|f| f.label == d.label) {
                known.push(d);
            }
        }
        let mut judged: Vec<(&Detection, SizeJudgement)> = Vec::new();
        for d in &known {
            let j = match self.memory.sizes.get(&d.label) {
                Some(j) => j.clone(),
                None => {
                    let object = self.catalog.by_name(&d.label).expect("filtered to known labels");
                    let j = self.judge_size(target, object)?;
                    self.memory.sizes.insert(d.label.clone(), j.clone());
                    j
                }
            };
            judged.push((*d, j));
        }
        if !judged.is_empty() {
            let mut parts: Vec<String> = Vec::new();
            for (d, j) in &judged {
                let phrase = &self.catalog.by_name(&d.label).expect("known").phrase;
                let p = format!("{phrase} is {}", j.relation.prose());
                if !parts.contains(&p) {
                    parts.push(p);
                }
            }
            chain.push(format!("Compared with {}: {}.", target.phrase, parts.join(", ")));
        }
        let (sizes, catalog) = (self.config.sizes, self.catalog);
        // Which larger object to look behind: the largest by catalog category when sizes come
        // from the catalog (exactly the ideal's choice), else the model's most confident one.
        let sizes_of = &self.memory.sizes;
        let could_hide = |d: &Detection| {
            let j = sizes_of.get(&d.label).filter(|j| j.relation == Relation::Larger)?;
            Some(match sizes {
                Sizes::Catalog => catalog.by_name(&d.label).map_or(0.0, |o| o.category as u8 as f64),
                _ => score_larger(j),
            })
        };
        let step = next_step(view, seen, could_hide, self.config.max_objects, self.config.reveal_moves);
        let occluder_phrase = |d: &Detection| &catalog.by_name(&d.label).expect("judged objects are catalog objects").phrase;
        let decision = match step {
            Step::Answer { seen } => Decision::Answer(seen),
            Step::NothingCouldHide { .. } => {
                let what = if known.is_empty() { "nothing" } else { "nothing larger than it" };
                chain.push(format!("I see {what} that could hide {}, so the answer is no.", target.phrase));
                Decision::Answer(false)
            }
            Step::TableFull { count } => {
                chain.push(format!("I see {count} objects, as many as the table holds, so the answer is no."));
                Decision::Answer(false)
            }
            Step::LookedBehind { occluder } => {
                chain.push(format!(
                    "I have looked behind {} and {} is not there, so the answer is no.",
                    occluder_phrase(occluder),
                    target.phrase
                ));
                Decision::Answer(false)
            }
            Step::LookBehind { occluder, side } => {
                chain.push(format!(
                    "{} could hide {}, so I {} to look behind it.",
                    capitalise(occluder_phrase(occluder)),
                    target.phrase,
                    side.action_name()
                ));
                Decision::Rotate(side)
            }
        };
        Ok(PolicyOutput::new(decision, chain.join(" ")))
    }
}

fn score_larger(j: &SizeJudgement) -> f64 {
    j.scores.map(|s| s[0]).unwrap_or(0.0)
}
