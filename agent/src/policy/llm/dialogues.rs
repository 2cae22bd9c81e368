//! Training dialogues for roep's reasoning adapter, made in the simulator.
//!
//! Each dialogue is one episode as the paper chain with roep's prompt would hold it: the
//! question (in one of many phrasings), the scene description the detector gives of the
//! rendered view, and the reply table 5.2's rule writes with the catalog's sizes
//! ([`roep_prompt::teacher`]), then the next observation after each move, until it answers.
//! Scenes are the generator's levels (at most two objects; the prompt then states the table's
//! capacity most of the time), the same with every catalog object (appendix A's demo objects),
//! and cluttered tables of three or four objects (a generated pair plus random others, no
//! capacity stated). Size questions of the structured chain (`--sizes ask`) are added with the
//! catalog's answers. Pairs held out for table 5.5 never appear, in scenes or size questions.

use crate::policy::Answer;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_llm::{EmbeddedBackend, LlmError, Message, Role};
use roep_sim::generator::{mix, Generator, GeneratorConfig, Holdout, Level, Pair, PairFilter};
use roep_sim::{Catalog, Category, ObjectSet, ObjectSpec, Scene};
use serde::Serialize;

use super::paper::ACTIONS;
use super::prompts::{fill, PromptSet};
use super::roep_prompt::{self, teacher};
use super::structured::Relation;
use crate::episode::run_episode;
use crate::perception::Perception;
use crate::policy::{target_of, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec, Question};
use crate::sim_robot::SimRobot;

/// Where a dialogue's scene came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A generated L4 scene over table 5.1's objects, the table's capacity stated.
    Levels,
    /// The same without the capacity.
    LevelsNoCapacity,
    /// A generated L4 scene over every catalog object.
    AllObjects,
    /// A generated pair with one or two more objects.
    Clutter,
    /// The target among one or two objects no larger than it (mostly of its own size, and its
    /// look-alikes such as a button battery for a battery), on the table or not: nothing in view
    /// could hide it.
    NoLarger,
    /// The target beside one object a size category larger, on the table or not: that one
    /// object could hide it. The contrast to
    /// [`Source::NoLarger`], whose phrase "nothing in view is larger" leaked onto such tables.
    OneUp,
    /// A size question of the structured chain.
    Size,
}

/// One training dialogue.
#[derive(Debug, Clone, Serialize)]
pub struct Dialogue {
    /// Where its scene (or size question) came from.
    pub source: Source,
    /// The conversation: the system message, then a user and an assistant turn per step (one of
    /// each for a size question).
    pub messages: Vec<Message>,
}

/// The phrasings questions are asked in; `{a}` is the object with its article, `{the}` with
/// "the", `{plural}` its plural.
const PHRASINGS: [&str; 12] = [
    "Is there {a} on the table?",
    "Is there {a} on the table?",
    "Is there {a}?",
    "Do you see {a}?",
    "Can you find {the}?",
    "Is {a} on the table?",
    "Are there any {plural} on the table?",
    "Is there {a} anywhere on the table?",
    "Tell me whether there is {a} on the table.",
    "Do you have {a} on the table?",
    "Can you see {a} here?",
    "Is there {a} somewhere on this table?",
];

/// A question about `target` in a random phrasing the robot accepts.
pub fn phrase_question(rng: &mut ChaCha8Rng, target: &ObjectSpec, catalog: &Catalog) -> Question {
    loop {
        let p = PHRASINGS.choose(rng).expect("phrasings");
        let text = p.replace("{a}", &target.phrase).replace("{the}", &format!("the {}", target.noun())).replace("{plural}", &target.plural);
        let q = Question::new(text);
        if q.answerable(catalog).is_ok_and(|t| t.id == target.id) {
            return q;
        }
    }
}

/// The teacher as a policy, so that episodes run through the same runner as every other.
struct Teacher<'c> {
    catalog: &'c Catalog,
    max_objects: Option<usize>,
}

impl Policy for Teacher<'_> {
    fn name(&self) -> &str {
        "teacher"
    }
    fn spec(&self) -> PolicySpec {
        PolicySpec::rule("ideal").with_max_objects(self.max_objects)
    }
    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let target = target_of(self.catalog, view)?;
        let (reasoning, decision) = teacher(view, target, self.catalog, self.max_objects);
        Ok(PolicyOutput::new(decision, format!("{reasoning}\nAction: {}", action_text(decision))))
    }
}

