//! The recurrent agent of section 5.5.1.
//!
//! visual module -> v_t (256): a set encoder over rows, with the pose change; the rows are the
//!   detections (`detections`) or the cells of the frozen detector's pooled class score maps
//!   (`pixels`)
//! word embedding (10-d, learned) -> w; or, with [`QueryInput::CatalogSize`], a learned linear
//!   map of the asked class's catalog size, which also means something for a class never trained on
//! memory, eq. 5.1: m_t = ReLU(W_m m_{t-1} + W_c [v_t, w] + b)   (256)
//! action head: MLP 256 -> 128 -> 3 (rotate_left, rotate_right, stop) on detach(m_t)
//! prediction head: linear 256 -> 2 (no, yes) on m_t, or 256 -> N+1 (counts 0..=N) for
//!   "how many" questions (chapter 6's counting task, [`Head::Count`])
//! baseline head: linear 256 -> 1 on detach(m_t)
//!
//! The action and baseline heads read a detached m_t, so L_a and L_b (eq. 5.4, 5.6) never
//! reach the memory, the visual module or the embedding.

use candle_core::{DType, Device, Result, Tensor, Var, D};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

use super::features::{Encoding, MOVE_FEATURES};
use crate::policy::Answer;

/// Action index of `rotate_left` in the action head's softmax.
pub const ROTATE_LEFT: usize = 0;
/// Action index of `rotate_right`.
pub const ROTATE_RIGHT: usize = 1;
/// Action index of stop (and predict).
pub const STOP: usize = 2;
/// Outputs of the action head.
pub const N_ACTIONS: usize = 3;

/// The index of the largest of `p`; ties go to the lower index (for a prediction head, the
/// lower label). Every greedy choice of the agent, action or answer, is this one.
pub fn argmax(p: &[f32]) -> usize {
    (0..p.len()).fold(0, |best, i| if p[i] > p[best] { i } else { best })
}

/// The largest count a [`Head::Count`] may hold (a config from outside must not ask for an
/// unbounded layer; the counting levels go to 3, the LLM's grammar to 6).
pub const MAX_HEAD_COUNT: u8 = 32;

/// What the prediction head answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Head {
    /// Yes or no (the thesis's): softmax over (no, yes).
    #[default]
    YesNo,
    /// How many, from 0 to the number held: softmax over the counts.
    Count(u8),
}

impl Head {
    /// Outputs of the head.
    pub fn answers(self) -> usize {
        match self {
            Head::YesNo => 2,
            Head::Count(max) => max as usize + 1,
        }
    }

    /// The head's output that stands for `answer`; `None` if the head cannot give it (a count to
    /// a yes/no head, a yes/no to a count head, a count above its largest).
    pub fn label(self, answer: Answer) -> Option<usize> {
        match (self, answer) {
            (Head::YesNo, Answer::Exists(yes)) => Some(yes as usize),
            (Head::Count(max), Answer::Count(n)) if n <= max => Some(n as usize),
            _ => None,
        }
    }

    /// The answer output `label` stands for.
    pub fn answer(self, label: usize) -> Answer {
        match self {
            Head::YesNo => Answer::Exists(label == 1),
            Head::Count(max) => Answer::Count((label as u8).min(max)),
        }
    }

    /// The most probable answer of the head's distribution `probs` (ties: the lower label).
    pub fn argmax(self, probs: &[f32]) -> Answer {
        self.answer(argmax(probs))
    }

    fn is_yes_no(&self) -> bool {
        *self == Head::YesNo
    }
}

/// How a greedy step (evaluation, validation) turns the action head's three probabilities
/// into one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Readout {
    /// The most probable of the three actions (the thesis's).
    #[default]
    Argmax,
    /// Look when looking at all is likelier than stopping, `p(left) + p(right) > p(stop)`, in
    /// the likelier direction. Left and right are often equally good (two sides of one
    /// occluder), so the policy splits the mass of "look" between them, and argmax then stops
    /// where the policy would rather look (0.45 stop against 0.28 and 0.27).
    LookOrStop,
}

impl Readout {
    /// The action index this readout picks from the action head's probabilities.
    pub fn act(self, p: &[f32; N_ACTIONS]) -> usize {
        match self {
            Readout::Argmax => argmax(p),
            Readout::LookOrStop if p[ROTATE_LEFT] + p[ROTATE_RIGHT] > p[STOP] => {
                if p[ROTATE_RIGHT] > p[ROTATE_LEFT] {
                    ROTATE_RIGHT
                } else {
                    ROTATE_LEFT
                }
            }
            Readout::LookOrStop => STOP,
        }
    }

