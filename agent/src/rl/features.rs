//! What the agent sees of one view, as a fixed-size vector: either the detector's output as a
//! set encoding (`detections`: labels, boxes, scores, the information the LLM agent gets) or the
//! frozen trained detector's dense class evidence for the rendered view (`pixels`: score maps
//! max-pooled to 4x4, before any threshold), plus the pose change.
//!
//! Training precomputes the encoding of every (scene, pose) pair (only 12 poses), observed
//! through the same `SimRobot` that evaluation uses, so training and evaluation see the same.

use rand::seq::SliceRandom;
use rand::Rng;
use rayon::prelude::*;
use roep_sim::generator::{Generator, Level, SceneType};
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex, N_POSES};
use roep_sim::Catalog;
use roep_vision::Detection;
use std::sync::Arc;

use crate::perception::Perception;
use crate::policy::Answer;
use crate::robot::{Observation, Robot, RobotError};
use crate::sim_robot::SimRobot;

/// Detections kept per view (the generated levels put at most two objects on the table).
pub const MAX_DETECTIONS: usize = 4;
/// Per-detection scalars after the class one-hot: x0, y0, x1, y1 (in [0,1]) and score.
pub const BOX_FEATURES: usize = 5;
/// With `sizes`, per-detection scalars after the box: its width, height and distance in
/// metres as the camera's geometry measures them ([`roep_sim::world::Camera::measure`]), scaled
/// to about [0, 1].
pub const SIZE_FEATURES: usize = 3;
/// Metres that a size feature of 1 stands for.
const SIZE_SCALE: f32 = 0.3;
/// Metres that a distance feature of 1 stands for.
const DISTANCE_SCALE: f32 = 1.5;
/// Pose-change features: [first view, last move left, last move right, moves made / 6].
pub const MOVE_FEATURES: usize = 4;

/// Per-cell scalars after the class evidence: the cell centre's x and y in [0,1].
pub const CELL_FEATURES: usize = 2;

fn default_slots() -> usize {
    MAX_DETECTIONS
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// The layout of one view's encoding: `slots` rows of `per_slot` floats, each with a mask bit.
/// In a checkpoint's config it reads `{"classes": 27}`, `{"classes": 27, "sizes": true}` or
/// `{"channels": 27, "grid": 4}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum Encoding {
    /// Up to `slots` detections (the highest-scoring), each a class one-hot over the catalog's
    /// `classes` objects, its box and its score.
    Detections {
        /// Catalog objects: the width of the class one-hot.
        classes: usize,
        /// Detections read per view; [`MAX_DETECTIONS`] when a config does not say (every
        /// checkpoint before cluttered tables). The set encoder's weights do not depend on it.
        #[serde(default = "default_slots")]
        slots: usize,
        /// Whether each detection also carries its measured size ([`SIZE_FEATURES`]), and the
        /// model reads of its class only whether it is the object asked about: what transfers
        /// to objects and pairs the agent never trained on, where a one-hot class says nothing.
        /// Checkpoints that do not say: false.
        #[serde(default, skip_serializing_if = "is_false")]
        sizes: bool,
    },
    /// The detector's `features` output, `channels` maps of `grid` x `grid` cells (its per-class
    /// score maps max-pooled: no thresholds, boxes or peak suppression), as one row per cell:
    /// the cell's `channels` values and its centre. The same set encoder reads these rows as
    /// reads detections, so what it learns of a class in one cell holds in every other.
    Pixels {
        /// Score maps, one per class.
        channels: usize,
        /// Cells per side of the pooled maps.
        grid: usize,
    },
}

