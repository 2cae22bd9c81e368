//! The scene generator of section 5.4.2: query, answer and scene type drawn first, then a scene
//! rejection-sampled to match, with occlusion decided by ray casting from the start pose.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use crate::catalog::{Catalog, ObjectId, ObjectSet};
use crate::physics::SceneWorld;
use crate::scene::{apart, PlacedObject, Scene};
use crate::visibility::Thresholds;
use crate::world::{Camera, CameraModel, PoseIndex, CAMERA_HEIGHT, PLACEMENT_RADIUS};

/// The three scene types, a third of the data each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneType {
    /// One object.
    One,
    /// Two objects, both visible from the start pose.
    TwoVisible,
    /// Two objects, the smaller occluded by the larger from the start pose.
    TwoOccluded,
    /// Three to six objects (L5-clutter): several possible occluders, up to three objects hidden
    /// from the start pose, sometimes behind an occluder that is itself partly hidden.
    Clutter,
    /// A counting table (C1, C2): several instances of the asked-about class, each hidden from
    /// the start pose with probability 0.8 behind a larger object.
    Count,
}

/// Test levels of table 5.3/5.4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, serde::Deserialize)]
pub enum Level {
    /// L1-1-vis: one object (scene type `One`).
    #[serde(rename = "L1-1-vis")]
    L1,
    /// L2-2-vis: two objects, both visible from the start pose.
    #[serde(rename = "L2-2-vis")]
    L2,
    /// L3-2-occ: two objects, the smaller occluded from the start pose.
    #[serde(rename = "L3-2-occ")]
    L3,
    /// L4-overall: an even mix of the three scene types.
    #[serde(rename = "L4-overall")]
    L4,
    /// L5-clutter: three to six objects (scene type `Clutter`). Not in the thesis.
    #[serde(rename = "L5-clutter")]
    L5,
    /// L6-overall: an even mix of L4's three scene types and L5's cluttered tables. Not in the
    /// thesis.
    #[serde(rename = "L6-overall")]
    L6,
    /// C1-count: "How many X are on the table?", 0 to 2 of X among one or two other objects.
    /// Not in the thesis; chapter 6's counting task adapted.
    #[serde(rename = "C1-count")]
    C1,
    /// C2-count: 0 to 3 of X among two or three other objects.
    #[serde(rename = "C2-count")]
    C2,
}

impl Level {
    /// The thesis's four levels, L1 first (what `all` means on the command line).
    pub const ALL: [Level; 4] = [Level::L1, Level::L2, Level::L3, Level::L4];
    /// The levels beyond the thesis: cluttered tables.
    pub const BEYOND: [Level; 2] = [Level::L5, Level::L6];
    /// The six levels of existence questions.
    pub const EVERY: [Level; 6] = [Level::L1, Level::L2, Level::L3, Level::L4, Level::L5, Level::L6];
    /// The counting levels: "How many X are on the table?".
    pub const COUNTING: [Level; 2] = [Level::C1, Level::C2];

    /// The level's name as the thesis's tables write it, e.g. `L3-2-occ`.
    pub fn name(self) -> &'static str {
        match self {
            Level::L1 => "L1-1-vis",
            Level::L2 => "L2-2-vis",
            Level::L3 => "L3-2-occ",
            Level::L4 => "L4-overall",
            Level::L5 => "L5-clutter",
            Level::L6 => "L6-overall",
            Level::C1 => "C1-count",
            Level::C2 => "C2-count",
        }
    }

    /// The most instances of the asked-about class a counting level puts on the table (counts
    /// are drawn evenly from 0 to it); `None` for the existence levels.
    pub fn max_count(self) -> Option<usize> {
        match self {
            Level::C1 => Some(2),
            Level::C2 => Some(3),
            _ => None,
        }
    }

    /// The other objects (not of the asked-about class) on a counting level's tables.
    fn count_others(self) -> std::ops::RangeInclusive<usize> {
        match self {
            Level::C1 => 1..=2,
            _ => 2..=3,
        }
    }

    /// How many objects the level's tables hold at most: the task's stated capacity that
    /// policies may use (two in the thesis's levels).
    pub fn max_objects(self) -> usize {
        match self {
            Level::L1 | Level::L2 | Level::L3 | Level::L4 => 2,
            Level::L5 | Level::L6 => *CLUTTER_OBJECTS.end(),
            Level::C1 | Level::C2 => self.max_count().unwrap_or(0) + *self.count_others().end(),
        }
    }

    /// The scene type of a level, or `None` for L4's even mix.
    pub fn scene_type(self) -> Option<SceneType> {
        match self {
            Level::L1 => Some(SceneType::One),
            Level::L2 => Some(SceneType::TwoVisible),
            Level::L3 => Some(SceneType::TwoOccluded),
            Level::L4 | Level::L6 => None,
            Level::L5 => Some(SceneType::Clutter),
            Level::C1 | Level::C2 => Some(SceneType::Count),
        }
    }

    /// A `--level` value: `all` (the thesis's four), `beyond` (L5 and L6), `every` (all six
    /// existence levels), `count` (C1 and C2), `none`, or a comma-separated list of names.
    pub fn parse_list(s: &str) -> Result<Vec<Level>, String> {
        match s.trim() {
            "all" => Ok(Level::ALL.to_vec()),
            "beyond" => Ok(Level::BEYOND.to_vec()),
            "every" => Ok(Level::EVERY.to_vec()),
            "count" | "counting" => Ok(Level::COUNTING.to_vec()),
            "none" | "" => Ok(Vec::new()),
            list => list.split(',').map(|l| l.trim().parse::<Level>()).collect(),
        }
    }

    fn tag(self) -> u64 {
        self as u64 + 1
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Level {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let l = s.to_ascii_lowercase();
        Level::EVERY.into_iter().chain(Level::COUNTING).find(|lv| lv.name().to_ascii_lowercase() == l || lv.name()[..2].to_ascii_lowercase() == l).ok_or_else(
            || format!("unknown level `{s}`: expected one of L1-1-vis, L2-2-vis, L3-2-occ, L4-overall, L5-clutter, L6-overall, C1-count, C2-count (or L1..L6, C1, C2)"),
        )
    }
}