    fn is_argmax(&self) -> bool {
        *self == Readout::Argmax
    }
}

impl std::str::FromStr for Readout {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "argmax" => Ok(Readout::Argmax),
            "look-or-stop" => Ok(Readout::LookOrStop),
            _ => Err(format!("unknown readout `{s}`: expected argmax or look-or-stop")),
        }
    }
}

/// What the memory reads about the object asked about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryInput {
    /// A learned embedding row per class (the thesis's): a class never trained on keeps its
    /// random initial row.
    #[default]
    Embedding,
    /// The class's width, depth and height from the catalog (the robot knows what it is looking
    /// for), scaled like the measured sizes, through a learned linear map: the same map for
    /// every class, seen in training or not.
    CatalogSize,
}

impl QueryInput {
    fn is_embedding(&self) -> bool {
        *self == QueryInput::Embedding
    }
}

impl std::str::FromStr for QueryInput {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "embedding" => Ok(QueryInput::Embedding),
            "catalog-size" => Ok(QueryInput::CatalogSize),
            _ => Err(format!("unknown query input `{s}`: expected embedding or catalog-size")),
        }
    }
}

/// Metres that a catalog-size input of 1 stands for (the measured sizes' scale).
const QUERY_SIZE_SCALE: f32 = 0.3;

/// Layer sizes. The defaults are the thesis's where it gives them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// The layout of one view's rows.
    pub encoding: Encoding,
    /// Query vocabulary: catalog objects.
    pub vocab: usize,
    /// Hidden width of the per-row (detection or grid cell) encoder.
    pub det_hidden: usize,
    /// |v_t| (thesis: 256).
    pub visual: usize,
    /// |w| (thesis: 10).
    pub word: usize,
    /// |m_t| (thesis: 256).
    pub memory: usize,
    /// Action head hidden units (thesis: 128).
    pub action_hidden: usize,
    /// What the prediction head answers; yes/no when a config does not say (every checkpoint
    /// before counting questions).
    #[serde(default, skip_serializing_if = "Head::is_yes_no")]
    pub head: Head,
    /// What w is made of; the embedding when a config does not say (every checkpoint before
    /// catalog sizes).
    #[serde(default, skip_serializing_if = "QueryInput::is_embedding")]
    pub query: QueryInput,
    /// How greedy steps choose an action; argmax when a config does not say (every checkpoint
    /// before session 24).
    #[serde(default, skip_serializing_if = "Readout::is_argmax")]
    pub readout: Readout,
}

/// The saved name of a catalog-size model's fixed size table.
const QUERY_SIZES: &str = "query_sizes";

/// The widest layer a checkpoint may ask for: a config file from outside must not be able to
/// request an allocation the machine cannot make (the thesis's widest is 256).
pub const MAX_WIDTH: usize = 4096;

impl ModelConfig {
    /// Every width in `1..=MAX_WIDTH`, so that building the model neither divides by zero nor
    /// allocates without bound. `Err` names the field.
    pub fn check(&self) -> std::result::Result<(), String> {
        // Detections per view, or grid cells per side: both bound the rows a view has.
        let (rows, (side_name, side)) = match self.encoding {
            Encoding::Detections { classes, slots, .. } => (classes, ("slots", slots)),
            Encoding::Pixels { channels, grid } => (channels, ("grid", grid)),
        };
        let fields = [
            ("encoding classes/channels", rows),
            ("vocab", self.vocab),
            ("det_hidden", self.det_hidden),
            ("visual", self.visual),
            ("word", self.word),
            ("memory", self.memory),
            ("action_hidden", self.action_hidden),
        ];
        for (name, v) in fields {
            if !(1..=MAX_WIDTH).contains(&v) {
                return Err(format!("`{name}` is {v}: expected 1 to {MAX_WIDTH}"));
            }
        }
        if !(1..=64).contains(&side) {
            return Err(format!("`{side_name}` is {side}: expected 1 to 64"));
        }
        if let Head::Count(max) = self.head {
            if !(1..=MAX_HEAD_COUNT).contains(&max) {
                return Err(format!("`head` counts to {max}: expected 1 to {MAX_HEAD_COUNT}"));
            }
        }
        Ok(())
    }

