//! Training: REINFORCE with the learned baseline (eq. 5.4-5.6) or PPO (chapter 6), on batched
//! episodes over cached scene pools, with the thesis's L1 -> L2 -> L3 -> L4 curriculum.

use candle_core::{Device, Result, Tensor, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_sim::generator::{mix, Generator, Level, SceneType};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use super::features::{CachedScene, Encoding, ScenePool};
use super::model::{Head, RlModel, N_ACTIONS};
use super::reward::{Posterior, RewardKind};
use super::rollout::{rollout, stacked, Act, Rollout};
use super::RlError;
use crate::perception::Perception;
use crate::policy::Answer;

/// The policy-gradient algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// REINFORCE with the learned baseline (eq. 5.4-5.6), one update per batch.
    Reinforce,
    /// PPO's clipped surrogate (chapter 6), several minibatch epochs per batch.
    Ppo,
}

impl FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "reinforce" => Ok(Algo::Reinforce),
            "ppo" => Ok(Algo::Ppo),
            _ => Err(format!("unknown algorithm `{s}`: expected reinforce or ppo")),
        }
    }
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Algo::Reinforce => "reinforce",
            Algo::Ppo => "ppo",
        })
    }
}

/// Which levels training episodes come from, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Curriculum {
    /// L1, L2, L3, L4 in the thesis's proportions 900k : 900k : 400k : 400k.
    Thesis,
    /// L4 only.
    None,
    /// The thesis's four stages, then L5-clutter and L6-overall, in proportions
    /// 9 : 9 : 4 : 4 : 4 : 4 (roep's levels beyond the thesis).
    Clutter,
    /// "How many X are on the table?": C1-count then C2-count, 1 : 1, for a model with a count
    /// head (chapter 6's counting task, adapted).
    Count,
}

impl Curriculum {
    /// The level of the validation scenes: L4 for the existence curricula, C2-count for
    /// counting.
    pub fn validation_level(self) -> Level {
        match self {
            Curriculum::Count => Level::C2,
            _ => Level::L4,
        }
    }

    /// The levels `roep train`'s final evaluation covers.
    pub fn evaluation_levels(self) -> &'static [Level] {
        match self {
            Curriculum::Thesis | Curriculum::None => &Level::ALL,
            Curriculum::Clutter => &Level::EVERY,
            Curriculum::Count => &Level::COUNTING,
        }
    }

    /// The prediction head the curriculum's questions need: yes/no, or counts up to the most
    /// any of its levels puts on a table.
    pub fn head(self) -> Head {
        match self {
            Curriculum::Count => Head::Count(Level::COUNTING.iter().filter_map(|l| l.max_count()).max().unwrap_or(1) as u8),
            _ => Head::YesNo,
        }
    }
}

impl FromStr for Curriculum {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "thesis" => Ok(Curriculum::Thesis),
            "none" => Ok(Curriculum::None),
            "clutter" => Ok(Curriculum::Clutter),
            "count" => Ok(Curriculum::Count),
            _ => Err(format!("unknown curriculum `{s}`: expected thesis, none, clutter or count")),
        }
    }
}

impl fmt::Display for Curriculum {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Curriculum::Thesis => "thesis",
            Curriculum::None => "none",
            Curriculum::Clutter => "clutter",
            Curriculum::Count => "count",
        })
    }
}

/// PPO settings (clipped surrogate; the advantage is R - b_t since the reward comes at the end).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Passes over each sampled batch.
    pub epochs: usize,
    /// Minibatches per pass.
    pub minibatches: usize,
    /// The ratio's clip range: `1 ± clip`.
    pub clip: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig { epochs: 4, minibatches: 4, clip: 0.2 }
    }
}

/// Everything a training run depends on; with the seeds it reproduces the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// REINFORCE or PPO.
    pub algo: Algo,
    /// The terminal reward.
    pub reward: RewardKind,
    /// The stages' levels and sizes.
    pub curriculum: Curriculum,
    /// Training episodes over all stages.
    pub episodes: usize,
    /// Initialisation and action sampling.
    pub seed: u64,
    /// Training and validation scenes (kept apart from `seed` so runs can share data).
    pub data_seed: u64,
    /// Episodes per update.
    pub batch: usize,
    /// Adam's learning rate (thesis: 1e-4).
    pub lr: f64,
    /// Weight of L_a (thesis: 1e-2; `alpha_last` in the last curriculum stage, thesis 1e-4).
    pub alpha: f64,
    /// Weight of L_a in the last thesis-curriculum stage (thesis: 1e-4).
    pub alpha_last: f64,
    /// Weight of L_b (thesis: 1).
    pub beta: f64,
    /// Entropy bonus weight (0: the thesis has none).
    pub entropy: f64,
    /// The bonus in the last curriculum stage, if not `entropy`: a policy can keep exploring
    /// through the stage where it learns to look and settle in the last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_last: Option<f64>,
    /// At most this many cached scenes per level; episodes draw from the pool with replacement.
    pub pool: usize,
    /// Validation episodes (L4 scenes from the training distribution) per evaluation.
    pub val_episodes: usize,
    /// Episodes between evaluations.
    pub eval_every: usize,
    /// PPO's settings (unused by REINFORCE).
    pub ppo: PpoConfig,
    /// Held-out pairs (21 or 42) and their seed; training never sees them.
    pub holdout: Option<(usize, u64)>,
    /// Classes held out entirely (by name, as given); training never sees them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub holdout_classes: Vec<String>,
    /// Episodes of each curriculum stage (four for `thesis`, six for `clutter`, two for `count`), overriding
    /// the proportional split of `episodes`; `roep train` refuses a count of the wrong length.
    #[serde(default)]
    pub stage_episodes: Option<Vec<usize>>,
    /// Every training episode asks its cached scene a fresh question (`CachedScene::requeried`);
    /// validation and evaluation keep the generator's questions.
    #[serde(default)]
    pub requery: bool,
    /// Cache one L4 pool of `pool` scenes and let each stage draw the scenes of its level's type
    /// from it, instead of caching a pool per stage (one rendering pass instead of four).
    #[serde(default)]
    pub one_pool: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: Algo::Reinforce,
            reward: RewardKind::Ch5,
            curriculum: Curriculum::Thesis,
            episodes: 200_000,
            seed: 0,
            data_seed: 0,
            batch: 128,
            lr: 1e-3,
            alpha: 1e-2,
            alpha_last: 1e-4,
            beta: 1.0,
            entropy: 0.0,
            entropy_last: None,
            pool: 20_000,
            val_episodes: 1500,
            eval_every: 10_000,
            ppo: PpoConfig::default(),
            holdout: None,
            holdout_classes: Vec::new(),
            stage_episodes: None,
            requery: false,
            one_pool: false,
        }
    }
}

