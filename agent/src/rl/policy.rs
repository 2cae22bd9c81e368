//! The trained agent behind the `Policy` trait: greedy actions, argmax prediction.

use candle_core::{Device, Tensor};
use roep_sim::world::Direction;
use roep_sim::Catalog;
use std::path::{Path, PathBuf};

use super::features::{move_between, move_features, MOVE_FEATURES};
use super::model::{RlModel, StepInput, ROTATE_LEFT, ROTATE_RIGHT, STOP};
use super::RlError;
use crate::policy::{Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};

/// A trained [`RlModel`] as a policy: it re-reads the whole episode at each decision.
pub struct RlPolicy<'c> {
    catalog: &'c Catalog,
    model: RlModel,
    /// The checkpoint directory the model came from (its spec).
    checkpoint: PathBuf,
}

impl<'c> RlPolicy<'c> {
    /// `model`, loaded from (or to be saved in) `checkpoint`.
    pub fn new(catalog: &'c Catalog, model: RlModel, checkpoint: impl Into<PathBuf>) -> Self {
        RlPolicy { catalog, model, checkpoint: checkpoint.into() }
    }

    /// Loads a checkpoint directory (see [`super::checkpoint`]).
    pub fn load(catalog: &'c Catalog, dir: &Path) -> Result<Self, RlError> {
        let (model, _) = super::checkpoint::load(dir, catalog)?;
        Ok(RlPolicy::new(catalog, model, dir))
    }

    /// Action probabilities and p(yes) after the observations so far.
    pub fn probabilities(&self, view: &EpisodeView) -> Result<([f32; 3], f32), PolicyError> {
        let target = view.question.target(self.catalog).ok_or_else(|| PolicyError::UnknownTarget(view.question.text.clone()))?;
        let enc = self.model.config.encoding;
        let mut views = Vec::with_capacity(view.observations.len());
        for obs in view.observations {
            let (mut f, mut m) = (vec![0f32; enc.per_view()], vec![0f32; enc.slots()]);
            enc.encode(self.catalog, obs, &mut f, &mut m).map_err(|e| PolicyError::Model(format!("observation: {e}")))?;
            views.push((f, m));
        }
        self.run(target.id.index() as u32, view, &views).map_err(|e| PolicyError::Model(e.to_string()))
    }

    fn run(&self, query: u32, view: &EpisodeView, views: &[(Vec<f32>, Vec<f32>)]) -> candle_core::Result<([f32; 3], f32)> {
        let enc = self.model.config.encoding;
        let query = Tensor::new(&[query], &Device::Cpu)?;
        let word = self.model.embed(&query)?;
        let mut memory = self.model.initial_memory(1)?;
        let mut mv = vec![0f32; MOVE_FEATURES];
        let mut last = None;
        for (t, (obs, (f, m))) in view.observations.iter().zip(views).enumerate() {
            let prev = if t == 0 { None } else { move_between(&view.observations[t - 1], obs) };
            move_features(t, prev, &mut mv);
            let x = StepInput {
                detections: Tensor::from_slice(f, (1, enc.slots(), enc.per_slot()), &Device::Cpu)?,
                mask: Tensor::from_slice(m, (1, enc.slots(), 1), &Device::Cpu)?,
                moves: Tensor::from_slice(&mv, (1, MOVE_FEATURES), &Device::Cpu)?,
                query: query.clone(),
            };
            let out = self.model.step(&memory, &word, &x)?;
            memory = out.memory.clone();
            last = Some(out);
        }
        let out = last.ok_or_else(|| candle_core::Error::Msg("an episode starts with an observation".into()))?;
        let a: Vec<f32> = candle_nn::ops::softmax_last_dim(&out.action_logits)?.flatten_all()?.to_vec1()?;
        let p: Vec<f32> = candle_nn::ops::softmax_last_dim(&out.prediction_logits)?.flatten_all()?.to_vec1()?;
        Ok(([a[0], a[1], a[2]], p[1]))
    }
}

impl Policy for RlPolicy<'_> {
    fn name(&self) -> &str {
        "rl"
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::Rl { checkpoint: self.checkpoint.clone() }
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        if view.question.asks() == crate::policy::Ask::Count {
            // Its prediction head is yes/no; a count from the runner's tally would not be its own.
            return Err(PolicyError::CannotCount("rl"));
        }
        let (a, p_yes) = self.probabilities(view)?;
        let best = (0..3).fold(0, |b, i| if a[i] > a[b] { i } else { b });
        let reasoning = format!(
            "policy: p(rotate_left)={:.2}, p(rotate_right)={:.2}, p(stop)={:.2}; p(yes)={:.2}",
            a[ROTATE_LEFT], a[ROTATE_RIGHT], a[STOP], p_yes
        );
        let decision = match best {
            _ if view.moves_left == 0 => Decision::Answer((p_yes > 0.5).into()),
            ROTATE_LEFT => Decision::Rotate(Direction::Left),
            ROTATE_RIGHT => Decision::Rotate(Direction::Right),
            _ => Decision::Answer((p_yes > 0.5).into()),
        };
        Ok(PolicyOutput::new(decision, reasoning))
    }
}