    /// The thesis's widths where it gives them (see the fields), with `det_hidden` 64.
    pub fn thesis(encoding: Encoding, vocab: usize) -> Self {
        ModelConfig {
            encoding,
            vocab,
            det_hidden: 64,
            visual: 256,
            word: 10,
            memory: 256,
            action_hidden: 128,
            head: Head::YesNo,
            query: QueryInput::Embedding,
            readout: Readout::Argmax,
        }
    }
}

/// `x W + b` with `W: [in, out]`.
#[derive(Debug, Clone)]
pub struct Linear {
    /// Weights, `[in, out]`.
    pub w: Var,
    /// Bias, `[out]`, if any.
    pub b: Option<Var>,
}

impl Linear {
    fn init(rng: &mut ChaCha8Rng, fan_in: usize, fan_out: usize, bias: bool) -> Result<Self> {
        // PyTorch's default: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases.
        let k = 1.0 / (fan_in as f32).sqrt();
        let mut u = |n: usize| (0..n).map(|_| rng.gen_range(-k..k)).collect::<Vec<f32>>();
        let w = Var::from_tensor(&Tensor::from_vec(u(fan_in * fan_out), (fan_in, fan_out), &Device::Cpu)?)?;
        let b = if bias { Some(Var::from_tensor(&Tensor::from_vec(u(fan_out), fan_out, &Device::Cpu)?)?) } else { None };
        Ok(Linear { w, b })
    }

    /// `x W + b` for `x: [N, in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.matmul(self.w.as_tensor())?;
        match &self.b {
            Some(b) => y.broadcast_add(b.as_tensor()),
            None => Ok(y),
        }
    }
}

/// One step's inputs for a batch of `B` episodes.
pub struct StepInput {
    /// `[B, slots, per_slot]`: the detections, or the grid cells of the pixel features.
    pub detections: Tensor,
    /// `[B, slots, 1]`: 1 for a real detection (every grid cell is real), 0 for padding.
    pub mask: Tensor,
    /// `[B, MOVE_FEATURES]`.
    pub moves: Tensor,
    /// `[B]` (u32): each episode's query, the catalog index of the object asked about. Only
    /// the `sizes` encoding reads it, to mark the rows that are the target.
    pub query: Tensor,
}

/// One step's outputs.
pub struct StepOutput {
    /// `[B, memory]` the new memory m_t.
    pub memory: Tensor,
    /// `[B, 3]` logits of rotate_left, rotate_right, stop.
    pub action_logits: Tensor,
    /// `[B, answers]` logits of the head's answers (no, yes; or the counts).
    pub prediction_logits: Tensor,
    /// `[B]` the baseline b_t.
    pub baseline: Tensor,
}

/// The visual module: a per-row MLP (det1, det2), pooled over the rows, then `out` with the
/// pose change. The same for both observations; only the row width differs.
#[derive(Debug, Clone)]
struct Vision {
    det1: Linear,
    det2: Linear,
    out: Linear,
}

/// How w is computed from the query.
#[derive(Debug, Clone)]
enum Word {
    /// `[vocab, word]`, learned.
    Embedding(Var),
    /// `sizes: [vocab, 3]`, fixed (saved with the weights, never trained); `map: 3 -> word`.
    CatalogSize { sizes: Var, map: Linear },
}

/// The recurrent agent's weights (see the module docs for its layers).
#[derive(Debug, Clone)]
pub struct RlModel {
    /// The sizes it was built with.
    pub config: ModelConfig,
    vision: Vision,
    word: Word,
    w_m: Linear,
    w_c: Linear,
    action1: Linear,
    action2: Linear,
    prediction: Linear,
    baseline: Linear,
}

impl RlModel {
    /// A freshly initialised model; the same seed gives the same weights. A
    /// [`QueryInput::CatalogSize`] model needs the catalog: [`RlModel::for_catalog`].
    pub fn new(config: ModelConfig, seed: u64) -> Result<Self> {
        if config.query == QueryInput::CatalogSize {
            return Err(candle_core::Error::Msg("a catalog-size model is built from its catalog (RlModel::for_catalog)".into()));
        }
        Self::build(config, seed, None)
    }

    /// A freshly initialised model whose query sizes (if it reads them) are `catalog`'s.
    pub fn for_catalog(config: ModelConfig, seed: u64, catalog: &roep_sim::Catalog) -> Result<Self> {
        if config.vocab != catalog.len() {
            return Err(candle_core::Error::Msg(format!(
                "the model's vocabulary is {}, the catalog has {} objects",
                config.vocab,
                catalog.len()
            )));
        }
        let sizes: Vec<f32> = catalog.objects().iter().flat_map(|o| o.size.map(|m| m / QUERY_SIZE_SCALE)).collect();
        Self::build(config, seed, Some(Tensor::from_vec(sizes, (config.vocab, 3), &Device::Cpu)?))
    }