/// One curriculum stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stage {
    /// The level its scenes are drawn from.
    pub level: Level,
    /// Training episodes in the stage.
    pub episodes: usize,
    /// Weight of L_a in the stage.
    pub alpha: f64,
    /// Entropy bonus weight in the stage.
    pub entropy: f64,
}

impl TrainConfig {
    /// The curriculum's stages in order; their episodes sum to `episodes` unless
    /// `stage_episodes` overrides the split.
    pub fn stages(&self) -> Vec<Stage> {
        match self.curriculum {
            Curriculum::None => vec![Stage { level: Level::L4, episodes: self.episodes, alpha: self.alpha, entropy: self.entropy }],
            // 900k : 900k : 400k : 400k, scaled to `episodes`.
            Curriculum::Thesis => self.staged(&Level::ALL, &[9, 9, 4, 4]),
            Curriculum::Clutter => self.staged(&Level::EVERY, &[9, 9, 4, 4, 4, 4]),
            Curriculum::Count => self.staged(&Level::COUNTING, &[1, 1]),
        }
    }

    /// One stage per level: `stage_episodes` when given, else `episodes` split in proportion
    /// to `parts`, the last stage taking what rounding leaves; L_a's weight is `alpha_last` in
    /// the last stage, and the entropy bonus `entropy_last` if given.
    fn staged(&self, levels: &[Level], parts: &[usize]) -> Vec<Stage> {
        let last = levels.len() - 1;
        let stage = |i: usize, level: Level, episodes: usize| {
            if i == last {
                Stage { level, episodes, alpha: self.alpha_last, entropy: self.entropy_last.unwrap_or(self.entropy) }
            } else {
                Stage { level, episodes, alpha: self.alpha, entropy: self.entropy }
            }
        };
        if let Some(n) = &self.stage_episodes {
            return levels.iter().zip(n).enumerate().map(|(i, (&level, &episodes))| stage(i, level, episodes)).collect();
        }
        let total: usize = parts.iter().sum();
        let mut left = self.episodes;
        levels
            .iter()
            .zip(parts)
            .enumerate()
            .map(|(i, (&level, &part))| {
                let n = if i == last { left } else { self.episodes * part / total };
                left -= n;
                stage(i, level, n)
            })
            .collect()
    }
}

/// One row of the training log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MetricRow {
    /// Training episodes done so far.
    pub episodes: usize,
    /// The current stage's level name.
    pub stage: String,
    /// Seconds spent in updates so far (pool generation excluded).
    pub seconds: f64,
    /// Mean terminal reward of the training episodes since the previous row.
    pub reward: f64,
    /// Share of those episodes the prediction head's argmax answered correctly (counting: the
    /// exact count).
    pub train_accuracy: f64,
    /// Mean moves of those episodes.
    pub train_moves: f64,
    /// L_p (eq. 5.5), mean over the updates since the previous row.
    pub loss_p: f64,
    /// L_a (eq. 5.4; PPO: the clipped surrogate), mean over those updates.
    pub loss_a: f64,
    /// L_b (eq. 5.6), mean over those updates.
    pub loss_b: f64,
    /// Accuracy of the greedy policy on the validation scenes (L4 mix; C2-count when counting).
    pub val_accuracy: f64,
    /// Mean moves of the greedy policy on the validation scenes.
    pub val_moves: f64,
    /// Validation accuracy on one-object scenes.
    pub val_accuracy_one: f64,
    /// Validation accuracy on two-object scenes, both visible from the start.
    pub val_accuracy_two_visible: f64,
    /// Validation accuracy on two-object scenes, the smaller occluded from the start.
    pub val_accuracy_two_occluded: f64,
    /// Validation mean moves on one-object scenes.
    pub val_moves_one: f64,
    /// Validation mean moves on two-object scenes, both visible from the start.
    pub val_moves_two_visible: f64,
    /// Validation mean moves on two-object scenes, the smaller occluded from the start.
    pub val_moves_two_occluded: f64,
    /// Validation mean absolute count error (counting; 0 on yes/no scenes). Logs written
    /// before counting have no such column.
    #[serde(default)]
    pub val_count_mae: f64,
}

