//! A new rule baseline, as a user would add one: this file, and one line registering it.
//! It looks left once, then answers from what it saw.

use roep_sim::world::Direction;
use roep_sim::Catalog;

use roep_agent::policy::{Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec, Rule};

pub struct LookLeftOnce<'c> {
    catalog: &'c Catalog,
}

/// The registration line's argument.
pub const RULE: Rule =
    Rule { name: "look-left", about: "one rotate_left, then answers", build: |c, _| Box::new(LookLeftOnce { catalog: c }) };

impl Policy for LookLeftOnce<'_> {
    fn name(&self) -> &str {
        "look-left"
    }
    fn spec(&self) -> PolicySpec {
        PolicySpec::rule("look-left")
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = view.question.target(self.catalog).ok_or_else(|| PolicyError::UnknownTarget(view.question.text.clone()))?;
        if view.moves == 0 {
            return Ok(PolicyOutput::new(Decision::Rotate(Direction::Left), "one look from the left first"));
        }
        Ok(PolicyOutput::new(Decision::Answer(view.seen(&target.name).into()), "answering from what I saw"))
    }
}
