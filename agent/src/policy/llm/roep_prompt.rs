//! roep's own prompt format, the one its reasoning adapter for SmolLM2-135M was trained on:
//! shorter than appendix A's (a small model reads every token at a cost), observations that say
//! which side of the picture each object is on, and replies that name the target, whether it
//! was seen, and every larger object that could hide it, then one action line.
//!
//! [`teacher`] writes the reply table 5.2's rule gives with the catalog's sizes (the training
//! dialogues are made of these), and [`check_reasoning`] checks that a reply's reasoning
//! supports its action, whoever wrote it.

use crate::policy::Answer;
use roep_llm::Message;
use roep_sim::catalog::Category;
use roep_sim::{Catalog, ObjectSpec};
use roep_vision::Detection;

use crate::policy::table52::{next_step, Step};
use crate::policy::{Decision, EpisodeView};

/// The system message: one line, so that training pays little for it.
pub const SYSTEM: &str =
    "You are roep, a robot at a round table. You find out whether an object is on the table; an object can hide behind a larger one.";

/// Moves after which the space behind an occluder counts as looked into (the ideal's).
pub const REVEAL_MOVES: usize = 2;

/// The picture's horizontal centre the side is judged against, pixels (half the camera's 256).
const IMAGE_CENTRE: f32 = 128.0;

/// A size category as the replies write it.
pub fn size_word(c: Category) -> &'static str {
    match c {
        Category::Small => "small",
        Category::Medium => "medium",
        Category::Large => "large",
    }
}

/// "I see a pencil on the left, a mug on the right and a laptop on the right.", left to right.
pub fn observation_text(detections: &[Detection], catalog: &Catalog) -> String {
    let mut items: Vec<(f32, String)> = detections
        .iter()
        .filter_map(|d| {
            let spec = catalog.by_name(&d.label)?;
            let x = d.bbox.map(|b| b.center().0).unwrap_or(IMAGE_CENTRE);
            let side = if x < IMAGE_CENTRE { "on the left" } else { "on the right" };
            Some((x, format!("{} {side}", spec.phrase)))
        })
        .collect();
    items.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
    let names: Vec<String> = items.into_iter().map(|(_, s)| s).collect();
    match names.len() {
        0 => "I see nothing on the table.".into(),
        1 => format!("I see {}.", names[0]),
        n => format!("I see {} and {}.", names[..n - 1].join(", "), names[n - 1]),
    }
}

/// The first user message: the question, the first observation, and the table's capacity when
/// the task states one.
pub fn first_message(question: &str, detections: &[Detection], catalog: &Catalog, max_objects: Option<usize>) -> Message {
    let mut text = format!("Question: {question}\nObservation: {}", observation_text(detections, catalog));
    if let Some(m) = max_objects {
        text.push_str(&format!("\nThe table holds at most {m} objects."));
    }
    Message::user(text)
}

/// The user message after move `moves` (counted from 1).
pub fn later_message(moves: usize, detections: &[Detection], catalog: &Catalog) -> Message {
    let s = if moves == 1 { "" } else { "s" };
    Message::user(format!("Observation after {moves} move{s}: {}", observation_text(detections, catalog)))
}

/// "pencil (small), mug (medium), laptop (large)": the view's catalog objects left to right with
/// their sizes, or "nothing".
fn in_view(detections: &[Detection], catalog: &Catalog) -> String {
    let mut dets: Vec<&Detection> = detections.iter().collect();
    dets.sort_by(|a, b| {
        a.bbox.map(|x| x.center().0).unwrap_or(IMAGE_CENTRE).total_cmp(&b.bbox.map(|x| x.center().0).unwrap_or(IMAGE_CENTRE))
    });
    let parts: Vec<String> =
        dets.iter().filter_map(|d| catalog.by_name(&d.label)).map(|o| format!("{} ({})", o.noun(), size_word(o.category))).collect();
    if parts.is_empty() {
        "nothing".into()
    } else {
        parts.join(", ")
    }
}