/// An unordered pair of objects from different size categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct Pair(ObjectId, ObjectId);

impl Pair {
    /// The pair of `a` and `b`, whichever order they come in.
    pub fn new(a: ObjectId, b: ObjectId) -> Self {
        if a <= b {
            Pair(a, b)
        } else {
            Pair(b, a)
        }
    }
    /// The two objects, lower id first.
    pub fn objects(self) -> (ObjectId, ObjectId) {
        (self.0, self.1)
    }
}

/// A holdout size the thesis does not define.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("--holdout {0}: the thesis's splits hold out 21 or 42 pairs")]
pub struct HoldoutSizeError(pub usize);

/// Object pairs held out of training (section 5.6.3): 7 or 14 of the 49 pairs of each of the
/// three category combinations, chosen at random from a seed before training.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Holdout {
    /// Seed the held-out pairs were drawn from.
    pub seed: u64,
    /// The held-out pairs, the same number from each of the three category combinations.
    pub pairs: BTreeSet<Pair>,
}

impl Holdout {
    /// `per_combination` pairs (7 for the 21-pair split, 14 for the 42-pair split) from each of
    /// [Large, Medium], [Large, Small], [Medium, Small], over the objects of `set`.
    pub fn new(catalog: &Catalog, set: ObjectSet, per_combination: usize, seed: u64) -> Self {
        use crate::catalog::Category::*;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 0x401d));
        let ids = catalog.set(set);
        let of = |c| ids.iter().copied().filter(|&i| catalog.get(i).category == c).collect::<Vec<_>>();
        let mut pairs = BTreeSet::new();
        for (a, b) in [(Large, Medium), (Large, Small), (Medium, Small)] {
            let mut all: Vec<Pair> = of(a).iter().flat_map(|&x| of(b).into_iter().map(move |y| Pair::new(x, y))).collect();
            all.shuffle(&mut rng);
            pairs.extend(all.into_iter().take(per_combination));
        }
        Holdout { seed, pairs }
    }

    /// Table 5.5's splits: `pairs` is 21 or 42 held-out cross-category pairs over `set`.
    pub fn thesis(catalog: &Catalog, set: ObjectSet, pairs: usize, seed: u64) -> Result<Self, HoldoutSizeError> {
        match pairs {
            21 | 42 => Ok(Self::new(catalog, set, pairs / 3, seed)),
            n => Err(HoldoutSizeError(n)),
        }
    }

    /// Whether `p` is held out.
    pub fn contains(&self, p: Pair) -> bool {
        self.pairs.contains(&p)
    }
}

/// Which two-object pairs a generator may use.
#[derive(Debug, Clone, Default)]
pub enum PairFilter {
    /// Every pair may be used.
    #[default]
    Any,
    /// Training data: never the held-out pairs.
    Exclude(Holdout),
    /// Holdout test data: only the held-out pairs.
    Only(Holdout),
}

impl PairFilter {
    fn allows(&self, p: Pair) -> bool {
        match self {
            PairFilter::Any => true,
            PairFilter::Exclude(h) => !h.contains(p),
            PairFilter::Only(h) => h.contains(p),
        }
    }
}

/// Classes held out of training entirely (never asked about, never on the table), and the test
/// data that involves them: generalising to an object never seen, not only to a new pair.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum ClassFilter {
    /// Every class of the object set may be used.
    #[default]
    Any,
    /// Training data: these classes never appear.
    Exclude(BTreeSet<ObjectId>),
    /// Test data: one of these classes is asked about or on the table (or both).
    Involve(BTreeSet<ObjectId>),
    /// Test data: one of these classes is the object asked about (present or not).
    Asked(BTreeSet<ObjectId>),
    /// Test data: one of these classes is on the table, and another object is asked about.
    Beside(BTreeSet<ObjectId>),
}

/// Why a list of classes cannot be held out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClassHoldoutError {
    /// A name the catalog does not know.
    #[error("--holdout-class: `{name}` is not a catalog object; the object set holds: {known}")]
    Unknown {
        /// The name given.
        name: String,
        /// The set's object names, comma-separated.
        known: String,
    },
    /// A catalog object outside the generator's object set: it is never drawn anyway.
    #[error("--holdout-class: `{0}` is not in the object set scenes are drawn from")]
    NotInSet(String),
    /// Too few objects of a category would remain for its scenes.
    #[error("--holdout-class: holding out {held} leaves {left} {category:?} object(s); at least 2 of each category must remain")]
    EmptiesCategory {
        /// The classes asked to be held out.
        held: String,
        /// The category that would run short.
        category: crate::catalog::Category,
        /// Its objects that would remain.
        left: usize,
    },
}