    fn build(config: ModelConfig, seed: u64, sizes: Option<Tensor>) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = config;
        let det1 = Linear::init(&mut rng, c.encoding.row_input(), c.det_hidden, true)?;
        let det2 = Linear::init(&mut rng, c.det_hidden, c.det_hidden, true)?;
        // sum-pool, max-pool, row count, pose change
        let out = Linear::init(&mut rng, 2 * c.det_hidden + 1 + MOVE_FEATURES, c.visual, true)?;
        let vision = Vision { det1, det2, out };
        // The embedding is drawn either way, so that the layers after it start the same.
        let emb: Vec<f32> = (0..c.vocab * c.word).map(|_| StandardNormal.sample(&mut rng)).collect();
        let word = match (c.query, sizes) {
            (QueryInput::Embedding, _) => Word::Embedding(Var::from_tensor(&Tensor::from_vec(emb, (c.vocab, c.word), &Device::Cpu)?)?),
            (QueryInput::CatalogSize, Some(sizes)) => {
                Word::CatalogSize { sizes: Var::from_tensor(&sizes)?, map: Linear::init(&mut rng, 3, c.word, true)? }
            }
            (QueryInput::CatalogSize, None) => return Err(candle_core::Error::Msg("a catalog-size model needs its size table".into())),
        };
        let w_m = Linear::init(&mut rng, c.memory, c.memory, false)?;
        let w_c = Linear::init(&mut rng, c.visual + c.word, c.memory, true)?;
        let action1 = Linear::init(&mut rng, c.memory, c.action_hidden, true)?;
        let action2 = Linear::init(&mut rng, c.action_hidden, N_ACTIONS, true)?;
        let prediction = Linear::init(&mut rng, c.memory, c.head.answers(), true)?;
        let baseline = Linear::init(&mut rng, c.memory, 1, true)?;
        Ok(RlModel { config, vision, word, w_m, w_c, action1, action2, prediction, baseline })
    }

    /// Every saved tensor, the fixed query sizes included.
    fn named(&self) -> Vec<(String, &Var)> {
        let mut out = Vec::new();
        let query_map = match &self.word {
            Word::Embedding(e) => {
                out.push(("word_embedding".to_string(), e));
                None
            }
            Word::CatalogSize { sizes, map } => {
                out.push((QUERY_SIZES.to_string(), sizes));
                Some(("query_size", map))
            }
        };
        let v = &self.vision;
        for (name, l) in query_map.into_iter().chain([
            ("visual.det1", &v.det1),
            ("visual.det2", &v.det2),
            ("visual.out", &v.out),
            ("memory.w_m", &self.w_m),
            ("memory.w_c", &self.w_c),
            ("action.hidden", &self.action1),
            ("action.out", &self.action2),
            ("prediction", &self.prediction),
            ("baseline", &self.baseline),
        ]) {
            out.push((format!("{name}.weight"), &l.w));
            if let Some(b) = &l.b {
                out.push((format!("{name}.bias"), b));
            }
        }
        out
    }

    /// Every trainable variable (not the fixed query sizes).
    pub fn vars(&self) -> Vec<Var> {
        self.named().into_iter().filter(|(n, _)| n != QUERY_SIZES).map(|(_, v)| v.clone()).collect()
    }

    /// Trainable scalars over every variable.
    pub fn parameter_count(&self) -> usize {
        self.vars().iter().map(|v| v.as_tensor().elem_count()).sum()
    }

    /// The weights by name, in `dtype` (F16 for the shipped checkpoint).
    pub fn tensors(&self, dtype: DType) -> Result<HashMap<String, Tensor>> {
        self.named().into_iter().map(|(n, v)| Ok((n, v.as_tensor().to_dtype(dtype)?))).collect()
    }

    /// Loads weights saved by [`RlModel::tensors`]; shapes must match `config`.
    pub fn from_tensors(config: ModelConfig, tensors: &HashMap<String, Tensor>) -> Result<Self> {
        config.check().map_err(candle_core::Error::Msg)?;
        let sizes = match config.query {
            QueryInput::Embedding => None,
            QueryInput::CatalogSize => Some(
                tensors
                    .get(QUERY_SIZES)
                    .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks tensor `{QUERY_SIZES}`")))?
                    .to_dtype(DType::F32)?,
            ),
        };
        // Shapes and values of the size table are checked below like every other tensor.
        let sizes = match sizes {
            Some(t) if t.dims() == [config.vocab, 3] => Some(t),
            Some(t) => {
                return Err(candle_core::Error::Msg(format!(
                    "tensor `{QUERY_SIZES}` has shape {:?}, the config needs [{}, 3]",
                    t.dims(),
                    config.vocab
                )))
            }
            None => None,
        };
        // A copy: the loop below sets the table from the tensor it was loaded from.
        let model = RlModel::build(config, 0, sizes.map(|t| t.copy()).transpose()?)?;
        for (name, var) in model.named() {
            let t = tensors.get(&name).ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks tensor `{name}`")))?;
            if t.dims() != var.as_tensor().dims() {
                return Err(candle_core::Error::Msg(format!(
                    "tensor `{name}` has shape {:?}, the config needs {:?}",
                    t.dims(),
                    var.as_tensor().dims()
                )));
            }
            let t = t.to_dtype(DType::F32)?;
            // NaN or infinite weights would run and answer by chance: refuse them here.
            let bad = t.flatten_all()?.to_vec1::<f32>()?.iter().filter(|x| !x.is_finite()).count();
            if bad > 0 {
                return Err(candle_core::Error::Msg(format!("tensor `{name}` holds {bad} non-finite values (NaN or infinity)")));
            }
            var.set(&t)?;
        }
        Ok(model)
    }

    /// w for a batch of query ids: `[B, word]`.
    pub fn embed(&self, query: &Tensor) -> Result<Tensor> {
        match &self.word {
            Word::Embedding(e) => e.as_tensor().index_select(query, 0),
            Word::CatalogSize { sizes, map } => map.forward(&sizes.as_tensor().index_select(query, 0)?),
        }
    }

    /// The zero memory m_{-1}: `[B, memory]`.
    pub fn initial_memory(&self, batch: usize) -> Result<Tensor> {
        Tensor::zeros((batch, self.config.memory), DType::F32, &Device::Cpu)
    }

    /// v_t: a per-row MLP, sum- and max-pooled over the rows, with the row count and the pose
    /// change; padding is zeroed after the MLP, so it adds nothing to either pool (ReLU >= 0).
    pub fn visual(&self, x: &StepInput) -> Result<Tensor> {
        let (b, k, per) = x.detections.dims3()?;
        let Vision { det1, det2, out } = &self.vision;
        let rows = match self.config.encoding {
            // Each row's class becomes one bit, "this is the object asked about": what the
            // agent learns about an occluder then rests on its measured size, whatever its class.
            Encoding::Detections { classes, sizes: true, .. } => {
                // The one-hot's value in the query's column, for every row.
                let column = x.query.reshape((b, 1, 1))?.broadcast_as((b, k, 1))?.contiguous()?;
                let is_target = x.detections.gather(&column, 2)?;
                Tensor::cat(&[&is_target, &x.detections.narrow(2, classes, per - classes)?], 2)?
            }
            _ => x.detections.clone(),
        };
        let h = det1.forward(&rows.reshape((b * k, self.config.encoding.row_input()))?)?.relu()?;
        let h = det2.forward(&h)?.relu()?.reshape((b, k, self.config.det_hidden))?;
        let h = h.broadcast_mul(&x.mask)?;
        let sum = h.sum(1)?;
        let max = h.max(1)?;
        let count = (x.mask.sum(1)? / k as f64)?;
        let v = Tensor::cat(&[&sum, &max, &count, &x.moves], 1)?;
        out.forward(&v)?.relu()
    }

    /// One recurrent step.
    pub fn step(&self, memory: &Tensor, word: &Tensor, x: &StepInput) -> Result<StepOutput> {
        let v = self.visual(x)?;
        let c = Tensor::cat(&[&v, word], 1)?;
        // eq. 5.1
        let m = (self.w_m.forward(memory)? + self.w_c.forward(&c)?)?.relu()?;
        let md = m.detach();
        let action_logits = self.action2.forward(&self.action1.forward(&md)?.relu()?)?;
        let prediction_logits = self.prediction.forward(&m)?;
        let baseline = self.baseline.forward(&md)?.squeeze(D::Minus1)?;
        Ok(StepOutput { memory: m, action_logits, prediction_logits, baseline })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::features::MAX_DETECTIONS;
    use candle_core::Device;

    fn tiny() -> ModelConfig {
        ModelConfig {
            encoding: Encoding::Detections { classes: 3, slots: MAX_DETECTIONS, sizes: false },
            vocab: 3,
            det_hidden: 4,
            visual: 6,
            word: 2,
            memory: 5,
            action_hidden: 4,
            head: Head::YesNo,
            query: QueryInput::Embedding,
            readout: Readout::Argmax,
        }
    }

    fn input(b: usize) -> StepInput {
        let per = tiny().encoding.per_slot();
        StepInput {
            detections: Tensor::ones((b, MAX_DETECTIONS, per), DType::F32, &Device::Cpu).unwrap(),
            mask: Tensor::ones((b, MAX_DETECTIONS, 1), DType::F32, &Device::Cpu).unwrap(),
            moves: Tensor::zeros((b, MOVE_FEATURES), DType::F32, &Device::Cpu).unwrap(),
            query: Tensor::zeros(b, DType::U32, &Device::Cpu).unwrap(),
        }
    }

    #[test]
    fn same_seed_same_weights_and_round_trip_through_tensors() {
        let a = RlModel::new(tiny(), 3).unwrap();
        let b = RlModel::new(tiny(), 3).unwrap();
        let c = RlModel::new(tiny(), 4).unwrap();
        let w = |m: &RlModel| m.w_m.w.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(w(&a), w(&b));
        assert_ne!(w(&a), w(&c));
        let back = RlModel::from_tensors(tiny(), &a.tensors(DType::F32).unwrap()).unwrap();
        assert_eq!(w(&back), w(&a));
    }

    #[test]
    fn action_and_baseline_losses_do_not_reach_the_memory() {
        let m = RlModel::new(tiny(), 1).unwrap();
        let word = m.embed(&Tensor::new(&[0u32, 2], &Device::Cpu).unwrap()).unwrap();
        let out = m.step(&m.initial_memory(2).unwrap(), &word, &input(2)).unwrap();
        let loss = (out.action_logits.sum_all().unwrap() + out.baseline.sum_all().unwrap()).unwrap();
        let grads = loss.backward().unwrap();
        assert!(grads.get(m.w_c.w.as_tensor()).is_none(), "L_a/L_b reached the memory");
        let Word::Embedding(e) = &m.word else { unreachable!("tiny() embeds") };
        assert!(grads.get(e.as_tensor()).is_none());
        assert!(grads.get(m.action1.w.as_tensor()).is_some());
        let grads = out.prediction_logits.sum_all().unwrap().backward().unwrap();
        assert!(grads.get(m.w_c.w.as_tensor()).is_some(), "L_p must train the memory");
        assert!(grads.get(m.vision.det1.w.as_tensor()).is_some());
    }

    /// A `sizes` model sees a row's class only as "is it the target": relabelling an object
    /// that is not the one asked about changes nothing, relabelling it as the target does.
    #[test]
    fn a_sizes_model_reads_only_whether_a_row_is_the_target() {
        let enc = Encoding::Detections { classes: 3, slots: 2, sizes: true };
        let cfg = ModelConfig { encoding: enc, ..tiny() };
        assert_eq!(enc.row_input(), 1 + crate::rl::features::BOX_FEATURES + crate::rl::features::SIZE_FEATURES);
        let m = RlModel::new(cfg, 5).unwrap();
        let per = enc.per_slot();
        // Row 0: class `label`, a box and sizes; row 1: class 2. The query is class 0.
        let step = |label: usize| {
            let mut rows = vec![0f32; 2 * per];
            rows[label] = 1.0;
            rows[3..per].copy_from_slice(&[0.1, 0.2, 0.3, 0.4, 1.0, 0.5, 0.6, 0.7]);
            rows[per + 2] = 1.0;
            let x = StepInput {
                detections: Tensor::from_slice(&rows, (1, 2, per), &Device::Cpu).unwrap(),
                mask: Tensor::ones((1, 2, 1), DType::F32, &Device::Cpu).unwrap(),
                moves: Tensor::zeros((1, MOVE_FEATURES), DType::F32, &Device::Cpu).unwrap(),
                query: Tensor::new(&[0u32], &Device::Cpu).unwrap(),
            };
            m.visual(&x).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        assert_eq!(step(1), step(2), "two classes that are not the target look the same");
        assert_ne!(step(0), step(1), "the target looks different");
    }

    #[test]
    fn a_pixels_model_reads_grid_cells_and_round_trips() {
        let enc = Encoding::pixels([3, 2, 2]).unwrap();
        let cfg = ModelConfig { encoding: enc, ..tiny() };
        let m = RlModel::new(cfg, 2).unwrap();
        let x = StepInput {
            detections: Tensor::ones((3, enc.slots(), enc.per_slot()), DType::F32, &Device::Cpu).unwrap(),
            mask: Tensor::ones((3, enc.slots(), 1), DType::F32, &Device::Cpu).unwrap(),
            moves: Tensor::zeros((3, MOVE_FEATURES), DType::F32, &Device::Cpu).unwrap(),
            query: Tensor::zeros(3, DType::U32, &Device::Cpu).unwrap(),
        };
        let word = m.embed(&Tensor::new(&[0u32, 1, 2], &Device::Cpu).unwrap()).unwrap();
        let out = m.step(&m.initial_memory(3).unwrap(), &word, &x).unwrap();
        assert_eq!(out.action_logits.dims(), &[3, 3]);
        let back = RlModel::from_tensors(cfg, &m.tensors(DType::F32).unwrap()).unwrap();
        let again = back.step(&back.initial_memory(3).unwrap(), &word, &x).unwrap();
        assert_eq!(again.prediction_logits.to_vec2::<f32>().unwrap(), out.prediction_logits.to_vec2::<f32>().unwrap());
        // A detections checkpoint's tensors (rows of another width) do not load into it.
        let det = RlModel::new(tiny(), 2).unwrap();
        let err = RlModel::from_tensors(cfg, &det.tensors(DType::F32).unwrap()).unwrap_err().to_string();
        assert!(err.contains("visual.det1.weight"), "{err}");
    }

    /// A count head has one output per count, maps answers to labels and back, refuses answers
    /// it cannot give, and its config round-trips; configs that do not name a head are yes/no.
    #[test]
    fn a_count_head_answers_counts_and_old_configs_are_yes_no() {
        let cfg = ModelConfig { head: Head::Count(3), ..tiny() };
        let m = RlModel::new(cfg, 1).unwrap();
        let word = m.embed(&Tensor::new(&[0u32], &Device::Cpu).unwrap()).unwrap();
        let out = m.step(&m.initial_memory(1).unwrap(), &word, &input(1)).unwrap();
        assert_eq!(out.prediction_logits.dims(), &[1, 4]);
        let h = Head::Count(3);
        assert_eq!(h.label(Answer::Count(2)), Some(2));
        assert_eq!(h.label(Answer::Count(4)), None);
        assert_eq!(h.label(Answer::YES), None);
        assert_eq!(Head::YesNo.label(Answer::Count(0)), None);
        assert_eq!(Head::YesNo.label(Answer::YES), Some(1));
        assert_eq!(h.argmax(&[0.1, 0.2, 0.6, 0.1]), Answer::Count(2));
        assert_eq!(Head::YesNo.argmax(&[0.3, 0.7]), Answer::YES);
        let json = serde_json::to_string(&cfg).unwrap();
        assert!(json.contains(r#""head":{"count":3}"#), "{json}");
        assert_eq!(serde_json::from_str::<ModelConfig>(&json).unwrap(), cfg);
        let plain = serde_json::to_string(&tiny()).unwrap();
        assert!(!plain.contains("head"), "a yes/no config is written as before: {plain}");
        assert_eq!(serde_json::from_str::<ModelConfig>(&plain).unwrap().head, Head::YesNo);
        for bad in [0, MAX_HEAD_COUNT + 1] {
            let e = ModelConfig { head: Head::Count(bad), ..tiny() }.check().unwrap_err();
            assert!(e.contains("head"), "{e}");
        }
        // A yes/no checkpoint's prediction layer does not load into a count model.
        let e = RlModel::from_tensors(cfg, &RlModel::new(tiny(), 1).unwrap().tensors(DType::F32).unwrap()).unwrap_err().to_string();
        assert!(e.contains("prediction.weight"), "{e}");
    }

    #[test]
    fn padding_changes_nothing() {
        let m = RlModel::new(tiny(), 1).unwrap();
        let mut x = input(1);
        let mask = Tensor::new(&[[[1f32], [0.], [0.], [0.]]], &Device::Cpu).unwrap();
        x.mask = mask.clone();
        let per = tiny().encoding.per_slot();
        let mut y = input(1);
        y.mask = mask;
        let mut d = vec![1f32; MAX_DETECTIONS * per];
        d[per..].iter_mut().for_each(|v| *v = -7.0);
        y.detections = Tensor::from_vec(d, (1, MAX_DETECTIONS, per), &Device::Cpu).unwrap();
        let a = m.visual(&x).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = m.visual(&y).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(a, b);
    }

    /// A catalog-size model's w is a function of the class's catalog size alone: two classes of
    /// the same size get the same w, trained or not. The table is saved, checked on load and
    /// never trained.
    #[test]
    fn a_catalog_size_model_reads_the_asked_class_by_its_size() {
        let catalog = roep_sim::Catalog::embedded();
        let cfg = ModelConfig {
            query: QueryInput::CatalogSize,
            ..ModelConfig::thesis(Encoding::detections(catalog).with_sizes(), catalog.len())
        };
        assert!(RlModel::new(cfg, 1).unwrap_err().to_string().contains("for_catalog"));
        let m = RlModel::for_catalog(cfg, 1, catalog).unwrap();
        let ids: Vec<u32> = (0..catalog.len() as u32).collect();
        let w = m.embed(&Tensor::new(ids.as_slice(), &Device::Cpu).unwrap()).unwrap().to_vec2::<f32>().unwrap();
        for (i, a) in catalog.objects().iter().enumerate() {
            for (j, b) in catalog.objects().iter().enumerate() {
                assert_eq!(a.size == b.size, w[i] == w[j], "{} and {}", a.name, b.name);
            }
        }
        assert!(m.vars().iter().all(|v| v.as_tensor().dims() != [catalog.len(), 3]), "the size table is not trained");
        assert_eq!(m.parameter_count(), m.vars().iter().map(|v| v.as_tensor().elem_count()).sum::<usize>());
        let saved = m.tensors(DType::F32).unwrap();
        let back = RlModel::from_tensors(cfg, &saved).unwrap();
        assert_eq!(back.embed(&Tensor::new(ids.as_slice(), &Device::Cpu).unwrap()).unwrap().to_vec2::<f32>().unwrap(), w);
        let mut cut = saved.clone();
        cut.insert(QUERY_SIZES.to_string(), Tensor::zeros((3, 3), DType::F32, &Device::Cpu).unwrap());
        let e = RlModel::from_tensors(cfg, &cut).unwrap_err().to_string();
        assert!(e.contains("query_sizes") && e.contains(&format!("[{}, 3]", catalog.len())), "{e}");
        cut.remove(QUERY_SIZES);
        assert!(RlModel::from_tensors(cfg, &cut).unwrap_err().to_string().contains("lacks tensor `query_sizes`"));
        // An embedding checkpoint's config does not name the field, and reads as before.
        let json = serde_json::to_string(&ModelConfig { query: QueryInput::Embedding, ..cfg }).unwrap();
        assert!(!json.contains("query"), "{json}");
        assert!(serde_json::to_string(&cfg).unwrap().contains(r#""query":"catalog_size""#));
    }

    /// Argmax stops on 0.45 / 0.28 / 0.27 (stop against two sides); look-or-stop looks, to the
    /// likelier side, and stops only when stopping outweighs both rotations together. A config
    /// that does not name the readout is argmax, and argmax is not written.
    #[test]
    fn look_or_stop_looks_when_the_two_rotations_together_outweigh_stop() {
        let (l, r) = (ROTATE_LEFT, ROTATE_RIGHT);
        assert_eq!(Readout::Argmax.act(&[0.28, 0.27, 0.45]), STOP);
        assert_eq!(Readout::LookOrStop.act(&[0.28, 0.27, 0.45]), l);
        assert_eq!(Readout::LookOrStop.act(&[0.27, 0.28, 0.45]), r);
        assert_eq!(Readout::LookOrStop.act(&[0.3, 0.3, 0.4]), l, "a tie between the sides goes left, as argmax's does");
        assert_eq!(Readout::LookOrStop.act(&[0.2, 0.2, 0.6]), STOP);
        assert_eq!(Readout::LookOrStop.act(&[0.25, 0.25, 0.5]), STOP, "a tie with stop stops");
        assert_eq!(Readout::Argmax.act(&[0.1, 0.6, 0.3]), r);
        let json = serde_json::to_string(&tiny()).unwrap();
        assert!(!json.contains("readout"), "{json}");
        let back: ModelConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back.readout, Readout::Argmax);
        let los = ModelConfig { readout: Readout::LookOrStop, ..tiny() };
        let json = serde_json::to_string(&los).unwrap();
        assert!(json.contains(r#""readout":"look-or-stop""#), "{json}");
        assert_eq!(serde_json::from_str::<ModelConfig>(&json).unwrap().readout, Readout::LookOrStop);
        assert!("greedy".parse::<Readout>().unwrap_err().contains("argmax or look-or-stop"));
    }
}
