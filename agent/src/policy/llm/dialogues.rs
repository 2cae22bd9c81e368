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

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_llm::Message;
use roep_sim::generator::{mix, Generator, GeneratorConfig, Holdout, Level, Pair, PairFilter};
use roep_sim::{Catalog, ObjectSet, ObjectSpec, Scene};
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
pub fn action_text(d: Decision) -> &'static str {
    match d {
        Decision::Rotate(roep_sim::world::Direction::Left) => ACTIONS[0],
        Decision::Rotate(roep_sim::world::Direction::Right) => ACTIONS[1],
        Decision::Answer(true) => ACTIONS[2],
        Decision::Answer(false) => ACTIONS[3],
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
    let (source, sample) = if roll < 0.4 {
        (Source::Levels, thesis.sample(config.seed, Level::L4, index))
    } else if roll < 0.5 {
        (Source::LevelsNoCapacity, thesis.sample(config.seed, Level::L4, index))
    } else if roll < 0.7 {
        (Source::AllObjects, all.sample(config.seed ^ 0xa11, Level::L4, index))
    } else {
        // A two-object scene (visible or occluded) and one or two random others.
        loop {
            let level = if rng.gen_bool(0.5) { Level::L2 } else { Level::L3 };
            let mut s = all.sample(config.seed ^ 0xc1u64, level, rng.gen());
            let extra = rng.gen_range(1..=2);
            if let Some(scene) = all.add_objects(&mut rng, &s.scene, extra, &[s.query]) {
                if !holds_out(&config.holdout, catalog, &scene, s.query) {
                    s.truth = scene.contains(s.query);
                    s.scene = scene;
                    break (Source::Clutter, s);
                }
            }
        }
    };
    let target = catalog.get(sample.query);
    let question = phrase_question(&mut rng, target, catalog);
    let max_objects = (source == Source::Levels || source == Source::AllObjects).then_some(2);
    let mut robot = SimRobot::new(catalog, sample.scene, &perception.clone().seed(mix(config.seed, index ^ 0x5ee)))?;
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