/// The classes `names` (catalog names or synonyms) of `set`, checked so that every category
/// keeps at least two objects for training.
pub fn held_out_classes(catalog: &Catalog, set: ObjectSet, names: &[String]) -> Result<BTreeSet<ObjectId>, ClassHoldoutError> {
    let ids = catalog.set(set);
    let mut held = BTreeSet::new();
    for name in names {
        let spec = catalog.lookup(name).ok_or_else(|| ClassHoldoutError::Unknown {
            name: name.clone(),
            known: ids.iter().map(|&i| catalog.get(i).name.as_str()).collect::<Vec<_>>().join(", "),
        })?;
        if !ids.contains(&spec.id) {
            return Err(ClassHoldoutError::NotInSet(spec.name.clone()));
        }
        held.insert(spec.id);
    }
    for category in ids.iter().map(|&i| catalog.get(i).category).collect::<BTreeSet<_>>() {
        let left = ids.iter().filter(|&&i| catalog.get(i).category == category && !held.contains(&i)).count();
        if left < 2 {
            let held = held.iter().map(|&i| catalog.get(i).name.as_str()).collect::<Vec<_>>().join(", ");
            return Err(ClassHoldoutError::EmptiesCategory { held, category, left });
        }
    }
    Ok(held)
}

impl ClassFilter {
    /// Whether a sample asking about `query` could be kept: lets the generator redraw the
    /// query before placing anything (the same distribution as rejecting whole samples).
    fn may_ask(&self, query: ObjectId) -> bool {
        match self {
            ClassFilter::Asked(set) => set.contains(&query),
            ClassFilter::Beside(set) => !set.contains(&query),
            _ => true,
        }
    }

    /// Whether a drawn sample may be kept.
    fn keeps(&self, query: ObjectId, scene: &Scene) -> bool {
        let on_table = |set: &BTreeSet<ObjectId>| scene.objects.iter().any(|o| set.contains(&o.id));
        match self {
            ClassFilter::Any | ClassFilter::Exclude(_) => true,
            ClassFilter::Involve(set) => set.contains(&query) || on_table(set),
            ClassFilter::Asked(set) => set.contains(&query),
            ClassFilter::Beside(set) => !set.contains(&query) && on_table(set),
        }
    }
}

/// Generator settings.
#[derive(Debug, Clone, Default)]
pub struct GeneratorConfig {
    /// Which catalog objects scenes are drawn from.
    pub objects: ObjectSet,
    /// Visible-fraction thresholds that decide what counts as visible or occluded.
    pub thresholds: Thresholds,
    /// Which two-object pairs may be drawn: any, all but a holdout, or only a holdout.
    pub pairs: PairFilter,
    /// Which classes may appear: any, all but some held out, or only samples involving them.
    pub classes: ClassFilter,
}

/// One generated episode: the scene and the question's ground truth. Policies never see this;
/// only the simulator that renders the scene and the evaluator that scores answers do.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// The objects on the table.
    pub scene: Scene,
    /// The object the question asks about.
    pub query: ObjectId,
    /// Whether the queried object is on the table: the correct answer.
    pub truth: bool,
    /// The scene type drawn (for L4 one of the three at random).
    pub scene_type: SceneType,
    /// On a counting level, how many of the queried object are on the table: the correct
    /// answer to "How many X are on the table?". `None` on the existence levels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
}

/// Draws samples. Each sample is a pure function of (seed, level, index), so evaluations are
/// reproducible however they are split over threads.
pub struct Generator<'c> {
    catalog: &'c Catalog,
    config: GeneratorConfig,
    ids: Vec<ObjectId>,
    camera: Camera,
}

/// How many objects an L5-clutter table holds.
pub const CLUTTER_OBJECTS: std::ops::RangeInclusive<usize> = 3..=6;

/// Placement attempts for one pair before another pair is drawn.
const PLACEMENT_TRIES: usize = 60;
/// Pair draws before the whole sample (query and answer included) is drawn again.
const PAIR_TRIES: usize = 40;
const GAP: f32 = 0.005;

impl<'c> Generator<'c> {
    /// A generator over `config.objects` of `catalog`, judging visibility from the start pose's default camera.
    pub fn new(catalog: &'c Catalog, config: GeneratorConfig) -> Self {
        let mut ids = catalog.set(config.objects);
        if let ClassFilter::Exclude(out) = &config.classes {
            ids.retain(|i| !out.contains(i));
        }
        let camera = Camera::of_pose(PoseIndex::START, CameraModel::default());
        Generator { catalog, config, ids, camera }
    }

