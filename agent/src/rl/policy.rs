//! The trained agent behind the `Policy` trait: greedy actions, argmax prediction.

use candle_core::{Device, Tensor};
use roep_sim::world::Direction;
use roep_sim::Catalog;
use std::path::{Path, PathBuf};

use super::features::{move_between, move_features, MOVE_FEATURES};
use super::model::{Head, Readout, RlModel, StepInput, ROTATE_LEFT, ROTATE_RIGHT, STOP};
use super::RlError;
use crate::policy::{Ask, Decision, EpisodeView, Policy, PolicyError, PolicyOutput, PolicySpec};

/// A trained [`RlModel`] as a policy: it re-reads the whole episode at each decision. It may
/// hold a second model with a count head for the "how many" questions the first cannot answer.
pub struct RlPolicy<'c> {
    catalog: &'c Catalog,
    model: RlModel,
    /// The checkpoint directory the model came from (its spec).
    checkpoint: PathBuf,
    /// The counting model and its checkpoint, if any.
    counting: Option<(RlModel, PathBuf)>,
}

impl<'c> RlPolicy<'c> {
    /// `model`, loaded from (or to be saved in) `checkpoint`.
    pub fn new(catalog: &'c Catalog, model: RlModel, checkpoint: impl Into<PathBuf>) -> Self {
        RlPolicy { catalog, model, checkpoint: checkpoint.into(), counting: None }
    }

    /// The same policy answering "how many" questions with `model` (from `checkpoint`) when
    /// its own model's head is yes/no.
    pub fn with_counting(self, model: RlModel, checkpoint: impl Into<PathBuf>) -> Self {
        RlPolicy { counting: Some((model, checkpoint.into())), ..self }
    }

    /// The model whose head answers `view`'s question, or why none does.
    fn model_for(&self, view: &EpisodeView) -> Result<&RlModel, PolicyError> {
        let fits = |m: &RlModel| match (view.question.asks(), m.config.head) {
            (Ask::Count, Head::Count(_)) | (Ask::Exists, Head::YesNo) => true,
            (Ask::Count, Head::YesNo) | (Ask::Exists, Head::Count(_)) => false,
        };
        if fits(&self.model) {
            return Ok(&self.model);
        }
        match &self.counting {
            Some((m, _)) if fits(m) => Ok(m),
            // The answer must be the prediction head's own: a count from the runner's tally, or
            // a yes from a count head, would not be.
            _ if view.question.asks() == Ask::Count => Err(PolicyError::CannotCount("rl")),
            _ => Err(PolicyError::OnlyCounts("rl")),
        }
    }

    /// Loads a checkpoint directory (see [`super::checkpoint`]).
    pub fn load(catalog: &'c Catalog, dir: &Path) -> Result<Self, RlError> {
        let (model, _) = super::checkpoint::load(dir, catalog)?;
        Ok(RlPolicy::new(catalog, model, dir))
    }

    /// Action probabilities and the prediction head's distribution (no, yes; or the counts)
    /// after the observations so far.
    pub fn probabilities(&self, view: &EpisodeView) -> Result<([f32; 3], Vec<f32>), PolicyError> {
        self.probabilities_of(self.model_for(view)?, view)
    }

    /// [`Self::probabilities`] of `model` (one this policy holds).
    fn probabilities_of(&self, model: &RlModel, view: &EpisodeView) -> Result<([f32; 3], Vec<f32>), PolicyError> {
        let target = view.question.target(self.catalog).ok_or_else(|| PolicyError::UnknownTarget(view.question.text.clone()))?;
        let enc = model.config.encoding;
        let mut views = Vec::with_capacity(view.observations.len());
        for obs in view.observations {
            let (mut f, mut m) = (vec![0f32; enc.per_view()], vec![0f32; enc.slots()]);
            enc.encode(self.catalog, obs, &mut f, &mut m).map_err(|e| PolicyError::Model(format!("observation: {e}")))?;
            views.push((f, m));
        }
        run(model, target.id.index() as u32, view, &views).map_err(|e| PolicyError::Model(e.to_string()))
    }
}

/// The model's action probabilities and answer distribution after the episode's `views`.
fn run(model: &RlModel, query: u32, view: &EpisodeView, views: &[(Vec<f32>, Vec<f32>)]) -> candle_core::Result<([f32; 3], Vec<f32>)> {
    let enc = model.config.encoding;
    let query = Tensor::new(&[query], &Device::Cpu)?;
    let word = model.embed(&query)?;
    let mut memory = model.initial_memory(1)?;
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
        let out = model.step(&memory, &word, &x)?;
        memory = out.memory.clone();
        last = Some(out);
    }
    let out = last.ok_or_else(|| candle_core::Error::Msg("an episode starts with an observation".into()))?;
    let a: Vec<f32> = candle_nn::ops::softmax_last_dim(&out.action_logits)?.flatten_all()?.to_vec1()?;
    let p: Vec<f32> = candle_nn::ops::softmax_last_dim(&out.prediction_logits)?.flatten_all()?.to_vec1()?;
    Ok(([a[0], a[1], a[2]], p))
}

impl Policy for RlPolicy<'_> {
    fn name(&self) -> &str {
        "rl"
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::Rl { checkpoint: self.checkpoint.clone(), counting: self.counting.as_ref().map(|(_, d)| d.clone()) }
    }

    fn decide(&mut self, view: &EpisodeView) -> Result<PolicyOutput, PolicyError> {
        let model = self.model_for(view)?;
        let head = model.config.head;
        let (a, pred) = self.probabilities_of(model, view)?;
        let best = model.config.readout.act(&a);
        let said = match head {
            Head::YesNo => format!("p(yes)={:.2}", pred.get(1).copied().unwrap_or(0.0)),
            Head::Count(_) => {
                let p: Vec<String> = pred.iter().enumerate().map(|(n, p)| format!("{n}:{p:.2}")).collect();
                format!("p(count)=[{}]", p.join(" "))
            }
        };
        // Under look-or-stop the agent may move while p(stop) is the largest of the three.
        let read = match model.config.readout {
            Readout::Argmax => "",
            Readout::LookOrStop => " (look-or-stop)",
        };
        let reasoning = format!(
            "policy{read}: p(rotate_left)={:.2}, p(rotate_right)={:.2}, p(stop)={:.2}; {said}",
            a[ROTATE_LEFT], a[ROTATE_RIGHT], a[STOP]
        );
        let answer = head.argmax(&pred);
        let decision = match best {
            _ if view.moves_left == 0 => Decision::Answer(answer),
            ROTATE_LEFT => Decision::Rotate(Direction::Left),
            ROTATE_RIGHT => Decision::Rotate(Direction::Right),
            _ => Decision::Answer(answer),
        };
        Ok(PolicyOutput::new(decision, reasoning))
    }
}