/// The action line's text of a decision.
pub fn action_text(d: Decision) -> String {
    match d {
        Decision::Rotate(roep_sim::world::Direction::Left) => ACTIONS[0].into(),
        Decision::Rotate(roep_sim::world::Direction::Right) => ACTIONS[1].into(),
        Decision::Answer(Answer::YES) => ACTIONS[2].into(),
        Decision::Answer(Answer::NO) => ACTIONS[3].into(),
        Decision::Answer(Answer::Count(n)) => format!("stop_and_predict => Answer: {n}"),
    }
}

/// What dialogues to make.
#[derive(Debug, Clone)]
pub struct DialogueConfig {
    /// How many episode dialogues to make (indices `0..episodes`); size questions come on top.
    pub episodes: usize,
    /// Seeds the scenes, phrasings and perception; each dialogue mixes its index in.
    pub seed: u64,
    /// Pairs that must never appear (table 5.5's held-out split).
    pub holdout: Option<Holdout>,
    /// The share of episodes on [`Source::NoLarger`] tables, taken from the cluttered ones.
    pub no_larger: Share,
    /// The share on [`Source::OneUp`] tables, taken from the cluttered ones after `no_larger`.
    pub one_up: Share,
}

impl DialogueConfig {
    /// The configuration, if the two shares fit in the cluttered tables' part together.
    pub fn new(episodes: usize, seed: u64, holdout: Option<Holdout>, no_larger: Share, one_up: Share) -> Result<Self, String> {
        if no_larger.share() + one_up.share() > Share::MAX + 1e-9 {
            return Err(format!(
                "the no-larger ({}) and one-up ({}) shares add up to more than the cluttered tables' {}",
                no_larger.share(),
                one_up.share(),
                Share::MAX
            ));
        }
        Ok(DialogueConfig { episodes, seed, holdout, no_larger, one_up })
    }
}

/// A share of the episodes, from 0 to [`Share::MAX`]: what [`Source::NoLarger`] or
/// [`Source::OneUp`] takes from the cluttered tables' 30%. 0 (the default) leaves the source out
/// and every other dialogue exactly as it was (the shipped adapter: no-larger 0.1, one-up 0.06).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Share(f64);

impl Share {
    /// The most a share may be: all of the cluttered tables' part.
    pub const MAX: f64 = 0.3;

    /// `share` if it lies in `0..=MAX`.
    pub fn new(share: f64) -> Result<Self, String> {
        if (0.0..=Self::MAX).contains(&share) {
            Ok(Share(share))
        } else {
            Err(format!("{share} is not a share from 0 to {} (it comes out of the cluttered tables' 30%)", Self::MAX))
        }
    }

    /// The share, 0 to [`Share::MAX`].
    pub fn share(self) -> f64 {
        self.0
    }
}

/// Why a dialogue could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DialogueError {
    /// Running the teacher's episode failed.
    #[error(transparent)]
    Episode(#[from] crate::episode::EpisodeError),
    /// The simulated robot could not be set up for the scene.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
}

fn holds_out(h: &Option<Holdout>, catalog: &Catalog, scene: &Scene, query: roep_sim::ObjectId) -> bool {
    let Some(h) = h else { return false };
    let mut ids: Vec<roep_sim::ObjectId> = scene.objects.iter().map(|o| o.id).collect();
    ids.push(query);
    ids.iter().enumerate().any(|(i, &a)| {
        ids[i + 1..].iter().any(|&b| a != b && catalog.get(a).category != catalog.get(b).category && h.contains(Pair::new(a, b)))
    })
}

/// A [`Source::NoLarger`] scene: a target, one or two others of its size or smaller (its
/// look-alikes, whose names contain one another's, half the time), and the target itself 40% of
/// the time. Those size-mates were the adapter's mistakes: a key beside a battery called larger.
fn no_larger(rng: &mut ChaCha8Rng, all: &Generator, holdout: &Option<Holdout>) -> (Scene, roep_sim::ObjectId) {
    let catalog = all.catalog();
    loop {
        let target = catalog.get(*all.objects().choose(rng).expect("objects"));
        let alike = |o: &ObjectSpec| o.id != target.id && (o.noun().contains(target.noun()) || target.noun().contains(o.noun()));
        let same: Vec<&ObjectSpec> =
            all.objects().iter().map(|&id| catalog.get(id)).filter(|o| o.id != target.id && o.category == target.category).collect();
        let smaller: Vec<&ObjectSpec> = all.objects().iter().map(|&id| catalog.get(id)).filter(|o| o.category < target.category).collect();
        let mut others: Vec<roep_sim::ObjectId> = Vec::new();
        if let Some(a) = all.objects().iter().map(|&id| catalog.get(id)).find(|o| alike(o)) {
            if rng.gen_bool(0.5) {
                others.push(a.id);
            }
        }
        let n = rng.gen_range(1..=2);
        while others.len() < n {
            // Mostly the target's own size: the comparison the model got wrong.
            let pool = if smaller.is_empty() || rng.gen_bool(0.75) { &same } else { &smaller };
            let Some(o) = pool.choose(rng) else { break };
            if !others.contains(&o.id) {
                others.push(o.id);
            }
        }
        if others.is_empty() {
            continue;
        }
        if let Some(placed) = with_target(rng, all, holdout, target.id, others) {
            return placed;
        }
    }
}