impl MetricRow {
    /// The header line of `metrics.csv`, the columns in [`MetricRow::csv`]'s order.
    pub const CSV_HEADER: &'static str = "episodes,stage,seconds,reward,train_accuracy,train_moves,loss_p,loss_a,loss_b,val_accuracy,val_moves,val_accuracy_one,val_accuracy_two_visible,val_accuracy_two_occluded,val_moves_one,val_moves_two_visible,val_moves_two_occluded,val_count_mae";

    /// The row as a `metrics.csv` line (no newline).
    pub fn csv(&self) -> String {
        format!(
            "{},{},{:.2},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
            self.episodes,
            self.stage,
            self.seconds,
            self.reward,
            self.train_accuracy,
            self.train_moves,
            self.loss_p,
            self.loss_a,
            self.loss_b,
            self.val_accuracy,
            self.val_moves,
            self.val_accuracy_one,
            self.val_accuracy_two_visible,
            self.val_accuracy_two_occluded,
            self.val_moves_one,
            self.val_moves_two_visible,
            self.val_moves_two_occluded,
            self.val_count_mae
        )
    }
}

/// What the trainer reports while it runs.
pub enum Progress<'a> {
    /// A scene pool is being generated: `done` of `scenes` so far.
    Generating {
        /// The pool's level.
        level: Level,
        /// Scenes the pool will hold.
        scenes: usize,
        /// Scenes cached so far.
        done: usize,
    },
    /// `done` of `total` training episodes.
    Episodes {
        /// Training episodes done.
        done: usize,
        /// Training episodes in the run.
        total: usize,
    },
    /// A new row of the training log, validation included.
    Row(&'a MetricRow),
}

/// A finished run.
pub struct TrainOutcome {
    /// The trained model.
    pub model: RlModel,
    /// The training log, one row per evaluation and one at the end.
    pub rows: Vec<MetricRow>,
    /// Seconds spent in updates (rollouts + gradient steps), pool generation excluded.
    pub train_seconds: f64,
    /// Seconds spent caching scene pools (validation pool included).
    pub pool_seconds: f64,
}

impl TrainOutcome {
    /// Training throughput: `episodes` over the update seconds.
    pub fn episodes_per_second(&self, episodes: usize) -> f64 {
        episodes as f64 / self.train_seconds.max(1e-9)
    }
}

/// Greedy validation result.
#[derive(Debug, Clone, Copy, Default)]
pub struct Validation {
    /// Share of episodes answered correctly.
    pub accuracy: f64,
    /// Mean moves per episode.
    pub moves: f64,
    /// per scene type (one, two visible, two occluded, clutter, counting): accuracy, moves;
    /// (0, 0) for a type the pool does not hold
    pub by_type: [(f64, f64); 5],
    /// Mean absolute error of the counts (0 for yes/no scenes).
    pub count_mae: f64,
}

fn type_index(t: SceneType) -> usize {
    match t {
        SceneType::One => 0,
        SceneType::TwoVisible => 1,
        SceneType::TwoOccluded => 2,
        SceneType::Clutter => 3,
        SceneType::Count => 4,
    }
}

/// Greedy episodes on every scene of `pool`.
pub fn validate(model: &RlModel, pool: &ScenePool) -> Result<Validation> {
    let (mut correct, mut moves, mut abs_err) = (0usize, 0usize, 0usize);
    let mut by = [(0usize, 0usize, 0usize); 5];
    let head = model.config.head;
    for chunk in pool.scenes.chunks(512) {
        let refs: Vec<&CachedScene> = chunk.iter().collect();
        let r = rollout(model, &refs, Act::Greedy)?;
        for (i, s) in chunk.iter().enumerate() {
            let said = head.argmax(&r.pred[i]);
            let ok = said == s.truth;
            if let (Answer::Count(a), Answer::Count(b)) = (said, s.truth) {
                abs_err += a.abs_diff(b) as usize;
            }
            correct += ok as usize;
            moves += r.stop[i];
            let e = &mut by[type_index(s.scene_type)];
            e.0 += 1;
            e.1 += ok as usize;
            e.2 += r.stop[i];
        }
    }
    let n = pool.len().max(1) as f64;
    let f = |(k, c, m): (usize, usize, usize)| if k == 0 { (0.0, 0.0) } else { (c as f64 / k as f64, m as f64 / k as f64) };
    Ok(Validation { accuracy: correct as f64 / n, moves: moves as f64 / n, by_type: by.map(f), count_mae: abs_err as f64 / n })
}

/// Loss terms of one update, for the log.
#[derive(Debug, Clone, Copy, Default)]
struct Losses {
    p: f64,
    a: f64,
    b: f64,
}

/// Training statistics summed since the last log row.
#[derive(Debug, Clone, Copy, Default)]
struct Window {
    reward: f64,
    correct: f64,
    moves: f64,
    episodes: usize,
    losses: Losses,
    updates: usize,
}

