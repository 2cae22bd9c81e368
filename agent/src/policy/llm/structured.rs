//! The structured chain for small models. A 135M-parameter model rarely writes a usable
//! reasoning chain, but it can rank a few short answers, so each judgement is a choice scored
//! by log-probability and the decision is table 5.2's rule (as in [`crate::policy::Ideal`]),
//! written out as a readable reasoning chain.
//!
//! Sizes asked of roep's adapter (`--sizes ask` with roep's prompt) are asked in the format
//! the adapter was trained on: the target's size category and each object's, scored as the
//! opening of its reply ("Target: eraser (small). In view: laptop (large)."); the relation is
//! the comparison of the two categories the model chose. The one-word relation question is for
//! other models: the adapter was never taught it (see docs/llm.md).
//!
//! The target: the catalog lookup (`Catalog::find_in_text`) when the question names a catalog
//! object, since an exact match of a name or synonym is certain and free; the model ranks the
//! catalog's nouns only when the lookup finds nothing (a paraphrase the catalog lacks).

use std::collections::HashMap;

use roep_llm::{Message, Prompt};
use roep_sim::catalog::Category;
use roep_sim::ObjectSpec;
use roep_vision::Detection;
use serde::{Deserialize, Serialize};

use super::prompts::fill;
use super::roep_prompt::{self, size_word};
use super::{LlmPolicy, LlmStats, PromptStyle, Sizes};
use crate::policy::ideal::capitalise;
use crate::policy::table52::{next_step, Step};
use crate::policy::{answer_from_sightings, Answer, Ask, Decision, EpisodeView, PolicyError, PolicyOutput};

/// How an observed object compares in size with the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
    /// How a thing of category `object` compares with one of category `target`.
    pub fn of_categories(object: Category, target: Category) -> Relation {
        match object.cmp(&target) {
            std::cmp::Ordering::Greater => Relation::Larger,
            std::cmp::Ordering::Equal => Relation::Similar,
            std::cmp::Ordering::Less => Relation::Smaller,
        }
    }
}

/// One size comparison: the object in view against the target. Judgements a model made are
/// recorded in the decision's [`crate::PolicyOutput::sizes`], so that reports can compare them
/// with the catalog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SizeJudgement {
    /// The catalog name of the target.
    pub target: String,
    /// The catalog name of the object in view.
    pub object: String,
    /// How it compares: from the catalog's categories, or the model's answer.
    pub relation: Relation,
    /// Log-probabilities of [`Relation::ALL`] when the model was asked the relation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scores: Option<[f64; 3]>,
    /// The size categories the model gave the target and the object, when it was asked those
    /// instead (roep's adapter); `relation` is their comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub categories: Option<[Category; 2]>,
}

impl SizeJudgement {
    /// Whether a model made this judgement (not the catalog).
    pub fn by_model(&self) -> bool {
        self.scores.is_some() || self.categories.is_some()
    }
}

/// The index of the highest score (the last of equal ones; 0 for none).
fn best(scores: &[f64]) -> usize {
    (0..scores.len()).max_by(|&a, &b| scores[a].total_cmp(&scores[b])).unwrap_or(0)
}

/// The three size words in the order scored.
const SIZE_ORDER: [Category; 3] = [Category::Small, Category::Medium, Category::Large];

/// What the chain remembers within an episode, so the model is asked each thing once.
#[derive(Debug, Default)]
pub(super) struct Memory {
    target: Option<String>,
    target_note: Option<String>,
    /// The size category the model gave the target (roep's adapter), asked once.
    target_size: Option<Category>,
    sizes: HashMap<String, SizeJudgement>,
}