/// `others` with the target added 40% of the time, shuffled and placed; `None` if they do not
/// fit on the table or the scene holds a held-out pair.
fn with_target(
    rng: &mut ChaCha8Rng,
    all: &Generator,
    holdout: &Option<Holdout>,
    target: roep_sim::ObjectId,
    mut ids: Vec<roep_sim::ObjectId>,
) -> Option<(Scene, roep_sim::ObjectId)> {
    if rng.gen_bool(0.4) {
        ids.push(target);
    }
    ids.shuffle(rng);
    let scene = all.place_objects(rng, &ids)?;
    (!holds_out(holdout, all.catalog(), &scene, target)).then_some((scene, target))
}

/// The category one step up from `c`; none above large.
fn next_larger(c: Category) -> Option<Category> {
    match c {
        Category::Small => Some(Category::Medium),
        Category::Medium => Some(Category::Large),
        Category::Large => None,
    }
}

/// A [`Source::OneUp`] scene: a target and one object exactly one size category larger (the
/// only one that could hide it), the target itself 40% of the time. A large target is drawn
/// again: nothing is larger than it. Until session 22 half of these tables held a third object
/// of the target's size or smaller; the candidate trained on them (docs/llm.md) then called
/// such size-mates larger, so the tables pair only the two sizes now.
fn one_up(rng: &mut ChaCha8Rng, all: &Generator, holdout: &Option<Holdout>) -> (Scene, roep_sim::ObjectId) {
    let catalog = all.catalog();
    let objects: Vec<&ObjectSpec> = all.objects().iter().map(|&id| catalog.get(id)).collect();
    loop {
        let target = *objects.choose(rng).expect("objects");
        let larger: Vec<&ObjectSpec> = objects.iter().copied().filter(|o| Some(o.category) == next_larger(target.category)).collect();
        let Some(big) = larger.choose(rng) else { continue };
        if let Some(placed) = with_target(rng, all, holdout, target.id, vec![big.id]) {
            return placed;
        }
    }
}

/// Dialogue `index` of the episodes: its scene drawn from `index`, run with `perception`.
pub fn episode_dialogue<'c>(
    catalog: &'c Catalog,
    config: &DialogueConfig,
    perception: &Perception<'c>,
    index: u64,
) -> Result<Dialogue, DialogueError> {
    let pairs = config.holdout.clone().map(PairFilter::Exclude).unwrap_or_default();
    let thesis = Generator::new(catalog, GeneratorConfig { pairs: pairs.clone(), ..Default::default() });
    let all = Generator::new(catalog, GeneratorConfig { objects: ObjectSet::All, pairs, ..Default::default() });
    let mut rng = ChaCha8Rng::seed_from_u64(mix(config.seed, index));
    let roll: f64 = rng.gen();
    let of = |s: roep_sim::generator::Sample| (s.scene, s.query);
    let (source, (scene, query)) = if roll < 0.4 {
        (Source::Levels, of(thesis.sample(config.seed, Level::L4, index)))
    } else if roll < 0.5 {
        (Source::LevelsNoCapacity, of(thesis.sample(config.seed, Level::L4, index)))
    } else if roll < 0.7 {
        (Source::AllObjects, of(all.sample(config.seed ^ 0xa11, Level::L4, index)))
    } else if roll < 0.7 + config.no_larger.share() {
        (Source::NoLarger, no_larger(&mut rng, &all, &config.holdout))
    } else if roll < 0.7 + config.no_larger.share() + config.one_up.share() {
        (Source::OneUp, one_up(&mut rng, &all, &config.holdout))
    } else {
        // A two-object scene (visible or occluded) and one or two random others.
        loop {
            let level = if rng.gen_bool(0.5) { Level::L2 } else { Level::L3 };
            let s = all.sample(config.seed ^ 0xc1u64, level, rng.gen());
            let extra = rng.gen_range(1..=2);
            if let Some(scene) = all.add_objects(&mut rng, &s.scene, extra, &[s.query]) {
                if !holds_out(&config.holdout, catalog, &scene, s.query) {
                    break (Source::Clutter, (scene, s.query));
                }
            }
        }
    };
    let target = catalog.get(query);
    let question = phrase_question(&mut rng, target, catalog);
    let max_objects = (source == Source::Levels || source == Source::AllObjects).then_some(2);
    let mut robot = SimRobot::new(catalog, scene, &perception.clone().seed(mix(config.seed, index ^ 0x5ee)))?;
    let mut teacher = Teacher { catalog, max_objects };
    let trace = run_episode(&mut robot, &mut teacher, &question, catalog, index)?;
    let mut messages = vec![Message::system(roep_prompt::SYSTEM)];
    for (k, step) in trace.steps.iter().enumerate() {
        let m = if k == 0 {
            roep_prompt::first_message(&question.text, &step.observation.detections, catalog, max_objects)
        } else {
            roep_prompt::later_message(k, &step.observation.detections, catalog)
        };
        messages.push(m);
        messages.push(Message::assistant(step.output.reasoning.clone()));
    }
    Ok(Dialogue { source, messages })
}

