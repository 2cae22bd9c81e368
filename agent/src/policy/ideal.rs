//! The ideal strategy of table 5.2, with catalog sizes.
//!
//! Predict at once when the target is seen, or when nothing in view is larger than the target
//! (nothing could hide it), or when the view already holds as many objects as the task allows.
//! Otherwise circle the table to look behind the larger object, turning to the side that
//! reveals the space behind it soonest, and stop as soon as the answer is certain: the target
//! appears, a hidden second object appears instead, or the hidden space has been looked into.

use roep_sim::{Catalog, ObjectSpec};

use super::table52::{next_step, Step};
use super::{
    answer_from_sightings, target_of, Answer, Ask, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec, RuleOptions,
};

/// Table 5.2's ideal strategy with the catalog's size categories (see the module docs).
pub struct Ideal<'c> {
    catalog: &'c Catalog,
    max_objects: Option<usize>,
    /// Moves after which the space behind an occluder counts as looked into. Measured with
    /// `cargo run --release -p roep-sim --example reveal`: on 3,000 L3 scenes one move in the
    /// chosen direction shows the hidden object in 82% of scenes, two in 98.7%, three in all.
    /// Two keeps L3 above 99.5% at about a third of a move per L4 episode.
    reveal_moves: usize,
}

impl<'c> Ideal<'c> {
    /// `max_objects`: how many objects the task can put on the table, when it is known (two
    /// in the thesis's generated levels; unknown for hand-written scenarios).
    pub fn new(catalog: &'c Catalog, max_objects: Option<usize>) -> Self {
        Ideal { catalog, max_objects, reveal_moves: 2 }
    }

    /// The side to circle towards (see [`super::table52::side_for`]).
    pub fn side_for(occluder: &roep_vision::Detection) -> roep_sim::world::Direction {
        super::table52::side_for(occluder)
    }
}

impl Policy for Ideal<'_> {
    fn name(&self) -> &str {
        "ideal"
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::Rule { name: "ideal".into(), options: RuleOptions { max_objects: self.max_objects } }
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = target_of(self.catalog, view)?;
        let catalog = self.catalog;
        // A known object of a larger category could hide the target; the largest is looked behind.
        let could_hide = |d: &roep_vision::Detection| {
            catalog.by_name(&d.label).filter(|o| o.category > target.category).map(|o| o.category as u8 as f64)
        };
        if view.question.asks() == Ask::Count {
            return Ok(self.count(view, target, could_hide));
        }
        let step = next_step(view, view.seen(&target.name), could_hide, self.max_objects, self.reveal_moves);
        let (decision, reasoning) = match step {
            Step::Answer { .. } => return Ok(answer_from_sightings(view, target)),
            Step::NothingCouldHide { empty } => {
                let what = if empty { "nothing" } else { "nothing larger than it" };
                (Decision::Answer(Answer::NO), format!("I see {what} that could hide {}, so the answer is no.", target.phrase))
            }
            Step::TableFull { count } => (
                Decision::Answer(Answer::NO),
                format!("I see {count} objects, as many as the table holds, and none is {}: the answer is no.", target.noun()),
            ),
            Step::LookedBehind { occluder } => {
                let occ = catalog.by_name(&occluder.label).expect("ranked objects are catalog objects");
                (
                    Decision::Answer(Answer::NO),
                    format!("I have looked behind {} and {} is not there: the answer is no.", occ.phrase, target.phrase),
                )
            }
            Step::LookBehind { occluder, side } => {
                let occ = catalog.by_name(&occluder.label).expect("ranked objects are catalog objects");
                (
                    Decision::Rotate(side),
                    format!(
                        "I see {}. {} is smaller than the {} and could be hidden behind it, so I {} to look behind it.",
                        occ.phrase,
                        capitalise(&target.phrase),
                        occ.noun(),
                        side.action_name()
                    ),
                )
            }
        };
        Ok(PolicyOutput::new(decision, reasoning))
    }
}

impl Ideal<'_> {
    /// A counting question: the same walk as for "is there", but seeing one instance ends
    /// nothing and the table's capacity says nothing about hidden ones, so the robot looks
    /// behind every object in view that could hide one, then answers with the instances it has
    /// located ([`crate::tally`]).
    fn count(&self, view: &EpisodeView, target: &ObjectSpec, could_hide: impl Fn(&roep_vision::Detection) -> Option<f64>) -> PolicyOutput {
        let step = next_step(view, false, could_hide, None, self.reveal_moves);
        let n = crate::tally::count(view.observations, &target.name);
        let what = |n: usize| if n == 1 { format!("1 {}", target.noun()) } else { format!("{n} {}", target.plural) };
        let (decision, reasoning) = match step {
            Step::LookBehind { occluder, side } => {
                let occ = self.catalog.by_name(&occluder.label).expect("ranked objects are catalog objects");
                (
                    Decision::Rotate(side),
                    format!(
                        "I have found {} so far. {} could hide more, so I {} to look behind it.",
                        what(n),
                        capitalise(&occ.phrase),
                        side.action_name()
                    ),
                )
            }
            Step::NothingCouldHide { .. } => (
                Decision::Answer(Answer::Count(n as u8)),
                format!("Nothing in view is larger than {}, so none can be hidden: I count {}.", target.phrase, what(n)),
            ),
            Step::LookedBehind { .. } | Step::TableFull { .. } => (
                Decision::Answer(Answer::Count(n as u8)),
                format!("I have looked behind everything that could hide {}: I count {}.", target.phrase, what(n)),
            ),
            Step::Answer { .. } => (Decision::Answer(Answer::Count(n as u8)), format!("No moves left: I count {}.", what(n))),
        };
        PolicyOutput::new(decision, reasoning)
    }
}

pub(crate) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}