/// The reply table 5.2's rule gives with the catalog's sizes, and its decision: what roep's
/// adapter is trained to write. It names the target and its size, copies what is in view with
/// sizes (a small model compares better against a list it has just written), says whether the
/// target is there, and gives the reason for the action.
pub fn teacher(view: &EpisodeView, target: &ObjectSpec, catalog: &Catalog, max_objects: Option<usize>) -> (String, Decision) {
    let t = target.noun();
    let head = format!("Target: {t} ({}). In view: {}.", size_word(target.category), in_view(&view.current().detections, catalog));
    let seen = view.seen(&target.name);
    let could_hide = |d: &Detection| catalog.by_name(&d.label).filter(|o| o.category > target.category).map(|o| o.category as u8 as f64);
    let step = next_step(view, seen, could_hide, max_objects, REVEAL_MOVES);
    let noun = |d: &Detection| catalog.by_name(&d.label).map_or(d.label.clone(), |o| o.noun().to_string());
    let now = view.current().detections.iter().any(|d| d.label == target.name);
    match step {
        Step::Answer { seen: true } if now => (format!("{head} The {t} is in view: the answer is yes."), Decision::Answer(Answer::YES)),
        Step::Answer { seen: true } => (format!("{head} I have seen the {t}: the answer is yes."), Decision::Answer(Answer::YES)),
        Step::Answer { seen: false } => {
            (format!("{head} No {t}, and I have made {} moves: the answer is no.", view.moves), Decision::Answer(Answer::NO))
        }
        Step::NothingCouldHide { .. } => (
            format!("{head} No {t}, and nothing in view is larger: nothing could hide it, so the answer is no."),
            Decision::Answer(Answer::NO),
        ),
        Step::TableFull { count } => (
            format!("{head} No {t}. The table holds at most {} objects and I see {count}: the answer is no.", max_objects.unwrap_or(count)),
            Decision::Answer(Answer::NO),
        ),
        Step::LookedBehind { occluder } => {
            (format!("{head} No {t}. I have looked behind the {}: the answer is no.", noun(occluder)), Decision::Answer(Answer::NO))
        }
        Step::LookBehind { occluder, side } => {
            (format!("{head} No {t}. The {} is larger and could hide it, so I look behind it.", noun(occluder)), Decision::Rotate(side))
        }
    }
}

