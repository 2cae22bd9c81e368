//! The exhaustive baseline: `rotate_left` as often as allowed (six times), then answer.

use roep_sim::world::Direction;
use roep_sim::Catalog;

use super::{answer_from_sightings, target_of, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};

/// Circles the table with `rotate_left` until no moves are left, then answers from what it saw.
pub struct Exhaustive<'c> {
    catalog: &'c Catalog,
}

impl<'c> Exhaustive<'c> {
    /// Finds question targets in `catalog`.
    pub fn new(catalog: &'c Catalog) -> Self {
        Exhaustive { catalog }
    }
}

impl Policy for Exhaustive<'_> {
    fn name(&self) -> &str {
        "exhaustive"
    }
    fn spec(&self) -> PolicySpec {
        PolicySpec::rule("exhaustive")
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = target_of(self.catalog, view)?;
        if view.moves_left == 0 {
            return Ok(answer_from_sightings(view, target));
        }
        Ok(PolicyOutput::new(
            Decision::Rotate(Direction::Left),
            format!("I look from every side before answering: move {} of 6.", view.moves + 1),
        ))
    }
}