impl Encoding {
    /// The `detections` encoding over `catalog`'s objects.
    pub fn detections(catalog: &Catalog) -> Self {
        Encoding::Detections { classes: catalog.len(), slots: MAX_DETECTIONS, sizes: false }
    }
    /// The `detections` encoding reading up to `slots` detections per view.
    pub fn detections_with_slots(catalog: &Catalog, slots: usize) -> Self {
        Encoding::Detections { classes: catalog.len(), slots, sizes: false }
    }
    /// The same encoding with each detection's measured size added (`detections` only; a
    /// `pixels` encoding is returned as it is).
    pub fn with_sizes(self) -> Self {
        match self {
            Encoding::Detections { classes, slots, .. } => Encoding::Detections { classes, slots, sizes: true },
            pixels => pixels,
        }
    }
    /// Whether detections carry their measured sizes.
    pub fn has_sizes(&self) -> bool {
        matches!(self, Encoding::Detections { sizes: true, .. })
    }
    /// The `pixels` encoding of a detector whose `features` output is `[channels, h, w]`;
    /// `None` unless the grid is square and not empty.
    pub fn pixels([channels, h, w]: [usize; 3]) -> Option<Self> {
        (h == w && h > 0 && channels > 0).then_some(Encoding::Pixels { channels, grid: h })
    }
    /// Rows per view.
    pub fn slots(&self) -> usize {
        match *self {
            Encoding::Detections { slots, .. } => slots,
            Encoding::Pixels { grid, .. } => grid * grid,
        }
    }
    /// Floats per row.
    pub fn per_slot(&self) -> usize {
        match *self {
            Encoding::Detections { classes, sizes, .. } => classes + BOX_FEATURES + if sizes { SIZE_FEATURES } else { 0 },
            Encoding::Pixels { channels, .. } => channels + CELL_FEATURES,
        }
    }
    /// Floats per row as the model's row encoder reads them: the row itself, except that
    /// `sizes` rows arrive with their class one-hot folded into one "is the target" bit
    /// ([`crate::rl::model::RlModel::visual`]).
    pub fn row_input(&self) -> usize {
        match *self {
            Encoding::Detections { sizes: true, .. } => 1 + BOX_FEATURES + SIZE_FEATURES,
            _ => self.per_slot(),
        }
    }
    /// Floats per view.
    pub fn per_view(&self) -> usize {
        self.slots() * self.per_slot()
    }

    /// Writes one observation into `feats` (`per_view` floats) and `mask` (`slots`).
    pub fn encode(&self, catalog: &Catalog, obs: &Observation, feats: &mut [f32], mask: &mut [f32]) -> Result<(), RobotError> {
        match *self {
            Encoding::Detections { .. } => {
                self.encode_detections(catalog, &obs.detections, feats, mask);
                Ok(())
            }
            Encoding::Pixels { channels, grid } => {
                let f = obs.features.as_deref().ok_or_else(|| {
                    RobotError::Perception(
                        "this view carries no detector features: a `pixels` policy needs trained perception on rendered views (--detector roep or a model directory)".into(),
                    )
                })?;
                let cells = grid * grid;
                if f.len() != channels * cells {
                    return Err(RobotError::Perception(format!(
                        "the detector gave {} features per view; this policy was trained on {channels} maps of {grid}x{grid} (another detector model?)",
                        f.len()
                    )));
                }
                // `f` is channel-major ([channels][row][col]); each row of `feats` is one cell.
                let per = self.per_slot();
                for cell in 0..cells {
                    let row = &mut feats[cell * per..(cell + 1) * per];
                    for (c, v) in row[..channels].iter_mut().enumerate() {
                        *v = f[c * cells + cell];
                    }
                    row[channels] = ((cell % grid) as f32 + 0.5) / grid as f32;
                    row[channels + 1] = ((cell / grid) as f32 + 0.5) / grid as f32;
                }
                mask.fill(1.0);
                Ok(())
            }
        }
    }

    /// The `detections` encoding of one view, highest scores first; labels the catalog does not
    /// know are dropped. (A `pixels` encoding has no use for detections and leaves zeros.)
    pub fn encode_detections(&self, catalog: &Catalog, detections: &[Detection], feats: &mut [f32], mask: &mut [f32]) {
        feats.fill(0.0);
        mask.fill(0.0);
        let Encoding::Detections { classes, slots, sizes } = *self else { return };
        let model = CameraModel::default();
        let (w, h) = (model.width as f32, model.height as f32);
        // Every nominal pose sees the table from the same height and tilt, so one camera
        // measures boxes from any of them.
        let camera = Camera::of_pose(PoseIndex::START, model);
        let mut known: Vec<(usize, &Detection)> =
            detections.iter().filter_map(|d| catalog.by_name(&d.label).map(|o| (o.id.index(), d))).collect();
        known.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
        let per = self.per_slot();
        for (slot, (class, d)) in known.into_iter().take(slots).enumerate() {
            let f = &mut feats[slot * per..(slot + 1) * per];
            if class < classes {
                f[class] = 1.0;
            }
            let b = &mut f[classes..];
            if let Some(bb) = d.bbox {
                b[0] = (bb.x0 / w).clamp(0.0, 1.0);
                b[1] = (bb.y0 / h).clamp(0.0, 1.0);
                b[2] = (bb.x1 / w).clamp(0.0, 1.0);
                b[3] = (bb.y1 / h).clamp(0.0, 1.0);
                if let Some(m) = sizes.then(|| camera.measure([bb.x0, bb.y0, bb.x1, bb.y1])).flatten() {
                    // Catalog objects are up to about 0.35 m across and the table's far edge is
                    // 1.5 m away: these scales keep the inputs near [0, 1].
                    b[5] = (m.width / SIZE_SCALE).min(2.0);
                    b[6] = (m.height / SIZE_SCALE).min(2.0);
                    b[7] = (m.distance / DISTANCE_SCALE).min(2.0);
                }
            }
            b[4] = d.score;
            mask[slot] = 1.0;
        }
    }
}