impl<'c> LlmPolicy<'c> {
    /// Compares the object seen as `seen` with `target` as the configured [`Sizes`] say;
    /// `question` is the episode's (roep's prompt repeats it).
    pub fn judge_size(&mut self, question: &str, target: &ObjectSpec, seen: &Detection) -> Result<SizeJudgement, PolicyError> {
        let catalog = self.catalog;
        let object = catalog.by_name(&seen.label).ok_or_else(|| PolicyError::UnknownLabel(seen.label.clone()))?;
        let judgement = |relation, scores, categories| SizeJudgement {
            target: target.name.clone(),
            object: object.name.clone(),
            relation,
            scores,
            categories,
        };
        let hint = match self.config.sizes {
            Sizes::Catalog => return Ok(judgement(Relation::of_categories(object.category, target.category), None, None)),
            Sizes::Ask if self.config.prompt == PromptStyle::Roep => {
                let [t, o] = self.ask_categories(question, target, object, seen)?;
                return Ok(judgement(Relation::of_categories(o, t), None, Some([t, o])));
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
        Ok(judgement(Relation::ALL[best(&scores)], Some(scores), None))
    }

    /// The size categories of the target and of the object seen as `seen`, as roep's adapter
    /// writes them at the start of its reply: the prompt is roep's first turn with that object
    /// in view, and each choice is the reply's opening with one size word. The target's is
    /// asked once per episode; the object's then continues the model's own target size.
    fn ask_categories(
        &mut self,
        question: &str,
        target: &ObjectSpec,
        object: &ObjectSpec,
        seen: &Detection,
    ) -> Result<[Category; 2], PolicyError> {
        let prompt = Prompt::Chat(vec![
            Message::system(roep_prompt::SYSTEM),
            roep_prompt::first_message(question, std::slice::from_ref(seen), self.catalog, None),
        ]);
        let t = match self.memory.target_size {
            Some(t) => t,
            None => {
                let choices: Vec<String> = SIZE_ORDER.iter().map(|&c| format!("Target: {} ({}).", target.noun(), size_word(c))).collect();
                let t = SIZE_ORDER[best(&self.score(&prompt, &choices)?)];
                self.memory.target_size = Some(t);
                t
            }
        };
        let head = format!("Target: {} ({}). In view: {}", target.noun(), size_word(t), object.noun());
        let choices: Vec<String> = SIZE_ORDER.iter().map(|&c| format!("{head} ({}).", size_word(c))).collect();
        let o = SIZE_ORDER[best(&self.score(&prompt, &choices)?)];
        Ok([t, o])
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
                let t = &catalog.objects()[best(&s)];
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
        // A count is not settled by one sighting, nor by how many objects the table holds: the
        // walk goes on until nothing unseen could hide another one.
        let counting = view.question.asks() == Ask::Count;
        let seen = !counting && view.seen(&target.name);
        if seen || view.moves_left == 0 {
            let out = answer_from_sightings(view, target);
            chain.push(out.reasoning);
            return Ok(PolicyOutput::new(out.decision, chain.join(" ")));
        }
        if counting {
            let n = crate::tally::count(view.observations, &target.name);
            chain.push(format!("I have located {n} of them so far."));
        } else {
            chain.push(format!("I have not seen {}.", target.phrase));
        }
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
        let mut new_judgements = Vec::new();
        for d in &known {
            let j = match self.memory.sizes.get(&d.label) {
                Some(j) => j.clone(),
                None => {
                    let j = self.judge_size(&view.question.text, target, d)?;
                    self.memory.sizes.insert(d.label.clone(), j.clone());
                    if j.by_model() {
                        new_judgements.push(j.clone());
                    }
                    j
                }
            };
            judged.push((*d, j));
        }
        if !judged.is_empty() {
            let mut parts: Vec<String> = Vec::new();
            let mut target_size = None;
            for (d, j) in &judged {
                let phrase = &self.catalog.by_name(&d.label).expect("known").phrase;
                let p = match j.categories {
                    Some([t, o]) => {
                        target_size = Some(t);
                        format!("{phrase} ({}) is {}", size_word(o), j.relation.prose())
                    }
                    None => format!("{phrase} is {}", j.relation.prose()),
                };
                if !parts.contains(&p) {
                    parts.push(p);
                }
            }
            let against = match target_size {
                Some(t) => format!("{} ({}, as the model sizes them)", target.phrase, size_word(t)),
                None => target.phrase.clone(),
            };
            chain.push(format!("Compared with {against}: {}.", parts.join(", ")));
        }
        let (sizes, catalog) = (self.config.sizes, self.catalog);
        // Which larger object to look behind: the largest by catalog category when sizes come
        // from the catalog (exactly the ideal's choice), else the model's most confident one.
        let sizes_of = &self.memory.sizes;
        let could_hide = |d: &Detection| {
            let j = sizes_of.get(&d.label).filter(|j| j.relation == Relation::Larger)?;
            Some(match (sizes, j.categories) {
                (Sizes::Catalog, _) => catalog.by_name(&d.label).map_or(0.0, |o| o.category as u8 as f64),
                // The model's own categories rank the occluders as the catalog's would.
                (_, Some([_, o])) => o as u8 as f64,
                _ => score_larger(j),
            })
        };
        let capacity = if counting { None } else { self.config.max_objects };
        let step = next_step(view, seen, could_hide, capacity, self.config.reveal_moves);
        let occluder_phrase = |d: &Detection| &catalog.by_name(&d.label).expect("judged objects are catalog objects").phrase;
        let decision = match step {
            Step::Answer { seen } => Decision::Answer((seen).into()),
            Step::NothingCouldHide { .. } => {
                let what = if known.is_empty() { "nothing" } else { "nothing larger than it" };
                chain.push(format!("I see {what} that could hide {}, so the answer is no.", target.phrase));
                Decision::Answer(Answer::NO)
            }
            Step::TableFull { count } => {
                chain.push(format!("I see {count} objects, as many as the table holds, so the answer is no."));
                Decision::Answer(Answer::NO)
            }
            Step::LookedBehind { occluder } => {
                chain.push(format!(
                    "I have looked behind {} and {} is not there, so the answer is no.",
                    occluder_phrase(occluder),
                    target.phrase
                ));
                Decision::Answer(Answer::NO)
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
        let decision = match decision {
            // The rule's reasons to stop hold for a count too; the number is the tally's.
            Decision::Answer(_) if counting => {
                let out = answer_from_sightings(view, target);
                if let Some(last) = chain.last_mut() {
                    *last = last
                        .replace("so the answer is no", "so I have seen all there are")
                        .replace("the answer is no", "I have seen all there are");
                }
                chain.push(out.reasoning);
                out.decision
            }
            d => d,
        };
        let mut out = PolicyOutput::new(decision, chain.join(" "));
        out.sizes = new_judgements;
        Ok(out)
    }
}

fn score_larger(j: &SizeJudgement) -> f64 {
    j.scores.map(|s| s[0]).unwrap_or(0.0)
}