/// The structured chain's size questions (`--sizes ask`, no hint) with the catalog's answers,
/// every ordered pair of different catalog objects not held out.
pub fn size_dialogues(catalog: &Catalog, holdout: &Option<Holdout>) -> Vec<Dialogue> {
    let prompts = PromptSet::embedded();
    let mut out = Vec::new();
    for t in catalog.objects() {
        for o in catalog.objects() {
            if t.id == o.id || holdout.as_ref().is_some_and(|h| t.category != o.category && h.contains(Pair::new(t.id, o.id))) {
                continue;
            }
            let relation = Relation::of_categories(o.category, t.category);
            let text = fill(&prompts.structured_size, &[("hint", ""), ("target", t.phrase.as_str()), ("object", o.phrase.as_str())]);
            out.push(Dialogue {
                source: Source::Size,
                messages: vec![Message::user(text.trim_end()), Message::assistant(relation.word())],
            });
        }
    }
    out
}

/// Marks with 2 the decision of every assistant turn in `train`: up to `n` tokens from the end
/// of the turn's opening "Target: t (size). In view: ....", and with `actions` the action line
/// after "Action:". A split is found as the tokens the conversation shares with one whose turn
/// stops there; a turn without those parts, or one not ending on a token boundary, keeps its
/// 1s. Returns (turns marked, turns left). `roep dialogues --mark-decisions N --mark-actions`;
/// train.py weights the 2s by its config's `decision_weight`.
pub fn mark_decisions(
    tokenizer: &EmbeddedBackend,
    messages: &[Message],
    ids: &[u32],
    train: &mut [u8],
    n: Option<usize>,
    actions: bool,
) -> Result<(usize, usize), LlmError> {
    let (mut marked, mut left) = (0, 0);
    for (k, m) in messages.iter().enumerate().filter(|(_, m)| m.role == Role::Assistant) {
        let head = n.and_then(|n| opening_len(&m.content).map(|b| (b, n)));
        let action = if actions { action_len(&m.content).map(|b| (b, usize::MAX)) } else { None };
        if (n.is_some() && head.is_none()) || (actions && action.is_none()) {
            left += 1;
            continue;
        }
        let mut clean = true;
        for (bytes, limit) in head.into_iter().chain(action) {
            let mut cut = messages[..k].to_vec();
            cut.push(Message::assistant(&m.content[..bytes]));
            let toks = tokenizer.chat_tokens(&cut)?;
            let shared = ids.iter().zip(&toks).take_while(|(a, b)| a == b).count();
            // A clean split leaves only the template's end of turn (and its newline) unshared.
            if toks.len() - shared > 2 || train.get(shared) != Some(&1) || shared == 0 || train[shared - 1] == 0 {
                clean = false;
                continue;
            }
            train[shared..].iter_mut().take_while(|t| **t > 0).take(limit).for_each(|t| *t = 2);
        }
        if clean {
            marked += 1;
        } else {
            left += 1;
        }
    }
    Ok((marked, left))
}

/// Bytes of a reply up to its action line's "Action:" (the space after it starts the choice's
/// first token).
fn action_len(reply: &str) -> Option<usize> {
    reply.rfind("\nAction:").map(|i| i + "\nAction:".len())
}

