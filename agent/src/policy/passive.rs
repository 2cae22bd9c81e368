//! The passive baseline: answer from the first view, never move.

use roep_sim::Catalog;

use super::{answer_from_sightings, target_of, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};

/// Answers from the first view without moving.
pub struct Passive<'c> {
    catalog: &'c Catalog,
}

impl<'c> Passive<'c> {
    /// Finds question targets in `catalog`.
    pub fn new(catalog: &'c Catalog) -> Self {
        Passive { catalog }
    }
}

impl Policy for Passive<'_> {
    fn name(&self) -> &str {
        "passive"
    }
    fn spec(&self) -> PolicySpec {
        PolicySpec::rule("passive")
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        Ok(answer_from_sightings(view, target_of(self.catalog, view)?))
    }
}
