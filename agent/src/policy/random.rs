//! The random baseline (section 5.6): each step picks one of the three actions uniformly,
//! which gives the thesis's 1.82 expected moves under the six-move limit.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_sim::world::Direction;
use roep_sim::Catalog;

use super::{answer_from_sightings, target_of, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};

/// Picks one of the three actions uniformly at each step, reseeded per episode by
/// [`Policy::reset`].
pub struct RandomPolicy<'c> {
    catalog: &'c Catalog,
    rng: ChaCha8Rng,
}

impl<'c> RandomPolicy<'c> {
    /// Finds question targets in `catalog`; seeded with 0 until the first [`Policy::reset`].
    pub fn new(catalog: &'c Catalog) -> Self {
        RandomPolicy { catalog, rng: ChaCha8Rng::seed_from_u64(0) }
    }
}

impl Policy for RandomPolicy<'_> {
    fn name(&self) -> &str {
        "random"
    }
    fn spec(&self) -> PolicySpec {
        PolicySpec::rule("random")
    }
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = target_of(self.catalog, view)?;
        let pick = self.rng.gen_range(0..3);
        if view.moves_left == 0 || pick == 2 {
            return Ok(answer_from_sightings(view, target));
        }
        let d = if pick == 0 { Direction::Left } else { Direction::Right };
        Ok(PolicyOutput::new(Decision::Rotate(d), format!("I pick {} at random.", d.action_name())))
    }
}
