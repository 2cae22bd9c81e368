//! The ideal strategy of table 5.2, with catalog sizes.
//!
//! Predict at once when the target is seen, or when nothing in view is larger than the target
//! (nothing could hide it), or when the view already holds as many objects as the task allows.
//! Otherwise circle the table to look behind the larger object, turning to the side that
//! reveals the space behind it soonest, and stop as soon as the answer is certain: the target
//! appears, a hidden second object appears instead, or the hidden space has been looked into.

use roep_sim::world::Direction;
use roep_sim::Catalog;
use roep_vision::Detection;

use super::{answer_from_sightings, target_of, Decision, EpisodeView, Policy, PolicyError, PolicyOutput};

/// Image width the policy assumes for box centres when a detection has no box.
const IMAGE_CENTRE: f32 = 128.0;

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

    /// Overrides how many moves look into the hidden space (default 2).
    pub fn with_reveal_moves(mut self, n: usize) -> Self {
        self.reveal_moves = n.max(1);
        self
    }

    /// The side to circle towards: the side of the picture the occluder stands on. The same
    /// measurement shows the two sides nearly equal (which side hides the object depends on
    /// where behind the occluder it lies, which no observation tells), so the rule only has
    /// to be consistent, and it is not the thesis RL model's fixed `circle_left`.
    pub fn side_for(occluder: &Detection) -> Direction {
        let u = occluder.bbox.map(|b| b.center().0).unwrap_or(IMAGE_CENTRE);
        if u < IMAGE_CENTRE {
            Direction::Left
        } else {
            Direction::Right
        }
    }
}

impl Policy for Ideal<'_> {
    fn name(&self) -> &str {
        "ideal"
    }

    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "max_objects": self.max_objects, "reveal_moves": self.reveal_moves })
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = target_of(self.catalog, view)?;
        if view.seen(&target.name) || view.moves_left == 0 {
            return Ok(answer_from_sightings(view, target));
        }
        let first = &view.observations[0];
        let known = |d: &&Detection| self.catalog.by_name(&d.label).is_some();
        let largest = first
            .detections
            .iter()
            .filter(known)
            .max_by_key(|d| self.catalog.by_name(&d.label).map(|o| o.category));
        let Some(occluder) = largest.filter(|d| self.catalog.by_name(&d.label).is_some_and(|o| o.category > target.category)) else {
            let what = if first.detections.is_empty() { "nothing".to_string() } else { "nothing larger than it".to_string() };
            return Ok(PolicyOutput { calls: Vec::new(),
                decision: Decision::Answer(false),
                reasoning: format!("I see {what} that could hide {}, so the answer is no.", target.phrase),
            });
        };
        let occ = self.catalog.by_name(&occluder.label).expect("filtered to known labels");
        let current = view.current().detections.len();
        if self.max_objects.is_some_and(|m| current >= m) {
            return Ok(PolicyOutput { calls: Vec::new(),
                decision: Decision::Answer(false),
                reasoning: format!(
                    "I see {current} objects, as many as the table holds, and none is {}: the answer is no.",
                    target.noun()
                ),
            });
        }
        if view.moves >= self.reveal_moves {
            return Ok(PolicyOutput { calls: Vec::new(),
                decision: Decision::Answer(false),
                reasoning: format!("I have looked behind {} and {} is not there: the answer is no.", occ.phrase, target.phrase),
            });
        }
        // Keep circling the way we started.
        let side = view
            .observations
            .windows(2)
            .find_map(|w| (w[0].pose != w[1].pose).then(|| if w[1].pose == w[0].pose.after(Direction::Left) { Direction::Left } else { Direction::Right }))
            .unwrap_or_else(|| Self::side_for(occluder));
        Ok(PolicyOutput { calls: Vec::new(),
            decision: Decision::Rotate(side),
            reasoning: format!(
                "I see {}. {} is smaller than {} and could be hidden behind it, so I {} to look behind it.",
                occ.phrase,
                capitalise(&target.phrase),
                occ.noun(),
                side.action_name()
            ),
        })
    }
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}