impl Window {
    /// One update over `episodes` episodes with their (reward, correct, moves) sums.
    fn add(&mut self, (reward, correct, moves): (f64, f64, f64), losses: Losses, episodes: usize) {
        self.reward += reward;
        self.correct += correct;
        self.moves += moves;
        self.episodes += episodes;
        self.losses.p += losses.p;
        self.losses.a += losses.a;
        self.losses.b += losses.b;
        self.updates += 1;
    }

    /// The log row after `done` episodes: this window's means and a greedy validation of
    /// `model` on `val`, also handed to `progress`.
    fn row(
        &self,
        model: &RlModel,
        val: &ScenePool,
        done: usize,
        stage: Level,
        seconds: f64,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<MetricRow> {
        let v = validate(model, val)?;
        let (n, u) = (self.episodes.max(1) as f64, self.updates.max(1) as f64);
        let row = MetricRow {
            episodes: done,
            stage: stage.name().to_string(),
            seconds,
            reward: self.reward / n,
            train_accuracy: self.correct / n,
            train_moves: self.moves / n,
            loss_p: self.losses.p / u,
            loss_a: self.losses.a / u,
            loss_b: self.losses.b / u,
            val_accuracy: v.accuracy,
            val_moves: v.moves,
            val_accuracy_one: v.by_type[0].0,
            val_accuracy_two_visible: v.by_type[1].0,
            val_accuracy_two_occluded: v.by_type[2].0,
            val_moves_one: v.by_type[0].1,
            val_moves_two_visible: v.by_type[1].1,
            val_moves_two_occluded: v.by_type[2].1,
            val_count_mae: v.count_mae,
        };
        progress(Progress::Row(&row));
        Ok(row)
    }
}

/// CPU-side masks of a rollout, `[B, T]` (and `[B, T, C]`) row-major.
struct Masks {
    /// 1 where an action was sampled, one-hot over actions: `[B,T,3]`.
    taken: Vec<f32>,
    /// 1 where an action was sampled: `[B,T]`.
    acted: Vec<f32>,
    /// 1 for t <= stop (steps with a baseline estimate): `[B,T]`.
    valid: Vec<f32>,
    /// 1 at (stop, true label): `[B,T,K]` for a head of `K` answers.
    label: Vec<f32>,
    /// `K`.
    answers: usize,
}

/// The masks of rollout `r` whose episodes' true labels are `labels`, for a head of `answers`
/// outputs.
fn masks(r: &Rollout, labels: &[usize], answers: usize) -> Masks {
    let (b, t) = (r.stop.len(), r.steps());
    let mut m = Masks {
        taken: vec![0.0; b * t * N_ACTIONS],
        acted: vec![0.0; b * t],
        valid: vec![0.0; b * t],
        label: vec![0.0; b * t * answers],
        answers,
    };
    for (i, &y) in labels.iter().enumerate().take(b) {
        for (s, &a) in r.actions[i].iter().enumerate() {
            m.taken[(i * t + s) * N_ACTIONS + a] = 1.0;
            m.acted[i * t + s] = 1.0;
        }
        for s in 0..=r.stop[i] {
            m.valid[i * t + s] = 1.0;
        }
        m.label[(i * t + r.stop[i]) * answers + y] = 1.0;
    }
    m
}

fn tensor(v: &[f32], shape: &[usize]) -> Result<Tensor> {
    Tensor::from_slice(v, shape, &Device::Cpu)
}

/// L_p (eq. 5.5) at the stop step, averaged over episodes.
fn loss_p(pred_logp: &Tensor, m: &Masks, b: usize, t: usize) -> Result<Tensor> {
    pred_logp.mul(&tensor(&m.label, &[b, t, m.answers])?)?.sum_all()? * (-1.0 / b as f64)
}

/// L_b = mean over valid steps of (R - b_t)^2.
fn loss_b(base: &Tensor, ret: &[f32], m: &Masks, b: usize, t: usize) -> Result<Tensor> {
    let r: Vec<f32> = (0..b * t).map(|j| ret[j / t]).collect();
    let n: f32 = m.valid.iter().sum();
    let d = (base - tensor(&r, &[b, t])?)?;
    d.sqr()?.mul(&tensor(&m.valid, &[b, t])?)?.sum_all()? / n.max(1.0) as f64
}

/// Mean entropy of the action distribution over acting steps.
fn entropy(action_logp: &Tensor, m: &Masks, b: usize, t: usize) -> Result<Tensor> {
    let h = (action_logp.exp()? * action_logp)?.sum(D::Minus1)?.neg()?;
    let n: f32 = m.acted.iter().sum();
    h.mul(&tensor(&m.acted, &[b, t])?)?.sum_all()? / n.max(1.0) as f64
}

/// The prior `p(y)` of the true label on `level`'s questions, for chapter 6's rewards: 1/2 for
/// yes/no, `1/(N+1)` for a count drawn evenly from 0..=N.
pub fn label_prior(level: Level) -> f32 {
    match level.max_count() {
        Some(n) => 1.0 / (n as f32 + 1.0),
        None => super::reward::P_Y,
    }
}

/// Refuses to train or validate `head` on scenes whose answers it cannot give (a yes/no head on
/// counting scenes, a count head on existence scenes or on counts above its largest).
fn check_head<'s>(head: Head, level: Level, mut scenes: impl Iterator<Item = &'s CachedScene>) -> std::result::Result<(), RlError> {
    match scenes.find(|s| head.label(s.truth).is_none()) {
        Some(s) => Err(RlError::Config(format!(
            "{level} asks for answers like {} but the model's prediction head is {}: {}",
            s.truth,
            match head {
                Head::YesNo => "yes/no".to_string(),
                Head::Count(n) => format!("a count from 0 to {n}"),
            },
            if matches!(head, Head::YesNo) {
                "train counting with --curriculum count"
            } else {
                "a count model trains only with --curriculum count"
            }
        ))),
        None => Ok(()),
    }
}

