//! Table 5.2's rule, stated once: given what the robot saw and which objects in its first view
//! could hide the target, what to do next. The `ideal` policy feeds it the catalog's sizes; the
//! structured LLM chain feeds it the model's size judgements. Each words the reason its own way.

use roep_sim::world::Direction;
use roep_vision::Detection;

use super::EpisodeView;

/// The picture's horizontal centre, pixels (half the camera's 256): it splits left from right, and
/// a detection without a box is taken to stand there.
const IMAGE_CENTRE: f32 = 128.0;

/// The rule's next step and the reason for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step<'a> {
    /// The target has been seen, or no moves are left: answer from the sightings.
    Answer {
        /// Whether the target has been seen: the answer.
        seen: bool,
    },
    /// Nothing in the first view could hide the target: no. `empty` when the view held nothing.
    NothingCouldHide {
        /// The first view held no detection at all.
        empty: bool,
    },
    /// The view holds as many objects as the table can: no hidden one is left to find.
    TableFull {
        /// Objects in the current view.
        count: usize,
    },
    /// The space behind `occluder` has been looked into and the target is not there: no.
    LookedBehind {
        /// The detection the target could have been behind.
        occluder: &'a Detection,
    },
    /// Circle the table towards `side` to look behind `occluder`.
    LookBehind {
        /// The highest-ranked detection that could hide the target.
        occluder: &'a Detection,
        /// The way to circle: the way the robot already moved, else [`side_for`] the occluder.
        side: Direction,
    },
}

/// The rule itself, generalised from the thesis's two-object tables to cluttered ones.
///
/// `could_hide` ranks a detection that could hide the target (`None`: it cannot). Every object
/// seen so far that could hide it is an occluder, first seen in some view; the space behind it
/// counts as looked into once the robot has made `reveal_moves` moves since that view (circling
/// one way shifts the viewpoint for every object at once, so one walk looks behind them all).
/// The robot circles while an occluder's space is still unseen, towards the side of the
/// picture where more of those occluders stand (by box area; the highest-ranked one's side on a
/// tie), and keeps that direction once it has moved. `max_objects` is the table's capacity when
/// the task states one. With one occluder in the first view (every thesis level) this is table
/// 5.2's rule exactly: the top-ranked (the last of equals, as `Iterator::max_by` picks) is the
/// one looked behind, for `reveal_moves` moves towards its side.
pub fn next_step<'a>(
    view: &EpisodeView<'a>,
    target_seen: bool,
    could_hide: impl Fn(&Detection) -> Option<f64>,
    max_objects: Option<usize>,
    reveal_moves: usize,
) -> Step<'a> {
    if target_seen || view.moves_left == 0 {
        return Step::Answer { seen: target_seen };
    }
    // (observation index of its first sighting, the detection then, rank), in sighting order.
    let mut occluders: Vec<(usize, &'a Detection, f64)> = Vec::new();
    for (i, o) in view.observations.iter().enumerate() {
        for d in &o.detections {
            if !occluders.iter().any(|(_, e, _)| e.label == d.label) {
                if let Some(rank) = could_hide(d) {
                    occluders.push((i, d, rank));
                }
            }
        }
    }
    let top = |set: &mut dyn Iterator<Item = &(usize, &'a Detection, f64)>| set.max_by(|a, b| a.2.total_cmp(&b.2)).map(|o| o.1);
    let Some(highest) = top(&mut occluders.iter()) else {
        return Step::NothingCouldHide { empty: view.observations[0].detections.is_empty() };
    };
    let count = view.current().detections.len();
    if max_objects.is_some_and(|m| count >= m) {
        return Step::TableFull { count };
    }
    // Moves since observation i: each move adds one observation.
    let pending: Vec<_> = occluders.iter().filter(|(i, ..)| view.moves.saturating_sub(*i) < reveal_moves).collect();
    let Some(occluder) = top(&mut pending.iter().copied()) else {
        return Step::LookedBehind { occluder: highest };
    };
    let side = view
        .observations
        .windows(2)
        .find_map(|w| {
            (w[0].pose != w[1].pose).then(|| if w[1].pose == w[0].pose.after(Direction::Left) { Direction::Left } else { Direction::Right })
        })
        .unwrap_or_else(|| {
            let area = |dir: Direction| -> f32 {
                pending.iter().filter(|(_, d, _)| side_for(d) == dir).map(|(_, d, _)| d.bbox.map_or(0.0, |b| b.area())).sum()
            };
            let (left, right) = (area(Direction::Left), area(Direction::Right));
            if pending.len() < 2 || left == right {
                side_for(occluder)
            } else if left > right {
                Direction::Left
            } else {
                Direction::Right
            }
        });
    Step::LookBehind { occluder, side }
}

/// The side to circle towards: the side of the picture the occluder stands on. Measured with
/// `cargo run --release -p roep-sim --example reveal`, the two sides are nearly equal (which
/// side hides the object depends on where behind the occluder it lies, which no observation
/// tells), so the rule only has to be consistent; it is not the thesis RL model's fixed
/// `circle_left`.
pub fn side_for(occluder: &Detection) -> Direction {
    let u = occluder.bbox.map(|b| b.center().0).unwrap_or(IMAGE_CENTRE);
    if u < IMAGE_CENTRE {
        Direction::Left
    } else {
        Direction::Right
    }
}
