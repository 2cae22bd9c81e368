//! Batched episodes on cached views: every episode of a batch steps at once as one tensor.

use candle_core::{Device, Result, Tensor, D};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use roep_sim::world::{Direction, PoseIndex, MAX_MOVES};

use super::features::{move_features, CachedScene, MOVE_FEATURES};
use super::model::{RlModel, StepInput, StepOutput, N_ACTIONS, ROTATE_LEFT, ROTATE_RIGHT, STOP};

/// How actions are chosen during a rollout.
pub enum Act<'a> {
    /// Sample from the policy (training).
    Sample(&'a mut ChaCha8Rng),
    /// The model's greedy readout of its probabilities (evaluation, validation).
    Greedy,
    /// Repeat recorded actions (PPO's update epochs).
    Replay(&'a [Vec<usize>]),
}

/// A finished batch of episodes.
pub struct Rollout {
    /// Per step t, for the whole batch (episodes that already stopped keep stepping, masked).
    pub outs: Vec<StepOutput>,
    /// Per episode: the sampled actions, ending in STOP unless the move budget forced the stop.
    pub actions: Vec<Vec<usize>>,
    /// Per episode: the step of the prediction, which is also the number of moves made.
    pub stop: Vec<usize>,
    /// Per episode: the prediction head's distribution over its answers at the stop (no, yes;
    /// or the counts).
    pub pred: Vec<Vec<f32>>,
}

impl Rollout {
    /// Steps the batch ran: one more than the longest episode's moves.
    pub fn steps(&self) -> usize {
        self.outs.len()
    }
}

fn direction(a: usize) -> Option<Direction> {
    match a {
        ROTATE_LEFT => Some(Direction::Left),
        ROTATE_RIGHT => Some(Direction::Right),
        _ => None,
    }
}

/// Runs `scenes` as one batch from the start pose until every episode has stopped.
pub fn rollout(model: &RlModel, scenes: &[&CachedScene], mut act: Act) -> Result<Rollout> {
    let b = scenes.len();
    let enc = model.config.encoding;
    let (pv, k, per) = (enc.per_view(), enc.slots(), enc.per_slot());
    let query: Vec<u32> = scenes.iter().map(|s| s.query).collect();
    let query = Tensor::new(query.as_slice(), &Device::Cpu)?;
    let word = model.embed(&query)?;
    let mut memory = model.initial_memory(b)?;
    let mut pose = vec![PoseIndex::START; b];
    let mut last: Vec<Option<Direction>> = vec![None; b];
    let mut alive = vec![true; b];
    let mut actions = vec![Vec::new(); b];
    let mut stop = vec![MAX_MOVES; b];
    let mut answers = vec![Vec::new(); b];
    let mut outs = Vec::with_capacity(MAX_MOVES + 1);
    let (mut det, mut mask, mut mv) = (vec![0f32; b * pv], vec![0f32; b * k], vec![0f32; b * MOVE_FEATURES]);
    for t in 0..=MAX_MOVES {
        for (i, s) in scenes.iter().enumerate() {
            let p = pose[i].index();
            det[i * pv..(i + 1) * pv].copy_from_slice(&s.feats[p * pv..(p + 1) * pv]);
            mask[i * k..(i + 1) * k].copy_from_slice(&s.mask[p * k..(p + 1) * k]);
            move_features(t, last[i], &mut mv[i * MOVE_FEATURES..(i + 1) * MOVE_FEATURES]);
        }
        let input = StepInput {
            detections: Tensor::from_slice(&det, (b, k, per), &Device::Cpu)?,
            mask: Tensor::from_slice(&mask, (b, k, 1), &Device::Cpu)?,
            moves: Tensor::from_slice(&mv, (b, MOVE_FEATURES), &Device::Cpu)?,
            query: query.clone(),
        };
        let out = model.step(&memory, &word, &input)?;
        let probs: Vec<Vec<f32>> = candle_nn::ops::softmax_last_dim(&out.action_logits)?.to_vec2()?;
        let pred: Vec<Vec<f32>> = candle_nn::ops::softmax_last_dim(&out.prediction_logits)?.to_vec2()?;
        for i in 0..b {
            if !alive[i] {
                continue;
            }
            let a = if t == MAX_MOVES {
                None // forced stop: no action was chosen
            } else {
                Some(match &mut act {
                    Act::Sample(rng) => sample(&probs[i], rng),
                    Act::Greedy => model.config.readout.act(&[probs[i][0], probs[i][1], probs[i][2]]),
                    Act::Replay(rec) => rec[i].get(t).copied().unwrap_or(STOP),
                })
            };
            if let Some(a) = a {
                actions[i].push(a);
            }
            match a.and_then(direction) {
                Some(d) => {
                    pose[i] = pose[i].after(d);
                    last[i] = Some(d);
                }
                None => {
                    alive[i] = false;
                    stop[i] = t;
                    answers[i] = pred[i].clone();
                }
            }
        }
        memory = out.memory.clone();
        outs.push(out);
        if !alive.iter().any(|&a| a) {
            break;
        }
    }
    Ok(Rollout { outs, actions, stop, pred: answers })
}

fn sample(p: &[f32], rng: &mut ChaCha8Rng) -> usize {
    let u: f32 = rng.gen();
    let mut acc = 0.0;
    for (i, &pi) in p.iter().enumerate().take(N_ACTIONS) {
        acc += pi;
        if u < acc {
            return i;
        }
    }
    N_ACTIONS - 1
}

/// The per-step outputs stacked over time: log pi `[B,T,3]`, log q `[B,T,answers]`, b_t `[B,T]`.
pub fn stacked(outs: &[StepOutput]) -> Result<(Tensor, Tensor, Tensor)> {
    let a: Vec<&Tensor> = outs.iter().map(|o| &o.action_logits).collect();
    let p: Vec<&Tensor> = outs.iter().map(|o| &o.prediction_logits).collect();
    let v: Vec<&Tensor> = outs.iter().map(|o| &o.baseline).collect();
    Ok((
        candle_nn::ops::log_softmax(&Tensor::stack(&a, 1)?, D::Minus1)?,
        candle_nn::ops::log_softmax(&Tensor::stack(&p, 1)?, D::Minus1)?,
        Tensor::stack(&v, 1)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::features::Encoding;
    use crate::rl::model::ModelConfig;
    use rand::SeedableRng;
    use roep_sim::generator::SceneType;

    fn scene(enc: Encoding) -> CachedScene {
        let n = roep_sim::world::N_POSES as usize;
        CachedScene {
            query: 1,
            truth: crate::policy::Answer::YES,
            scene_type: SceneType::One,
            objects: vec![1],
            feats: (0..n * enc.per_view()).map(|i| (i % 7) as f32 / 7.0).collect(),
            mask: vec![1.0; n * enc.slots()].into(),
        }
    }

    #[test]
    fn episodes_stop_within_the_budget_and_replay_reproduces_them() {
        let enc = Encoding::Detections { classes: 3, slots: crate::rl::features::MAX_DETECTIONS, sizes: false };
        let cfg = ModelConfig {
            encoding: enc,
            vocab: 3,
            det_hidden: 8,
            visual: 8,
            word: 2,
            memory: 8,
            action_hidden: 8,
            head: Default::default(),
            query: Default::default(),
            readout: Default::default(),
        };
        let model = RlModel::new(cfg, 5).unwrap();
        let scenes: Vec<CachedScene> = (0..16).map(|_| scene(enc)).collect();
        let refs: Vec<&CachedScene> = scenes.iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = rollout(&model, &refs, Act::Sample(&mut rng)).unwrap();
        for i in 0..16 {
            assert!(r.stop[i] <= MAX_MOVES);
            let moves = r.actions[i].iter().filter(|&&a| a != STOP).count();
            assert_eq!(moves, r.stop[i]);
        }
        assert!(r.steps() == 1 + r.stop.iter().max().copied().unwrap());
        let again = rollout(&model, &refs, Act::Replay(&r.actions)).unwrap();
        assert_eq!(again.stop, r.stop);
        assert_eq!(again.pred, r.pred);
        assert!(r.pred.iter().all(|p| p.len() == 2 && (p.iter().sum::<f32>() - 1.0).abs() < 1e-5));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let same = rollout(&model, &refs, Act::Sample(&mut rng)).unwrap();
        assert_eq!(same.actions, r.actions, "rollouts are seeded");
    }
}