/// The head's label of every scene's true answer (checked by `check_head` before training).
fn labels(head: Head, batch: &[&CachedScene]) -> Result<Vec<usize>> {
    batch
        .iter()
        .map(|s| head.label(s.truth).ok_or_else(|| candle_core::Error::Msg(format!("a {head:?} head cannot answer {}", s.truth))))
        .collect()
}

/// Trains an [`RlModel`] on scene pools cached from a generator through a perception.
pub struct Trainer<'g, 'c> {
    /// The run's settings.
    pub config: TrainConfig,
    generator: &'g Generator<'c>,
    perception: Perception<'c>,
    encoding: Encoding,
}

/// Scenes cached per progress report.
const POOL_CHUNK: usize = 256;
/// Seed stream of the shared pool of `one_pool` (stage pools use 0x7a1 + stage).
const ONE_POOL_STREAM: u64 = 0x7a0;

impl<'g, 'c> Trainer<'g, 'c> {
    /// `generator` draws the training scenes (with the held-out pairs excluded, if any); every
    /// view is observed through `perception` and written as `encoding`.
    pub fn new(config: TrainConfig, generator: &'g Generator<'c>, perception: Perception<'c>, encoding: Encoding) -> Self {
        Trainer { config, generator, perception, encoding }
    }

    fn pool(&self, level: Level, n: usize, stream: u64, progress: &mut dyn FnMut(Progress)) -> std::result::Result<ScenePool, RlError> {
        let seed = mix(self.config.data_seed, stream);
        let mut scenes = Vec::with_capacity(n);
        progress(Progress::Generating { level, scenes: n, done: 0 });
        while scenes.len() < n {
            let range = scenes.len()..(scenes.len() + POOL_CHUNK).min(n);
            let part = ScenePool::scenes(self.generator, self.encoding, level, seed, range, &self.perception)
                .map_err(|e| RlError::Perception(format!("caching {level} scenes: {e}")))?;
            scenes.extend(part);
            progress(Progress::Generating { level, scenes: n, done: scenes.len() });
        }
        Ok(ScenePool { level, scenes })
    }

    /// The validation scenes: L4 (C2-count when counting) from the training distribution,
    /// disjoint seed stream.
    pub fn validation_pool(&self, progress: &mut dyn FnMut(Progress)) -> std::result::Result<ScenePool, RlError> {
        self.pool(self.config.curriculum.validation_level(), self.config.val_episodes, 0x7a11d, progress)
    }