/// Pose-change features of step `t` after `last` (the move that led here, `None` at t = 0).
pub fn move_features(t: usize, last: Option<Direction>, out: &mut [f32]) {
    out.fill(0.0);
    match last {
        None => out[0] = 1.0,
        Some(Direction::Left) => out[1] = 1.0,
        Some(Direction::Right) => out[2] = 1.0,
    }
    out[3] = t as f32 / roep_sim::world::MAX_MOVES as f32;
}

/// The move between two consecutive observations, read off their poses.
pub fn move_between(prev: &Observation, next: &Observation) -> Option<Direction> {
    if next.pose == prev.pose.after(Direction::Left) {
        Some(Direction::Left)
    } else if next.pose == prev.pose.after(Direction::Right) {
        Some(Direction::Right)
    } else {
        None
    }
}

/// One training scene with every pose's view encoded, and its question.
#[derive(Debug, Clone)]
pub struct CachedScene {
    /// Catalog index of the object asked about.
    pub query: u32,
    /// The true answer: whether that object is on the table, or on a counting level how many of
    /// it are.
    pub truth: Answer,
    /// What kind of scene the generator drew.
    pub scene_type: SceneType,
    /// Catalog indices of the objects on the table.
    pub objects: Vec<u32>,
    /// `N_POSES * per_view` floats, pose-major. Shared: the views depend on the scene alone, so
    /// a scene asked another question (`requeried`) keeps them without a copy.
    pub feats: Arc<[f32]>,
    /// `N_POSES * slots`.
    pub mask: Arc<[f32]>,
}

impl CachedScene {
    /// The same scene and views with a new question, drawn as the generator draws one for a
    /// scene like it: yes or no with probability 1/2 each; a yes asks about one of the objects on
    /// the table, a no about one of `ids` (the object set) that is not. A pool of rendered scenes
    /// then stands for about 27 times as many episodes at no rendering cost. A counting scene
    /// keeps its question: its goal class was drawn to be hidden and evenly counted, which
    /// another class on the table would not be.
    pub fn requeried(&self, ids: &[u32], rng: &mut impl Rng) -> CachedScene {
        if matches!(self.truth, Answer::Count(_)) {
            return self.clone();
        }
        let truth = rng.gen_bool(0.5);
        let absent: Vec<u32>;
        let from = if truth {
            &self.objects
        } else {
            absent = ids.iter().copied().filter(|i| !self.objects.contains(i)).collect();
            &absent
        };
        match from.choose(rng) {
            Some(&query) => CachedScene { query, truth: Answer::Exists(truth), ..self.clone() },
            // No object on the table, or every object on it: keep the generator's question.
            None => self.clone(),
        }
    }
}

/// A pool of cached scenes of one level.
#[derive(Debug, Clone)]
pub struct ScenePool {
    /// The level the scenes were drawn from.
    pub level: Level,
    /// The scenes, in index order.
    pub scenes: Vec<CachedScene>,
}