    /// The catalog the samples' objects come from.
    pub fn catalog(&self) -> &'c Catalog {
        self.catalog
    }

    /// Ids of the objects the generator may place, in catalog order.
    pub fn objects(&self) -> &[ObjectId] {
        &self.ids
    }

    /// Whether `level` can be drawn under the class filter: `Err` says why not (a counting
    /// level asks only about classes smaller than some other, so `Asked` with large classes
    /// alone has no sample).
    pub fn check_level(&self, level: Level) -> Result<(), String> {
        let cat = |i: ObjectId| self.catalog.get(i).category;
        if let (ClassFilter::Asked(set), true) = (&self.config.classes, level.max_count().is_some()) {
            if !set.iter().any(|&i| self.ids.iter().any(|&o| cat(o) > cat(i))) {
                let names = set.iter().map(|&i| self.catalog.get(i).name.as_str()).collect::<Vec<_>>().join(", ");
                return Err(format!(
                    "{}: counting questions ask only about objects something larger can hide, and {names} cannot be hidden",
                    level.name()
                ));
            }
        }
        Ok(())
    }

    /// The `index`-th sample of `level` under `seed`.
    pub fn sample(&self, seed: u64, level: Level, index: u64) -> Sample {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(seed, level.tag()), index));
        // Test data that must involve a class is drawn until a sample does, from the same
        // stream: still a pure function of (seed, level, index).
        loop {
            let s = self.draw(&mut rng, level);
            if self.config.classes.keeps(s.query, &s.scene) {
                return s;
            }
        }
    }

    fn draw(&self, rng: &mut ChaCha8Rng, level: Level) -> Sample {
        if let Some(max) = level.max_count() {
            return self.counting(rng, level, max);
        }
        loop {
            let query = *self.ids.choose(rng).expect("the object set is never empty");
            if !self.config.classes.may_ask(query) {
                continue;
            }
            let truth = rng.gen_bool(0.5);
            let scene_type = level.scene_type().unwrap_or_else(|| match level {
                Level::L6 => [SceneType::One, SceneType::TwoVisible, SceneType::TwoOccluded, SceneType::Clutter][rng.gen_range(0..4)],
                _ => [SceneType::One, SceneType::TwoVisible, SceneType::TwoOccluded][rng.gen_range(0..3)],
            });
            let scene = match scene_type {
                SceneType::One => Some(self.one(rng, query, truth)),
                SceneType::TwoVisible | SceneType::TwoOccluded => self.two(rng, query, truth, scene_type),
                SceneType::Clutter => self.clutter(rng, query, truth),
                SceneType::Count => unreachable!("counting levels return above"),
            };
            if let Some(scene) = scene {
                return Sample { scene, query, truth, scene_type, count: None };
            }
        }
    }

    /// `scene` with `n` more objects of the generator's set (none of them `avoid`, none already
    /// on the table) placed uniformly where they keep clear of the others; `None` when there is
    /// no room after many tries. Visibility is not constrained: a new object may hide another.
    pub fn add_objects(&self, rng: &mut ChaCha8Rng, scene: &Scene, n: usize, avoid: &[ObjectId]) -> Option<Scene> {
        let mut out = scene.clone();
        for _ in 0..n {
            let mut not: Vec<ObjectId> = avoid.to_vec();
            not.extend(out.objects.iter().map(|o| o.id));
            if not.len() >= self.ids.len() {
                return None;
            }
            let id = self.other_than(rng, &not);
            self.place_clear(rng, &mut out, id)?;
        }
        Some(out)
    }

    /// A table with exactly the objects `ids`, each placed uniformly where it keeps clear of the
    /// others; `None` when one finds no room after many tries. Visibility is not constrained.
    pub fn place_objects(&self, rng: &mut ChaCha8Rng, ids: &[ObjectId]) -> Option<Scene> {
        let mut out = Scene { objects: Vec::with_capacity(ids.len()) };
        for &id in ids {
            self.place_clear(rng, &mut out, id)?;
        }
        Some(out)
    }

    fn place_clear(&self, rng: &mut ChaCha8Rng, scene: &mut Scene, id: ObjectId) -> Option<()> {
        let placed = (0..PLACEMENT_TRIES)
            .map(|_| self.uniform_place(rng, id))
            .find(|p| scene.objects.iter().all(|o| apart(self.catalog, o, p, GAP)))?;
        scene.objects.push(placed);
        Some(())
    }

    fn one(&self, rng: &mut ChaCha8Rng, query: ObjectId, truth: bool) -> Scene {
        let id = if truth { query } else { self.other_than(rng, &[query]) };
        // A lone object anywhere on the table is always fully in view (tested in `world`).
        Scene { objects: vec![self.uniform_place(rng, id)] }
    }

    fn two(&self, rng: &mut ChaCha8Rng, query: ObjectId, truth: bool, ty: SceneType) -> Option<Scene> {
        for _ in 0..PAIR_TRIES {
            let pair = self.pair(rng, query, truth)?;
            let (a, b) = pair.objects();
            let (big, small) = if self.catalog.get(a).category > self.catalog.get(b).category { (a, b) } else { (b, a) };
            for _ in 0..PLACEMENT_TRIES {
                let scene = match ty {
                    SceneType::TwoVisible => self.place_visible(rng, big, small),
                    _ => self.place_occluded(rng, big, small),
                };
                if let Some(s) = scene {
                    return Some(s);
                }
            }
        }
        None
    }

    /// A pair of different categories: containing the query for a yes, avoiding it for a no.
    fn pair(&self, rng: &mut ChaCha8Rng, query: ObjectId, truth: bool) -> Option<Pair> {
        let cat = |i: ObjectId| self.catalog.get(i).category;
        let candidates: Vec<Pair> = if truth {
            self.ids.iter().filter(|&&o| cat(o) != cat(query)).map(|&o| Pair::new(query, o)).collect()
        } else {
            let others: Vec<ObjectId> = self.ids.iter().copied().filter(|&o| o != query).collect();
            let mut v = Vec::new();
            for (i, &a) in others.iter().enumerate() {
                for &b in &others[i + 1..] {
                    if cat(a) != cat(b) {
                        v.push(Pair::new(a, b));
                    }
                }
            }
            v
        };
        let allowed: Vec<Pair> = candidates.into_iter().filter(|p| self.config.pairs.allows(*p)).collect();
        allowed.choose(rng).copied()
    }

    fn other_than(&self, rng: &mut ChaCha8Rng, not: &[ObjectId]) -> ObjectId {
        loop {
            let id = *self.ids.choose(rng).expect("the object set is never empty");
            if !not.contains(&id) {
                return id;
            }
        }
    }

    fn uniform_place(&self, rng: &mut ChaCha8Rng, id: ObjectId) -> PlacedObject {
        let r = PLACEMENT_RADIUS * rng.gen::<f32>().sqrt();
        let a = rng.gen_range(0.0..std::f32::consts::TAU);
        PlacedObject { id, x: r * a.cos(), y: r * a.sin(), yaw: rng.gen_range(0.0..std::f32::consts::TAU) }
    }

    fn place_visible(&self, rng: &mut ChaCha8Rng, big: ObjectId, small: ObjectId) -> Option<Scene> {
        let a = self.uniform_place(rng, big);
        let b = self.uniform_place(rng, small);
        if !apart(self.catalog, &a, &b, GAP) {
            return None;
        }
        let scene = Scene { objects: vec![a, b] };
        let w = SceneWorld::new(self.catalog, &scene);
        let v = self.config.thresholds.visible;
        (w.view_of(0, &self.camera).fraction >= v && w.view_of(1, &self.camera).fraction >= v).then_some(scene)
    }

    /// The occluder anywhere; the smaller object proposed in its shadow, along the start camera's
    /// line of sight behind it, then accepted only if the ray casts agree.
    fn place_occluded(&self, rng: &mut ChaCha8Rng, big: ObjectId, small: ObjectId) -> Option<Scene> {
        let a = self.uniform_place(rng, big);
        let b = self.behind(rng, &a, small, |rng, rb, _| rng.gen_range(-1.0..=1.0) * rb);
        if b.x.hypot(b.y) > PLACEMENT_RADIUS || !apart(self.catalog, &a, &b, GAP) {
            return None;
        }
        let scene = Scene { objects: vec![a, b] };
        let w = SceneWorld::new(self.catalog, &scene);
        let t = self.config.thresholds;
        if w.view_of(1, &self.camera).fraction >= t.occluded || w.view_of(0, &self.camera).fraction < t.visible {
            return None;
        }
        // Active perception must be able to succeed: some other pose shows it.
        let seen_elsewhere = PoseIndex::all().skip(1).any(|p| w.view_of(1, &Camera::of_pose(p, self.camera.model)).fraction >= t.visible);
        seen_elsewhere.then_some(scene)
    }
}