/// Bytes of a reply's opening "Target: t (size). In view: ...." through its full stop.
fn opening_len(reply: &str) -> Option<usize> {
    if !reply.starts_with("Target: ") {
        return None;
    }
    let list = reply.find(" In view: ")?;
    reply[list..].find(". ").map(|i| list + i + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_share_is_a_fraction_the_cluttered_tables_can_give() {
        for ok in [0.0, 0.1, Share::MAX] {
            assert_eq!(Share::new(ok).unwrap().share(), ok);
        }
        for bad in [-0.01, 0.31, 1.0, f64::NAN] {
            assert!(Share::new(bad).unwrap_err().contains("not a share"), "{bad}");
        }
        assert_eq!(Share::default().share(), 0.0, "no such tables by default");
    }

    #[test]
    fn no_larger_scenes_hold_nothing_that_could_hide_the_target_and_keep_the_holdout_out() {
        let catalog = Catalog::embedded();
        let holdout = Some(Holdout::thesis(catalog, ObjectSet::Thesis, 21, 0).unwrap());
        let all = Generator::new(catalog, GeneratorConfig { objects: ObjectSet::All, ..Default::default() });
        let (mut present, mut look_alikes, mut same_size) = (0, 0, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let (scene, query) = no_larger(&mut rng, &all, &holdout);
            let target = catalog.get(query);
            let others: Vec<&ObjectSpec> = scene.objects.iter().filter(|o| o.id != query).map(|o| catalog.get(o.id)).collect();
            assert!((1..=2).contains(&others.len()), "{} others", others.len());
            assert!(others.iter().all(|o| o.category <= target.category), "{} beside a larger object", target.name);
            assert!(!holds_out(&holdout, catalog, &scene, query), "a held-out pair");
            present += usize::from(scene.contains(query));
            same_size += usize::from(others.iter().any(|o| o.category == target.category));
            look_alikes += usize::from(others.iter().any(|o| o.name.contains(&target.name) || target.name.contains(&o.name)));
        }
        // About 40% with the target, mostly size-mates, and the battery's look-alike now and then.
        assert!((650..950).contains(&present), "{present} of 2000 with the target");
        assert!(same_size > 1400, "{same_size} of 2000 with an object of the target's size");
        assert!(look_alikes > 20, "{look_alikes} of 2000 with a look-alike");
    }

    #[test]
    fn one_up_scenes_hold_exactly_one_object_that_could_hide_the_target() {
        let catalog = Catalog::embedded();
        let holdout = Some(Holdout::thesis(catalog, ObjectSet::Thesis, 21, 0).unwrap());
        let all = Generator::new(catalog, GeneratorConfig { objects: ObjectSet::All, ..Default::default() });
        let mut present = 0;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..2000 {
            let (scene, query) = one_up(&mut rng, &all, &holdout);
            let target = catalog.get(query);
            let others: Vec<&ObjectSpec> = scene.objects.iter().filter(|o| o.id != query).map(|o| catalog.get(o.id)).collect();
            let larger: Vec<_> = others.iter().filter(|o| o.category > target.category).collect();
            assert_eq!(larger.len(), 1, "{} beside {} larger objects", target.name, larger.len());
            assert_eq!(Some(larger[0].category), next_larger(target.category), "one category up");
            assert_eq!(others.len(), 1, "only the larger object beside the target");
            assert!(!holds_out(&holdout, catalog, &scene, query), "a held-out pair");
            present += usize::from(scene.contains(query));
        }
        assert!((650..950).contains(&present), "{present} of 2000 with the target");
    }

    #[test]
    fn the_two_shares_must_fit_in_the_cluttered_part() {
        let s = |x| Share::new(x).unwrap();
        assert!(DialogueConfig::new(1, 0, None, s(0.1), s(0.1)).is_ok());
        assert!(DialogueConfig::new(1, 0, None, s(0.3), s(0.0)).is_ok());
        let e = DialogueConfig::new(1, 0, None, s(0.2), s(0.2)).unwrap_err();
        assert!(e.contains("add up to more"), "{e}");
    }

    #[test]
    fn the_opening_ends_at_the_full_stop_after_the_list_in_view() {
        let r = "Target: eraser (small). In view: pencil (small), laptop (large). No eraser. The laptop is larger.";
        assert_eq!(&r[..opening_len(r).unwrap()], "Target: eraser (small). In view: pencil (small), laptop (large).");
        let r = "Target: mug (medium). In view: nothing. No mug, and nothing in view is larger.";
        assert_eq!(&r[..opening_len(r).unwrap()], "Target: mug (medium). In view: nothing.");
        assert_eq!(opening_len("larger"), None);
        assert_eq!(opening_len("Target: mug (medium). In view: nothing."), None, "no decision after it");
        let r = "Target: mug (medium). In view: nothing. No mug.\nAction: stop_and_predict => Answer: no";
        assert_eq!(&r[action_len(r).unwrap()..], " stop_and_predict => Answer: no");
        assert_eq!(action_len("No action line."), None);
    }
}
