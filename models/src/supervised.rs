//! The supervised loop shared by the worlds' dynamics models, behaviour
//! cloning and RUDDER: Adam over random minibatches, a held-out share.

use crate::aggregate::{MAX_BATCH, MAX_ITERATIONS};
use crate::error::Result;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed;
use serde::{Deserialize, Serialize};

/// A supervised loop's hyperparameters (the appendix gives Adam at 3e-4 and
/// the batch sizes; the iteration and sample counts are ours), shared by the
/// worlds' dynamics models, behaviour cloning and RUDDER. Each world's
/// experiment sets the sizes of its own networks ([`SupervisedConfig::sized`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisedConfig {
    pub iterations: usize,
    pub batch: usize,
    pub lr: f64,
    /// Examples cut from the data; the last `holdout` share is kept for measuring.
    pub samples: usize,
    pub holdout: f64,
    pub log_every: usize,
    /// Adam's L2 weight decay (0: none; Mario's RUDDER: 5e-3).
    pub weight_decay: f64,
}

impl SupervisedConfig {
    /// A loop of `iterations` Adam steps at 3e-4 on batches of `batch` of
    /// `samples` examples, 5% held out.
    pub fn sized(iterations: usize, batch: usize, samples: usize) -> Self {
        Self {
            iterations,
            batch,
            lr: 3e-4,
            samples,
            holdout: 0.05,
            log_every: 500,
            weight_decay: 0.0,
        }
    }
}

/// The platformer's dynamics sizes; a fallback, as every world's experiment
/// sets its own networks' sizes.
impl Default for SupervisedConfig {
    fn default() -> Self {
        Self::sized(20_000, 64, 200_000)
    }
}

impl SupervisedConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            return Err(Invalid(format!(
                "iterations = {} is out of range",
                self.iterations
            )));
        }
        if !(1..=MAX_BATCH).contains(&self.batch) {
            return Err(Invalid(format!("batch = {} is out of range", self.batch)));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Invalid(format!(
                "lr = {} must be a positive number",
                self.lr
            )));
        }
        if !(2..=10_000_000).contains(&self.samples) {
            return Err(Invalid(format!(
                "samples = {} is outside 2..=10000000",
                self.samples
            )));
        }
        if !(0.0..0.5).contains(&self.holdout) {
            return Err(Invalid(format!(
                "holdout = {} is outside [0, 0.5)",
                self.holdout
            )));
        }
        if !(self.weight_decay.is_finite() && (0.0..1.0).contains(&self.weight_decay)) {
            return Err(Invalid(format!(
                "weight_decay = {} is outside [0, 1)",
                self.weight_decay
            )));
        }
        if self.log_every == 0 {
            return Err(Invalid("log_every must be >= 1".into()));
        }
        Ok(())
    }

    pub(crate) fn split(&self, n: usize) -> usize {
        let held = (n as f64 * self.holdout).round() as usize;
        (n - held).max(1)
    }
}

/// What a supervised loop measured; `holdout` is the task's own figure on
/// the held-out examples (see each trainer).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SupervisedReport {
    pub iterations: usize,
    pub final_loss: f32,
    pub seconds: f64,
    pub curve: Vec<(usize, f32)>,
    pub holdout: serde_json::Value,
}

/// Adam over random minibatches of the first `train` examples.
pub(crate) fn fit<M: Module>(
    mut model: M,
    train: usize,
    config: &SupervisedConfig,
    seed: u64,
    loss: &dyn Fn(&M, &[usize]) -> Tensor<1>,
    progress: &mut dyn FnMut(usize, f32),
) -> (M, f32, Vec<(usize, f32)>) {
    let decay =
        (config.weight_decay > 0.0).then(|| WeightDecayConfig::new(config.weight_decay as f32));
    let mut optim = AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_weight_decay(decay)
        .init();
    let mut rng = seed::rng(seed);
    let (mut running, mut curve) = (0.0, vec![]);
    let mut idx = vec![0; config.batch];
    for it in 0..config.iterations {
        idx.iter_mut().for_each(|i| *i = rng.random_range(0..train));
        let l = loss(&model, &idx);
        if (it + 1) % config.log_every == 0 || it + 1 == config.iterations {
            running = l.clone().into_scalar::<f32>();
            curve.push((it + 1, running));
            progress(it + 1, running);
        }
        let grads = GradientsParams::from_grads(l.backward(), &model);
        model = optim.step(config.lr, model, grads);
    }
    (model.valid(), running, curve)
}