    /// Trains `model` (fresh or a checkpoint to continue) through every stage.
    pub fn run(&self, model: RlModel, progress: &mut dyn FnMut(Progress)) -> std::result::Result<TrainOutcome, RlError> {
        let cfg = &self.config;
        if model.config.encoding != self.encoding {
            return Err(RlError::Config(format!(
                "the model reads {:?} but the trainer encodes {:?}",
                model.config.encoding, self.encoding
            )));
        }
        let started = Instant::now();
        let val = self.validation_pool(progress)?;
        check_head(model.config.head, val.level, val.scenes.iter())?;
        let mut pool_seconds = started.elapsed().as_secs_f64();
        let mut train_seconds = 0.0;
        let mut opt = AdamW::new(model.vars(), ParamsAdamW { lr: cfg.lr, weight_decay: 0.0, ..Default::default() })?;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(cfg.seed, 0xac7));
        let (mut rows, mut window) = (Vec::new(), Window::default());
        let (mut done, mut next_eval, mut last_level) = (0usize, 0usize, Level::L1);
        let ids: Vec<u32> = self.generator.objects().iter().map(|o| o.index() as u32).collect();
        let shared = if cfg.one_pool {
            let t0 = Instant::now();
            let p = self.pool(Level::L4, cfg.pool, ONE_POOL_STREAM, progress)?;
            pool_seconds += t0.elapsed().as_secs_f64();
            Some(p)
        } else {
            None
        };
        for (si, stage) in cfg.stages().into_iter().enumerate() {
            if stage.episodes == 0 {
                continue;
            }
            last_level = stage.level;
            let own;
            let scenes: Vec<&CachedScene> = match &shared {
                Some(all) => all.scenes.iter().filter(|s| stage.level.scene_type().is_none_or(|t| s.scene_type == t)).collect(),
                None => {
                    let t0 = Instant::now();
                    own = self.pool(stage.level, stage.episodes.min(cfg.pool), 0x7a1 + si as u64, progress)?;
                    pool_seconds += t0.elapsed().as_secs_f64();
                    own.scenes.iter().collect()
                }
            };
            if scenes.is_empty() {
                return Err(RlError::Config(format!("no {} scenes in the shared pool of {}: raise --pool", stage.level, cfg.pool)));
            }
            check_head(model.config.head, stage.level, scenes.iter().copied())?;
            let mut stage_done = 0;
            while stage_done < stage.episodes {
                if done >= next_eval {
                    rows.push(window.row(&model, &val, done, stage.level, train_seconds, progress)?);
                    window = Window::default();
                    next_eval += cfg.eval_every;
                }
                let b = cfg.batch.min(stage.episodes - stage_done);
                let drawn = self.draw(&scenes, b, &ids, &mut rng);
                let batch: Vec<&CachedScene> = drawn.iter().collect();
                let t1 = Instant::now();
                let prior = label_prior(stage.level);
                let (stats, losses) = match cfg.algo {
                    Algo::Reinforce => self.reinforce(&model, &mut opt, &batch, &stage, prior, &mut rng)?,
                    Algo::Ppo => self.ppo(&model, &mut opt, &batch, &stage, prior, &mut rng)?,
                };
                train_seconds += t1.elapsed().as_secs_f64();
                window.add(stats, losses, b);
                stage_done += b;
                done += b;
                progress(Progress::Episodes { done, total: cfg.episodes });
            }
        }
        rows.push(window.row(&model, &val, done, last_level, train_seconds, progress)?);
        Ok(TrainOutcome { model, rows, train_seconds, pool_seconds })
    }

    /// `b` scenes drawn with replacement from `scenes`, each asked about a fresh object when
    /// the config requeries.
    fn draw(&self, scenes: &[&CachedScene], b: usize, ids: &[u32], rng: &mut ChaCha8Rng) -> Vec<CachedScene> {
        (0..b)
            .map(|_| {
                let s = scenes[rng.gen_range(0..scenes.len())];
                if self.config.requery {
                    s.requeried(ids, rng)
                } else {
                    s.clone()
                }
            })
            .collect()
    }

    /// Terminal rewards and (sum reward, correct count, moves) of a rollout whose episodes'
    /// true labels are `labels`, each with prior `prior`.
    fn returns(&self, r: &Rollout, labels: &[usize], prior: f32) -> (Vec<f32>, (f64, f64, f64)) {
        let mut stats = (0.0, 0.0, 0.0);
        let ret = labels
            .iter()
            .enumerate()
            .map(|(i, &y)| {
                let q = Posterior::of(&r.pred[i], y, prior);
                let rew = self.config.reward.reward(q, r.stop[i]);
                stats.0 += rew as f64;
                stats.1 += q.correct as usize as f64;
                stats.2 += r.stop[i] as f64;
                rew
            })
            .collect();
        (ret, stats)
    }

    /// One REINFORCE update: L = L_p + alpha L_a + beta L_b (eq. 5.4-5.6).
    fn reinforce(
        &self,
        model: &RlModel,
        opt: &mut AdamW,
        batch: &[&CachedScene],
        stage: &Stage,
        prior: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<((f64, f64, f64), Losses)> {
        let alpha = stage.alpha;
        let r = rollout(model, batch, Act::Sample(rng))?;
        let (b, t) = (batch.len(), r.steps());
        let head = model.config.head;
        let labels = labels(head, batch)?;
        let (ret, stats) = self.returns(&r, &labels, prior);
        let m = masks(&r, &labels, head.answers());
        let (action_logp, pred_logp, base) = stacked(&r.outs)?;
        let base_v: Vec<Vec<f32>> = base.to_vec2()?;
        // (R_t - b_t), a constant for L_a: R_t is the terminal reward for every t (eq. 5.4).
        let adv: Vec<f32> = (0..b * t).map(|j| m.acted[j] * (ret[j / t] - base_v[j / t][j % t])).collect();
        let logp_taken = action_logp.mul(&tensor(&m.taken, &[b, t, N_ACTIONS])?)?.sum(D::Minus1)?;
        let l_a = (logp_taken.mul(&tensor(&adv, &[b, t])?)?.sum_all()? * (-1.0 / b as f64))?;
        let l_p = loss_p(&pred_logp, &m, b, t)?;
        let l_b = loss_b(&base, &ret, &m, b, t)?;
        let mut total = ((&l_p + (&l_a * alpha)?)? + (&l_b * self.config.beta)?)?;
        if stage.entropy > 0.0 {
            total = (total - (entropy(&action_logp, &m, b, t)? * (alpha * stage.entropy))?)?;
        }
        opt.backward_step(&total)?;
        Ok((stats, Losses { p: l_p.to_scalar::<f32>()? as f64, a: l_a.to_scalar::<f32>()? as f64, b: l_b.to_scalar::<f32>()? as f64 }))
    }

    /// One PPO update: a sampled batch, then `epochs` passes of clipped-surrogate minibatch steps
    /// that replay the recorded actions. L_p and L_b are trained alongside, as in REINFORCE.
    fn ppo(
        &self,
        model: &RlModel,
        opt: &mut AdamW,
        batch: &[&CachedScene],
        stage: &Stage,
        prior: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<((f64, f64, f64), Losses)> {
        let pc = self.config.ppo;
        let alpha = stage.alpha;
        let r = rollout(model, batch, Act::Sample(rng))?;
        let (b, t) = (batch.len(), r.steps());
        let head = model.config.head;
        let labels = labels(head, batch)?;
        let (ret, stats) = self.returns(&r, &labels, prior);
        let m = masks(&r, &labels, head.answers());
        let (action_logp, _, base) = stacked(&r.outs)?;
        let old_logp: Vec<f32> = action_logp.mul(&tensor(&m.taken, &[b, t, N_ACTIONS])?)?.sum(D::Minus1)?.flatten_all()?.to_vec1()?;
        let base_v: Vec<f32> = base.flatten_all()?.to_vec1()?;
        let mut adv: Vec<f32> = (0..b * t).map(|j| m.acted[j] * (ret[j / t] - base_v[j])).collect();
        // Advantage normalisation over the acting steps.
        let n: f32 = m.acted.iter().sum::<f32>().max(1.0);
        let mean = adv.iter().sum::<f32>() / n;
        let var = adv.iter().zip(&m.acted).map(|(a, w)| w * (a - mean).powi(2)).sum::<f32>() / n;
        let sd = var.sqrt() + 1e-8;
        adv.iter_mut().zip(&m.acted).for_each(|(a, w)| *a = w * (*a - mean) / sd);
        let mut order: Vec<usize> = (0..b).collect();
        let mut losses = Losses::default();
        let mut steps = 0;
        let mb = b.div_ceil(pc.minibatches.max(1));
        for _ in 0..pc.epochs.max(1) {
            order.shuffle(rng);
            for idx in order.chunks(mb) {
                let sub: Vec<&CachedScene> = idx.iter().map(|&i| batch[i]).collect();
                let rec: Vec<Vec<usize>> = idx.iter().map(|&i| r.actions[i].clone()).collect();
                let rr = rollout(model, &sub, Act::Replay(&rec))?;
                let (sb, st) = (sub.len(), rr.steps());
                let sub_labels: Vec<usize> = idx.iter().map(|&i| labels[i]).collect();
                let sm = masks(&rr, &sub_labels, head.answers());
                let pick = |v: &[f32]| -> Vec<f32> { idx.iter().flat_map(|&i| (0..st).map(move |s| v[i * t + s])).collect() };
                let (o_lp, o_adv) = (pick(&old_logp), pick(&adv));
                let sub_ret: Vec<f32> = idx.iter().map(|&i| ret[i]).collect();
                let (a_lp, p_lp, bs) = stacked(&rr.outs)?;
                let new_lp = a_lp.mul(&tensor(&sm.taken, &[sb, st, N_ACTIONS])?)?.sum(D::Minus1)?;
                let ratio = (new_lp - tensor(&o_lp, &[sb, st])?)?.exp()?;
                let adv_t = tensor(&o_adv, &[sb, st])?;
                let s1 = ratio.mul(&adv_t)?;
                let s2 = ratio.clamp(1.0 - pc.clip, 1.0 + pc.clip)?.mul(&adv_t)?;
                let surr = (((&s1 + &s2)? - (&s1 - &s2)?.abs()?)? * 0.5)?;
                let acted: f32 = sm.acted.iter().sum::<f32>().max(1.0);
                let l_a = (surr.mul(&tensor(&sm.acted, &[sb, st])?)?.sum_all()? * (-1.0 / acted as f64))?;
                let l_p = loss_p(&p_lp, &sm, sb, st)?;
                let l_b = loss_b(&bs, &sub_ret, &sm, sb, st)?;
                let mut total = ((&l_p + (&l_a * alpha)?)? + (&l_b * self.config.beta)?)?;
                if stage.entropy > 0.0 {
                    total = (total - (entropy(&a_lp, &sm, sb, st)? * (alpha * stage.entropy))?)?;
                }
                opt.backward_step(&total)?;
                losses.p += l_p.to_scalar::<f32>()? as f64;
                losses.a += l_a.to_scalar::<f32>()? as f64;
                losses.b += l_b.to_scalar::<f32>()? as f64;
                steps += 1;
            }
        }
        let k = steps.max(1) as f64;
        Ok((stats, Losses { p: losses.p / k, a: losses.a / k, b: losses.b / k }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::model::ModelConfig;
    use roep_sim::Catalog;

    fn tiny_run(cfg: TrainConfig) -> std::result::Result<TrainOutcome, RlError> {
        tiny_run_with(cfg, Head::YesNo, Encoding::detections(Catalog::embedded()))
    }

    fn tiny_run_with(cfg: TrainConfig, head: Head, enc: Encoding) -> std::result::Result<TrainOutcome, RlError> {
        let catalog = Catalog::embedded();
        let generator = Generator::new(catalog, Default::default());
        let mc = ModelConfig {
            encoding: enc,
            vocab: catalog.len(),
            det_hidden: 8,
            visual: 8,
            word: 2,
            memory: 8,
            action_hidden: 8,
            head,
            query: Default::default(),
            readout: Default::default(),
        };
        let model = RlModel::new(mc, 1).unwrap();
        Trainer::new(cfg, &generator, Perception::ray_cast_default(catalog, Default::default()), enc).run(model, &mut |_| {})
    }

    /// The count curriculum trains a count head on C1 then C2 with PPO, validates on C2-count
    /// (exact counts and their MAE in the log), and is seeded; a yes/no head is refused on
    /// counting tables, and a count head on yes/no tables.
    #[test]
    fn the_count_curriculum_trains_a_count_head_and_refuses_a_yes_no_one() {
        let enc = Encoding::detections_with_slots(Catalog::embedded(), 6).with_sizes();
        let cfg = TrainConfig {
            curriculum: Curriculum::Count,
            algo: Algo::Ppo,
            reward: RewardKind::ClippedLinear,
            episodes: 64,
            batch: 16,
            pool: 24,
            val_episodes: 12,
            eval_every: 32,
            requery: true,
            ..Default::default()
        };
        assert_eq!(Curriculum::Count.head(), Head::Count(3));
        assert_eq!(cfg.stages().iter().map(|s| (s.level, s.episodes)).collect::<Vec<_>>(), vec![(Level::C1, 32), (Level::C2, 32)]);
        let out = tiny_run_with(cfg.clone(), Curriculum::Count.head(), enc).unwrap();
        assert_eq!(out.rows.iter().map(|r| r.stage.as_str()).collect::<Vec<_>>(), vec!["C1-count", "C2-count", "C2-count"]);
        for r in &out.rows {
            assert!((0.0..=1.0).contains(&r.val_accuracy) && (0.0..=3.0).contains(&r.val_count_mae), "{}", r.csv());
            assert!(r.val_accuracy < 1.0 || r.val_count_mae == 0.0);
        }
        assert_eq!(out.rows.last().unwrap().csv().split(',').count(), MetricRow::CSV_HEADER.split(',').count());
        let again = tiny_run_with(cfg.clone(), Curriculum::Count.head(), enc).unwrap();
        assert_eq!(out.rows.iter().map(|r| r.csv()).collect::<Vec<_>>().len(), again.rows.len());
        assert_eq!(
            out.rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
            again.rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
            "seeded"
        );
        let e = tiny_run_with(cfg.clone(), Head::YesNo, enc).err().expect("a yes/no head cannot count").to_string();
        assert!(e.contains("C2-count") && e.contains("--curriculum count"), "{e}");
        let e = tiny_run_with(TrainConfig { curriculum: Curriculum::None, ..cfg }, Head::Count(3), enc)
            .err()
            .expect("a count head on L4")
            .to_string();
        assert!(e.contains("L4-overall") && e.contains("a count from 0 to 3"), "{e}");
    }

    #[test]
    fn label_priors_are_a_half_for_yes_no_and_even_over_the_counts() {
        assert_eq!(label_prior(Level::L4), 0.5);
        assert_eq!(label_prior(Level::C1), 1.0 / 3.0);
        assert_eq!(label_prior(Level::C2), 0.25);
    }

    #[test]
    fn one_shared_pool_feeds_every_stage_and_must_hold_each_scene_type() {
        let cfg = TrainConfig {
            stage_episodes: Some(vec![32, 32, 32, 32]),
            batch: 16,
            pool: 30,
            val_episodes: 4,
            eval_every: 64,
            one_pool: true,
            requery: true,
            ..Default::default()
        };
        let out = tiny_run(cfg.clone()).unwrap();
        assert_eq!(out.rows.iter().map(|r| r.stage.as_str()).collect::<Vec<_>>(), vec!["L1-1-vis", "L3-2-occ", "L4-overall"]);
        assert_eq!(out.rows.last().unwrap().episodes, 128);
        let again = tiny_run(cfg.clone()).unwrap();
        assert_eq!(
            out.rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
            again.rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
            "seeded"
        );
        // One cached scene has one type: at least two of the typed stages find none.
        let e = tiny_run(TrainConfig { pool: 1, ..cfg }).err().expect("a one-scene pool cannot feed L1, L2 and L3").to_string();
        assert!(e.contains("scenes in the shared pool of 1: raise --pool"), "{e}");
    }

    #[test]
    fn thesis_curriculum_splits_episodes_9_9_4_4_and_lowers_alpha_last() {
        let cfg = TrainConfig { episodes: 26_000, ..Default::default() };
        let s = cfg.stages();
        assert_eq!(s.iter().map(|s| s.episodes).collect::<Vec<_>>(), vec![9000, 9000, 4000, 4000]);
        assert_eq!(s.iter().map(|s| s.level).collect::<Vec<_>>(), Level::ALL.to_vec());
        assert_eq!(s[3].alpha, 1e-4);
        assert_eq!(s[0].alpha, 1e-2);
        let cfg = TrainConfig { episodes: 1001, ..Default::default() };
        assert_eq!(cfg.stages().iter().map(|s| s.episodes).sum::<usize>(), 1001);
        let own = TrainConfig { stage_episodes: Some(vec![1, 2, 3, 4]), ..Default::default() };
        assert_eq!(own.stages().iter().map(|s| s.episodes).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
        let none = TrainConfig { curriculum: Curriculum::None, episodes: 5, ..Default::default() };
        assert_eq!(none.stages(), vec![Stage { level: Level::L4, episodes: 5, alpha: 1e-2, entropy: 0.0 }]);
        // The entropy bonus of the last stage alone may differ.
        let e = TrainConfig { entropy: 0.1, entropy_last: Some(0.02), ..own.clone() }.stages();
        assert_eq!(e.iter().map(|s| s.entropy).collect::<Vec<_>>(), vec![0.1, 0.1, 0.1, 0.02]);
        assert!(TrainConfig { entropy: 0.1, ..own }.stages().iter().all(|s| s.entropy == 0.1));
    }
}