impl Generator<'_> {
    /// `id` proposed in the shadow of `occluder` as the start camera sees it: along the line
    /// of sight behind it, no farther than the occluder's top still hides `id`'s top, offset
    /// `side(rng, occluder's radius, id's radius)` metres across the line of sight. Not checked
    /// against the table's edge or the other objects.
    fn behind(
        &self,
        rng: &mut ChaCha8Rng,
        occluder: &PlacedObject,
        id: ObjectId,
        side: impl FnOnce(&mut ChaCha8Rng, f32, f32) -> f32,
    ) -> PlacedObject {
        let eye = self.camera.eye;
        let (dx, dy) = (occluder.x - eye[0], occluder.y - eye[1]);
        let dist = dx.hypot(dy);
        let (ux, uy) = (dx / dist, dy / dist);
        let (big, small) = (self.catalog.get(occluder.id), self.catalog.get(id));
        let drop = (CAMERA_HEIGHT - crate::world::TABLE_HEIGHT - big.height()).max(0.01);
        let reach = (big.height() - small.height()).max(0.0) * dist / drop;
        let behind = rng.gen_range(0.0..=(reach.min(0.5) + 0.02));
        let side = side(rng, big.footprint_radius(), small.footprint_radius());
        let along = big.footprint_radius() + small.footprint_radius() + GAP + behind;
        PlacedObject {
            id,
            x: occluder.x + ux * along - uy * side,
            y: occluder.y + uy * along + ux * side,
            yaw: rng.gen_range(0.0..std::f32::consts::TAU),
        }
    }

    /// An L5-clutter table: [`CLUTTER_OBJECTS`] distinct objects (the query among them for a
    /// yes). In half the yes scenes the target starts hidden behind a larger object, and then in
    /// a third of them that occluder is itself partly hidden behind a still larger one; up to two
    /// other objects start hidden too. Every hidden or partly hidden object is visible from some
    /// other pose, and every other object is visible from the start. `None` when the draw cannot
    /// be placed (the caller draws again).
    fn clutter(&self, rng: &mut ChaCha8Rng, query: ObjectId, truth: bool) -> Option<Scene> {
        let cat = |i: ObjectId| self.catalog.get(i).category;
        let n = rng.gen_range(CLUTTER_OBJECTS);
        let mut ids = if truth { vec![query] } else { Vec::new() };
        while ids.len() < n {
            let mut not = ids.clone();
            if !truth {
                not.push(query);
            }
            if not.len() >= self.ids.len() {
                return None;
            }
            ids.push(self.other_than(rng, &not));
        }
        // Roles, by index into `ids`: who hides behind whom from the start pose.
        let mut role = vec![Role::Free; n];
        let larger = |role: &[Role], of: usize, rng: &mut ChaCha8Rng| {
            let c: Vec<usize> = (0..n).filter(|&j| role[j] == Role::Free && cat(ids[j]) > cat(ids[of])).collect();
            c.choose(rng).copied()
        };
        let mut hidden = 0;
        if truth && rng.gen_bool(0.5) {
            // For a chain, the occluder must itself have a larger object to stand behind.
            let chain = rng.gen_bool(1.0 / 3.0);
            let bigger = |a: usize, b: usize| cat(ids[a]) > cat(ids[b]);
            let chainable: Vec<usize> = (0..n).filter(|&o| bigger(o, 0) && (0..n).any(|b| bigger(b, o))).collect();
            let occluder = match chainable.choose(rng) {
                Some(&o) if chain => Some(o),
                _ => larger(&role, 0, rng),
            };
            if let Some(o) = occluder {
                role[0] = Role::Hidden { behind: o };
                hidden += 1;
                if chain {
                    if let Some(b) = larger(&role, o, rng) {
                        role[o] = Role::Partly { behind: b };
                    }
                }
            }
        }
        let extra = rng.gen_range(0..=2usize.saturating_sub(hidden));
        for _ in 0..extra {
            let free: Vec<usize> = (0..n).filter(|&k| role[k] == Role::Free && !(truth && k == 0)).collect();
            let Some(&k) = free.choose(rng) else { break };
            // An object something hides cannot hide another, so occluders stay Free.
            if role.iter().any(|r| r.behind() == Some(k)) {
                continue;
            }
            if let Some(o) = larger(&role, k, rng) {
                role[k] = Role::Hidden { behind: o };
            }
        }
        // Free objects first, then the partly hidden, then the hidden, each in its occluder's shadow.
        let order: Vec<usize> = (0..n)
            .filter(|&k| role[k] == Role::Free)
            .chain((0..n).filter(|&k| matches!(role[k], Role::Partly { .. })))
            .chain((0..n).filter(|&k| matches!(role[k], Role::Hidden { .. })))
            .collect();
        // A chain (hidden behind the partly hidden) is a narrow target: give it more tries, or
        // the redraws would all but remove it.
        let chained = role.iter().any(|r| matches!(r, Role::Partly { .. }));
        let tries = if chained { 8 * PLACEMENT_TRIES } else { PLACEMENT_TRIES };
        'placement: for _ in 0..tries {
            let mut placed: Vec<Option<PlacedObject>> = vec![None; n];
            for &k in &order {
                let p = match role[k] {
                    Role::Free => self.uniform_place(rng, ids[k]),
                    Role::Hidden { behind } | Role::Partly { behind } => {
                        let occ = placed[behind].expect("occluders are placed first");
                        let partly = matches!(role[k], Role::Partly { .. });
                        self.behind(rng, &occ, ids[k], |rng, rb, rs| {
                            // Partly hidden: the edge of the shadow; hidden: anywhere across it.
                            let off = if partly { rng.gen_range((rb - rs).max(0.0)..=rb + rs) } else { rng.gen_range(0.0..=rb) };
                            if rng.gen_bool(0.5) {
                                off
                            } else {
                                -off
                            }
                        })
                    }
                };
                if p.x.hypot(p.y) > PLACEMENT_RADIUS || !placed.iter().flatten().all(|o| apart(self.catalog, o, &p, GAP)) {
                    continue 'placement;
                }
                placed[k] = Some(p);
            }
            let scene = Scene { objects: placed.into_iter().map(|p| p.expect("every object placed")).collect() };
            let w = SceneWorld::new(self.catalog, &scene);
            let t = self.config.thresholds;
            let ok = (0..n).all(|k| {
                let f = w.view_of(k, &self.camera).fraction;
                let shown_elsewhere =
                    || PoseIndex::all().skip(1).any(|p| w.view_of(k, &Camera::of_pose(p, self.camera.model)).fraction >= t.visible);
                match role[k] {
                    Role::Free => f >= t.visible,
                    Role::Partly { .. } => f >= t.occluded && f < t.visible && shown_elsewhere(),
                    Role::Hidden { .. } => f < t.occluded && shown_elsewhere(),
                }
            });
            if ok {
                return Some(scene);
            }
        }
        None
    }
}