impl ScenePool {
    /// Samples `0..n` of `level` under `seed`, each observed from all 12 poses through
    /// `perception`, on all cores.
    pub fn generate<'c>(
        generator: &Generator<'c>,
        enc: Encoding,
        level: Level,
        seed: u64,
        n: usize,
        perception: &Perception<'c>,
    ) -> Result<Self, RobotError> {
        Ok(ScenePool { level, scenes: Self::scenes(generator, enc, level, seed, 0..n, perception)? })
    }

    /// Scenes `range` of `level` under `seed` (the same scene for an index whatever the range,
    /// so a pool can be made in parts).
    pub fn scenes<'c>(
        generator: &Generator<'c>,
        enc: Encoding,
        level: Level,
        seed: u64,
        range: std::ops::Range<usize>,
        perception: &Perception<'c>,
    ) -> Result<Vec<CachedScene>, RobotError> {
        let catalog = generator.catalog();
        let (pv, k) = (enc.per_view(), enc.slots());
        range
            .into_par_iter()
            .map(|index| {
                let sample = generator.sample(seed, level, index as u64);
                let objects = sample.scene.objects.iter().map(|o| o.id.index() as u32).collect();
                let mut robot = SimRobot::new(catalog, sample.scene, perception)?;
                let mut feats = vec![0.0; N_POSES as usize * pv];
                let mut mask = vec![0.0; N_POSES as usize * k];
                for p in 0..N_POSES as usize {
                    // Pose p is p steps to the right of the start.
                    let obs = robot.observe()?;
                    debug_assert_eq!(robot.pose().index(), p);
                    enc.encode(catalog, &obs, &mut feats[p * pv..(p + 1) * pv], &mut mask[p * k..(p + 1) * k])?;
                    robot.execute(Direction::Right)?;
                }
                Ok(CachedScene {
                    query: sample.query.index() as u32,
                    truth: match sample.count {
                        // The counting levels put at most a handful on a table.
                        Some(n) => Answer::Count(n.min(u8::MAX as usize) as u8),
                        None => Answer::Exists(sample.truth),
                    },
                    scene_type: sample.scene_type,
                    objects,
                    feats: feats.into(),
                    mask: mask.into(),
                })
            })
            .collect()
    }

    /// Scenes in the pool.
    pub fn len(&self) -> usize {
        self.scenes.len()
    }
    /// Whether the pool holds no scene.
    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use roep_vision::BBox;

    /// Checkpoints written before cluttered tables say only `classes`: they read four slots.
    /// A six-slot encoding round-trips and encodes six of six detections, where four slots
    /// keep the four highest scores.
    #[test]
    fn detection_slots_default_to_four_and_six_encode_six() {
        let old: Encoding = serde_json::from_str(r#"{"classes": 27}"#).unwrap();
        assert_eq!(old, Encoding::Detections { classes: 27, slots: 4, sizes: false });
        let pixels: Encoding = serde_json::from_str(r#"{"channels": 27, "grid": 4}"#).unwrap();
        assert_eq!(pixels, Encoding::Pixels { channels: 27, grid: 4 });
        let c = Catalog::embedded();
        let six = Encoding::detections_with_slots(c, 6);
        assert_eq!(serde_json::from_str::<Encoding>(&serde_json::to_string(&six).unwrap()).unwrap(), six);
        let dets: Vec<Detection> = c.objects()[..6]
            .iter()
            .enumerate()
            .map(|(i, o)| Detection {
                label: o.name.clone(),
                score: 0.9 - 0.1 * i as f32,
                bbox: Some(BBox { x0: 10.0, y0: 10.0, x1: 20.0, y1: 20.0 }),
            })
            .collect();
        for (enc, want) in [(six, 6.0), (Encoding::detections(c), 4.0)] {
            let (mut f, mut m) = (vec![0.0; enc.per_view()], vec![0.0; enc.slots()]);
            enc.encode_detections(c, &dets, &mut f, &mut m);
            assert_eq!(m.iter().sum::<f32>(), want);
        }
        // A checkpoint config from outside cannot ask for no rows or an unbounded number.
        for bad in [0, 65] {
            let e = crate::rl::model::ModelConfig::thesis(Encoding::Detections { classes: 27, slots: bad, sizes: false }, 10)
                .check()
                .unwrap_err();
            assert!(e.contains("slots"), "{e}");
        }
    }

    /// `n` scenes of `level` under `seed`, observed through ray-cast ground truth.
    fn ray_cast_pool(generator: &Generator, level: Level, seed: u64, n: usize) -> ScenePool {
        let enc = Encoding::detections(generator.catalog());
        ScenePool::generate(generator, enc, level, seed, n, &Perception::ray_cast_default(generator.catalog(), Default::default())).unwrap()
    }

    #[test]
    fn encoding_puts_the_class_box_and_score_in_place() {
        let catalog = Catalog::embedded();
        let enc = Encoding::detections(catalog);
        let mug = catalog.by_name("mug").expect("mug is in the catalog");
        let dets = vec![
            Detection { label: "not_an_object".into(), score: 1.0, bbox: None },
            Detection { label: "mug".into(), score: 0.5, bbox: Some(BBox { x0: 64.0, y0: 0.0, x1: 128.0, y1: 256.0 }) },
        ];
        let mut f = vec![9.0; enc.per_view()];
        let mut m = vec![9.0; MAX_DETECTIONS];
        enc.encode_detections(catalog, &dets, &mut f, &mut m);
        let classes = catalog.len();
        assert_eq!(m, vec![1.0, 0.0, 0.0, 0.0]);
        assert_eq!(f[mug.id.index()], 1.0);
        assert_eq!(f[..classes].iter().sum::<f32>(), 1.0);
        assert_eq!(&f[classes..enc.per_slot()], &[0.25, 0.0, 0.5, 1.0, 0.5]);
        assert!(f[enc.per_slot()..].iter().all(|&x| x == 0.0));
    }

    /// `sizes` adds the box's measured width, height and distance after the score; a box the
    /// camera cannot measure (above the horizon) or a detection without a box leaves zeros.
    /// The plain encoding of the same detections is the sizes encoding's first columns.
    #[test]
    fn sizes_follow_the_box_and_agree_with_the_camera() {
        let catalog = Catalog::embedded();
        let enc = Encoding::detections(catalog).with_sizes();
        assert!(enc.has_sizes() && !Encoding::detections(catalog).has_sizes());
        let cfg = serde_json::to_string(&enc).unwrap();
        assert!(cfg.contains(r#""sizes":true"#), "{cfg}");
        assert_eq!(serde_json::from_str::<Encoding>(&cfg).unwrap(), enc);
        assert!(!serde_json::to_string(&Encoding::detections(catalog)).unwrap().contains("sizes"), "old configs stay as they were");
        let bbox = BBox { x0: 100.0, y0: 120.0, x1: 140.0, y1: 180.0 };
        let dets = vec![
            Detection { label: "mug".into(), score: 0.9, bbox: Some(bbox) },
            Detection { label: "coin".into(), score: 0.8, bbox: None },
            Detection { label: "apple".into(), score: 0.7, bbox: Some(BBox { x0: 10.0, y0: 0.0, x1: 20.0, y1: 2.0 }) },
        ];
        let (mut f, mut m) = (vec![9.0; enc.per_view()], vec![9.0; enc.slots()]);
        enc.encode_detections(catalog, &dets, &mut f, &mut m);
        assert_eq!(m, vec![1.0, 1.0, 1.0, 0.0]);
        let (classes, per) = (catalog.len(), enc.per_slot());
        assert_eq!(per, classes + BOX_FEATURES + SIZE_FEATURES);
        let want = Camera::of_pose(PoseIndex::START, CameraModel::default()).measure([100.0, 120.0, 140.0, 180.0]).unwrap();
        let sizes = &f[classes + BOX_FEATURES..per];
        assert_eq!(sizes, &[want.width / SIZE_SCALE, want.height / SIZE_SCALE, want.distance / DISTANCE_SCALE]);
        assert!(want.height > 0.05 && want.distance > 0.5, "a plausible object: {want:?}");
        assert!(f[per + classes + BOX_FEATURES..2 * per].iter().all(|&x| x == 0.0), "no box, no size");
        assert!(f[2 * per + classes + BOX_FEATURES..3 * per].iter().all(|&x| x == 0.0), "above the horizon: no size");
        let plain = Encoding::detections(catalog);
        let (mut g, mut n) = (vec![0.0; plain.per_view()], vec![0.0; plain.slots()]);
        plain.encode_detections(catalog, &dets, &mut g, &mut n);
        for slot in 0..plain.slots() {
            assert_eq!(&g[slot * plain.per_slot()..(slot + 1) * plain.per_slot()], &f[slot * per..slot * per + plain.per_slot()]);
        }
    }

    #[test]
    fn pixels_rows_are_grid_cells_with_their_centres() {
        assert_eq!(Encoding::pixels([2, 2, 3]), None, "a grid must be square");
        let enc = Encoding::pixels([2, 2, 2]).unwrap();
        assert_eq!((enc.slots(), enc.per_slot()), (4, 2 + CELL_FEATURES));
        let catalog = Catalog::embedded();
        // Channel-major, as the detector writes it: channel 0 is 0..4, channel 1 is 10..14.
        let mut obs = Observation {
            pose: roep_sim::world::PoseIndex::START,
            detections: Vec::new(),
            base: None,
            scan: None,
            image_path: None,
            features: Some(vec![0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0, 13.0]),
            frame: None,
        };
        let (mut f, mut m) = (vec![9.0; enc.per_view()], vec![0.0; enc.slots()]);
        enc.encode(catalog, &obs, &mut f, &mut m).unwrap();
        assert_eq!(m, vec![1.0; 4]);
        assert_eq!(&f[..4], &[0.0, 10.0, 0.25, 0.25], "cell (row 0, col 0)");
        assert_eq!(&f[4..8], &[1.0, 11.0, 0.75, 0.25], "cell (row 0, col 1)");
        assert_eq!(&f[12..], &[3.0, 13.0, 0.75, 0.75], "cell (row 1, col 1)");
        obs.features = Some(vec![0.0; 6]);
        let err = enc.encode(catalog, &obs, &mut f, &mut m).unwrap_err().to_string();
        assert!(err.contains("6 features") && err.contains("2 maps of 2x2"), "{err}");
        obs.features = None;
        assert!(enc.encode(catalog, &obs, &mut f, &mut m).unwrap_err().to_string().contains("no detector features"));
    }

    #[test]
    fn a_requeried_scene_asks_about_its_objects_for_yes_and_others_for_no() {
        let catalog = Catalog::embedded();
        let generator = Generator::new(catalog, Default::default());
        let pool = ray_cast_pool(&generator, Level::L4, 3, 6);
        let ids: Vec<u32> = generator.objects().iter().map(|o| o.index() as u32).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (i, s) in pool.scenes.iter().enumerate() {
            let placed: Vec<u32> = generator.sample(3, Level::L4, i as u64).scene.objects.iter().map(|o| o.id.index() as u32).collect();
            assert_eq!(s.objects, placed, "scene {i} records the objects on its table");
            assert_eq!(s.truth, Answer::Exists(s.objects.contains(&s.query)), "the generator's own question agrees with `objects`");
            let (mut yes, mut queries) = (0, std::collections::BTreeSet::new());
            for _ in 0..400 {
                let q = s.requeried(&ids, &mut rng);
                assert_eq!(q.truth, Answer::Exists(q.objects.contains(&q.query)), "truth follows the table");
                assert!(Arc::ptr_eq(&q.feats, &s.feats) && Arc::ptr_eq(&q.mask, &s.mask), "views are shared, not copied");
                assert_eq!((q.scene_type, &q.objects), (s.scene_type, &s.objects));
                yes += (q.truth == Answer::YES) as usize;
                queries.insert(q.query);
            }
            assert!((150..250).contains(&yes), "yes about half the time: {yes}/400");
            assert!(queries.len() > 20, "questions spread over the object set: {}", queries.len());
        }
    }

    /// A counting scene's truth is the generator's count of the class asked about, which is
    /// how many of that class `objects` holds; requerying keeps its question.
    #[test]
    fn a_counting_scene_holds_its_count_and_keeps_its_question() {
        let catalog = Catalog::embedded();
        let generator = Generator::new(catalog, Default::default());
        let pool = ScenePool::generate(
            &generator,
            Encoding::detections_with_slots(catalog, 6),
            Level::C2,
            2,
            8,
            &Perception::ray_cast_default(catalog, Default::default()),
        )
        .unwrap();
        let ids: Vec<u32> = generator.objects().iter().map(|o| o.index() as u32).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for (i, s) in pool.scenes.iter().enumerate() {
            let n = generator.sample(2, Level::C2, i as u64).count.expect("a counting sample has a count");
            assert_eq!(s.truth, Answer::Count(n as u8));
            assert_eq!(s.objects.iter().filter(|&&o| o == s.query).count(), n);
            let q = s.requeried(&ids, &mut rng);
            assert_eq!((q.query, q.truth), (s.query, s.truth));
        }
    }

    #[test]
    fn pool_views_match_the_robot_at_each_pose() {
        let catalog = Catalog::embedded();
        let generator = Generator::new(catalog, Default::default());
        let enc = Encoding::detections(catalog);
        let pool = ray_cast_pool(&generator, Level::L3, 7, 4);
        assert_eq!(pool.len(), 4);
        let s = generator.sample(7, Level::L3, 2);
        let mut robot = SimRobot::ray_cast_default(catalog, s.scene);
        robot.execute(Direction::Left).unwrap();
        let obs = robot.observe().unwrap();
        let (mut f, mut m) = (vec![0.0; enc.per_view()], vec![0.0; MAX_DETECTIONS]);
        enc.encode(catalog, &obs, &mut f, &mut m).unwrap();
        let p = obs.pose.index();
        assert_eq!(p, 11);
        assert_eq!(&pool.scenes[2].feats[p * enc.per_view()..(p + 1) * enc.per_view()], &f[..]);
        assert_eq!(&pool.scenes[2].mask[p * MAX_DETECTIONS..(p + 1) * MAX_DETECTIONS], &m[..]);
    }
}