/// Whether a reply's reasoning supports its decision: a move names an object seen in the
/// episode that the catalog says is larger than the target, as what could hide it; a yes names
/// the target as in view (or seen) and it was seen; a no says nothing could hide it, that it
/// looked behind, that the table is full, or that the moves ran out, and the target was not
/// seen. `Err` says what is missing.
pub fn check_reasoning(
    reasoning: &str,
    decision: Decision,
    view: &EpisodeView,
    target: &ObjectSpec,
    catalog: &Catalog,
) -> Result<(), String> {
    let text = reasoning.to_lowercase();
    let t = target.noun().to_lowercase();
    if !text.contains(&t) {
        return Err(format!("the reasoning does not name the target ({t})"));
    }
    match decision {
        Decision::Rotate(_) => {
            let seen: Vec<&ObjectSpec> =
                view.observations.iter().flat_map(|o| o.detections.iter()).filter_map(|d| catalog.by_name(&d.label)).collect();
            let named = seen.iter().any(|o| {
                o.category > target.category && text.contains(&format!("the {} is larger and could hide it", o.noun().to_lowercase()))
            });
            if named {
                Ok(())
            } else {
                Err("a move, but no larger object seen is named as what could hide the target".into())
            }
        }
        Decision::Answer(Answer::YES) => {
            let says = text.contains(&format!("the {t} is in view")) || text.contains(&format!("i have seen the {t}"));
            if says && view.seen(&target.name) {
                Ok(())
            } else {
                Err("a yes, but the target is not named as seen (or was not seen)".into())
            }
        }
        Decision::Answer(Answer::Count(_)) => Err("the reasoning check covers yes-or-no answers only, not counts".into()),
        Decision::Answer(Answer::NO) => {
            let reasons = ["nothing could hide it", "i have looked behind", "the table holds at most", "moves: the answer is no"];
            if view.seen(&target.name) {
                return Err("a no, although the target was seen".into());
            }
            if reasons.iter().any(|r| text.contains(r)) {
                Ok(())
            } else {
                Err("a no without a reason (nothing could hide it, looked behind, table full, no moves left)".into())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Observation;
    use roep_sim::world::{Direction, PoseIndex};
    use roep_vision::BBox;

    fn det(label: &str, x: f32) -> Detection {
        Detection { label: label.into(), score: 1.0, bbox: Some(BBox::from_corners(x - 10.0, 100.0, x + 10.0, 140.0)) }
    }

    fn obs(pose: i64, d: Vec<Detection>) -> Observation {
        Observation { pose: PoseIndex::new(pose), detections: d, base: None, scan: None, image_path: None, features: None, frame: None }
    }

    #[test]
    fn observations_say_the_side_of_each_object() {
        let c = Catalog::embedded();
        let t = observation_text(&[det("laptop", 200.0), det("pencil", 40.0), det("mug", 120.0)], c);
        assert_eq!(t, "I see a pencil on the left, a mug on the left and a laptop on the right.");
        assert_eq!(observation_text(&[], c), "I see nothing on the table.");
    }

    #[test]
    fn the_teacher_follows_table_5_2_and_its_reasoning_checks() {
        let c = Catalog::embedded();
        let q = crate::policy::Question::new("Is there an eraser on the table?");
        let eraser = c.by_name("eraser").unwrap();
        let first = vec![obs(0, vec![det("pencil", 40.0), det("mug", 120.0), det("laptop", 200.0)])];
        let view = EpisodeView { question: &q, observations: &first, moves: 0, moves_left: 6 };
        let (r, d) = teacher(&view, eraser, c, None);
        assert_eq!(d, Decision::Rotate(Direction::Right), "{r}");
        assert_eq!(r, "Target: eraser (small). In view: pencil (small), mug (medium), laptop (large). No eraser. The laptop is larger and could hide it, so I look behind it.");
        check_reasoning(&r, d, &view, eraser, c).unwrap();
        // After the move the eraser appears: yes.
        let two = vec![first[0].clone(), obs(1, vec![det("mug", 100.0), det("eraser", 150.0), det("laptop", 210.0)])];
        let view = EpisodeView { question: &q, observations: &two, moves: 1, moves_left: 5 };
        let (r, d) = teacher(&view, eraser, c, None);
        assert_eq!(d, Decision::Answer(Answer::YES));
        check_reasoning(&r, d, &view, eraser, c).unwrap();
        // A laptop cannot hide behind a pencil and a mug: no at once.
        let laptop = c.by_name("laptop").unwrap();
        let small = vec![obs(0, vec![det("pencil", 40.0), det("mug", 120.0)])];
        let view = EpisodeView { question: &q, observations: &small, moves: 0, moves_left: 6 };
        let (r, d) = teacher(&view, laptop, c, None);
        assert_eq!(d, Decision::Answer(Answer::NO));
        assert!(r.contains("nothing could hide it"), "{r}");
        check_reasoning(&r, d, &view, laptop, c).unwrap();
        // Reasoning that names a smaller object as the hiding place does not pass.
        let bad = "Target: laptop (large). In view: pencil (small), mug (medium). No laptop. The pencil is larger and could hide it, so I look behind it.";
        assert!(check_reasoning(bad, Decision::Rotate(Direction::Left), &view, laptop, c).is_err());
        assert!(check_reasoning("Target: laptop (large). The answer is no.", Decision::Answer(Answer::NO), &view, laptop, c).is_err());
    }
}