impl Generator<'_> {
    /// A counting table (chapter 6's set-up, adapted): the goal class is a small or medium
    /// object; its count is drawn evenly from `0..=max`; [`Level::count_others`] other distinct
    /// objects stand around it, at least one larger than the goal. Each goal instance starts
    /// hidden (below the occluded fraction) behind a random larger object with probability 0.8,
    /// else in view; every hidden instance is in view from some other pose, every other object
    /// is in view from the start, and the goal's instances keep [`INSTANCE_GAP`] apart, so a
    /// robot that locates what it sees can tell them apart.
    fn counting(&self, rng: &mut ChaCha8Rng, level: Level, max: usize) -> Sample {
        let cat = |i: ObjectId| self.catalog.get(i).category;
        // Only goals the class filter lets be asked about; `check_level` refuses a filter that
        // leaves none (it would otherwise redraw for ever).
        let goals: Vec<ObjectId> =
            self.ids.iter().copied().filter(|&i| self.ids.iter().any(|&o| cat(o) > cat(i)) && self.config.classes.may_ask(i)).collect();
        assert!(!goals.is_empty(), "{level:?} under {:?}: Generator::check_level refuses this", self.config.classes);
        // The count is drawn once, so that redraws of a placement that failed cannot skew it.
        let count = rng.gen_range(0..=max);
        loop {
            let query = *goals.choose(rng).expect("goals is not empty");
            let n_others = rng.gen_range(level.count_others());
            let larger: Vec<ObjectId> = self.ids.iter().copied().filter(|&o| cat(o) > cat(query)).collect();
            let first = *larger.choose(rng).expect("goals have a larger object");
            let mut others = vec![first];
            while others.len() < n_others {
                let mut not = others.clone();
                not.push(query);
                if not.len() >= self.ids.len() {
                    break;
                }
                others.push(self.other_than(rng, &not));
            }
            let hide: Vec<Option<usize>> = (0..count)
                .map(|_| {
                    let occluders: Vec<usize> = (0..others.len()).filter(|&k| cat(others[k]) > cat(query)).collect();
                    rng.gen_bool(0.8).then(|| *occluders.choose(rng).expect("the first other object is larger"))
                })
                .collect();
            if let Some(scene) = self.place_counting(rng, query, &others, &hide) {
                return Sample { scene, query, truth: count > 0, scene_type: SceneType::Count, count: Some(count) };
            }
        }
    }

    /// Places `others` in view from the start, then one instance of `query` per entry of `hide`:
    /// behind that other object (hidden from the start, in view from some other pose), or in
    /// view. `None` when no placement passes the ray casts after many tries.
    fn place_counting(&self, rng: &mut ChaCha8Rng, query: ObjectId, others: &[ObjectId], hide: &[Option<usize>]) -> Option<Scene> {
        let t = self.config.thresholds;
        let n = others.len();
        'placement: for _ in 0..PLACEMENT_TRIES {
            let mut scene = Scene::default();
            for &id in others {
                if self.place_clear(rng, &mut scene, id).is_none() {
                    continue 'placement;
                }
            }
            for h in hide {
                let p = match *h {
                    Some(k) => self.behind(rng, &scene.objects[k], query, |rng, rb, _| rng.gen_range(-1.0..=1.0) * rb),
                    None => self.uniform_place(rng, query),
                };
                let clear = |o: &PlacedObject| {
                    let gap = if o.id == query { INSTANCE_GAP } else { GAP };
                    apart(self.catalog, o, &p, gap)
                };
                if p.x.hypot(p.y) > PLACEMENT_RADIUS || !scene.objects.iter().all(clear) {
                    continue 'placement;
                }
                scene.objects.push(p);
            }
            let w = SceneWorld::new(self.catalog, &scene);
            let ok = (0..scene.objects.len()).all(|k| {
                let f = w.view_of(k, &self.camera).fraction;
                let hidden = k >= n && hide[k - n].is_some();
                if !hidden {
                    return f >= t.visible;
                }
                f < t.occluded
                    && PoseIndex::all().skip(1).any(|p| w.view_of(k, &Camera::of_pose(p, self.camera.model)).fraction >= t.visible)
            });
            if ok {
                return Some(scene);
            }
        }
        None
    }
}

/// The least gap between two instances of a counting level's goal class, metres: a robot that
/// locates each sighting on the table from its box tells them apart at this distance.
pub const INSTANCE_GAP: f32 = 0.08;

/// What a clutter object is from the start pose; `behind` indexes its occluder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Visible.
    Free,
    /// Partly hidden behind a larger object.
    Partly { behind: usize },
    /// Hidden behind a larger object.
    Hidden { behind: usize },
}

impl Role {
    fn behind(self) -> Option<usize> {
        match self {
            Role::Free => None,
            Role::Partly { behind } | Role::Hidden { behind } => Some(behind),
        }
    }
}

/// splitmix64 of a seed combined with a stream number.
pub fn mix(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_deterministic_per_seed_level_and_index() {
        let g = Generator::new(Catalog::embedded(), GeneratorConfig::default());
        for i in 0..20 {
            let a = g.sample(7, Level::L4, i);
            let b = g.sample(7, Level::L4, i);
            assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
        }
        assert_ne!(serde_json::to_string(&g.sample(7, Level::L4, 0)).unwrap(), serde_json::to_string(&g.sample(8, Level::L4, 0)).unwrap());
    }

    /// The thesis's levels stay exactly as they were before L5 and L6 were added: a digest of
    /// the first 300 samples of each. Taken when `roep scene --json` gave the same 400 L1-L4
    /// scenes before and after the change, and `roep eval --policy ideal --detector gt` the
    /// same 40,000 episodes.
    #[test]
    fn thesis_levels_are_unchanged() {
        let g = Generator::new(Catalog::embedded(), GeneratorConfig::default());
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for level in Level::ALL {
            for i in 0..300 {
                for b in serde_json::to_string(&g.sample(2024, level, i)).unwrap().bytes() {
                    h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
                }
            }
        }
        assert_eq!(h, GOLDEN, "a thesis level's samples changed");
    }
    const GOLDEN: u64 = 463_513_883_551_926_445;

    #[test]
    fn holdouts_have_seven_or_fourteen_pairs_per_combination() {
        let c = Catalog::embedded();
        assert_eq!(Holdout::new(c, ObjectSet::Thesis, 7, 1).pairs.len(), 21);
        assert_eq!(Holdout::new(c, ObjectSet::Thesis, 14, 1).pairs.len(), 42);
        assert_ne!(Holdout::new(c, ObjectSet::Thesis, 7, 1), Holdout::new(c, ObjectSet::Thesis, 7, 2));
    }

    #[test]
    fn holdout_filters_are_obeyed() {
        let c = Catalog::embedded();
        let h = Holdout::new(c, ObjectSet::Thesis, 7, 3);
        let only = Generator::new(c, GeneratorConfig { pairs: PairFilter::Only(h.clone()), ..Default::default() });
        let excl = Generator::new(c, GeneratorConfig { pairs: PairFilter::Exclude(h.clone()), ..Default::default() });
        for i in 0..200 {
            let s = only.sample(1, Level::L3, i);
            assert!(h.contains(Pair::new(s.scene.objects[0].id, s.scene.objects[1].id)));
            let s = excl.sample(1, Level::L3, i);
            assert!(!h.contains(Pair::new(s.scene.objects[0].id, s.scene.objects[1].id)));
        }
    }

    #[test]
    fn a_class_held_out_never_appears_in_training_and_is_in_every_test_sample() {
        let c = Catalog::embedded();
        let held = held_out_classes(c, ObjectSet::Thesis, &["dice".to_string(), "laptop".to_string()]).unwrap();
        assert_eq!(held.len(), 2);
        let with = |classes: ClassFilter| Generator::new(c, GeneratorConfig { classes, ..Default::default() });
        let train = with(ClassFilter::Exclude(held.clone()));
        assert_eq!(train.objects().len(), c.set(ObjectSet::Thesis).len() - 2);
        let involves = |s: &Sample| held.contains(&s.query) || s.scene.objects.iter().any(|o| held.contains(&o.id));
        for level in [Level::L1, Level::L2, Level::L3, Level::L4, Level::L5, Level::C2] {
            for i in 0..150 {
                let s = train.sample(2, level, i);
                assert!(!involves(&s), "{level:?} {i}: {s:?}");
            }
        }
        let (involve, asked, beside) =
            (with(ClassFilter::Involve(held.clone())), with(ClassFilter::Asked(held.clone())), with(ClassFilter::Beside(held.clone())));
        let mut truths = [0usize; 2];
        for level in [Level::L1, Level::L3, Level::L4] {
            for i in 0..150 {
                assert!(involves(&involve.sample(2, level, i)));
                let a = asked.sample(2, level, i);
                assert!(held.contains(&a.query), "{level:?} {i}: {a:?}");
                truths[a.truth as usize] += 1;
                let b = beside.sample(2, level, i);
                assert!(!held.contains(&b.query) && b.scene.objects.iter().any(|o| held.contains(&o.id)), "{level:?} {i}: {b:?}");
                // Still a pure function of (seed, level, index).
                assert_eq!(format!("{:?}", asked.sample(2, level, i)), format!("{a:?}"));
            }
        }
        assert!(truths[0] > 100 && truths[1] > 100, "asked about both present and absent: {truths:?}");
        // Nothing hides a laptop, so no counting question asks about one.
        let laptop = held_out_classes(c, ObjectSet::Thesis, &["laptop".to_string()]).unwrap();
        let e = with(ClassFilter::Asked(laptop.clone())).check_level(Level::C1).unwrap_err();
        assert!(e.contains("laptop"), "{e}");
        assert!(with(ClassFilter::Asked(laptop)).check_level(Level::L3).is_ok());
        assert!(asked.check_level(Level::C2).is_ok());
        // The default generator is untouched by the filter's redraw loop.
        assert_eq!(
            format!("{:?}", with(ClassFilter::Any).sample(5, Level::L4, 7)),
            format!("{:?}", Generator::new(c, Default::default()).sample(5, Level::L4, 7))
        );
    }

    #[test]
    fn held_out_classes_are_checked() {
        let c = Catalog::embedded();
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let e = held_out_classes(c, ObjectSet::Thesis, &names(&["unicorn"])).unwrap_err();
        assert!(matches!(&e, ClassHoldoutError::Unknown { name, known } if name == "unicorn" && known.contains("laptop")), "{e}");
        let larges: Vec<String> = c
            .set(ObjectSet::Thesis)
            .into_iter()
            .filter(|&i| c.get(i).category == crate::catalog::Category::Large)
            .map(|i| c.get(i).name.clone())
            .collect();
        let e = held_out_classes(c, ObjectSet::Thesis, &larges[1..]).unwrap_err();
        assert!(matches!(e, ClassHoldoutError::EmptiesCategory { left: 1, .. }), "{e}");
        assert!(held_out_classes(c, ObjectSet::Thesis, &larges[2..]).is_ok());
        if let Some(extra) = c.objects().iter().find(|o| !o.thesis) {
            assert_eq!(
                held_out_classes(c, ObjectSet::Thesis, std::slice::from_ref(&extra.name)),
                Err(ClassHoldoutError::NotInSet(extra.name.clone()))
            );
        }
    }

    #[test]
    fn levels_parse_by_full_and_short_name() {
        assert_eq!("L3-2-occ".parse::<Level>().unwrap(), Level::L3);
        assert_eq!("l4".parse::<Level>().unwrap(), Level::L4);
        assert_eq!("L5".parse::<Level>().unwrap(), Level::L5);
        assert_eq!("L6-overall".parse::<Level>().unwrap(), Level::L6);
        let e = "L7".parse::<Level>().unwrap_err();
        assert!(e.contains("L1-1-vis") && e.contains("L5-clutter"));
        assert_eq!(Level::parse_list("all").unwrap(), Level::ALL);
        assert_eq!(Level::parse_list("L5, l2").unwrap(), vec![Level::L5, Level::L2]);
        assert!(Level::parse_list("L2,L9").is_err());
    }
    #[test]
    fn placed_objects_are_exactly_the_ones_asked_for_and_keep_clear_of_each_other() {
        let c = Catalog::embedded();
        let g = Generator::new(c, GeneratorConfig { objects: ObjectSet::All, ..Default::default() });
        let ids: Vec<ObjectId> = g.objects()[..3].to_vec();
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let scene = g.place_objects(&mut rng, &ids).expect("three objects fit on the table");
            assert_eq!(scene.objects.iter().map(|o| o.id).collect::<Vec<_>>(), ids);
            for (i, a) in scene.objects.iter().enumerate() {
                assert!(scene.objects[i + 1..].iter().all(|b| apart(c, a, b, GAP)), "seed {seed}: objects overlap");
            }
            let again = g.place_objects(&mut ChaCha8Rng::seed_from_u64(seed), &ids).unwrap();
            assert_eq!(serde_json::to_string(&scene).unwrap(), serde_json::to_string(&again).unwrap(), "seeded");
        }
    }
}
