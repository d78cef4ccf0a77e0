//! SAP's aggregation step: per-step scores summed over sub-regions and over the
//! trajectory, fitted to the trajectory's single terminal reward, plus an L1
//! penalty on the score-matrix entries. A hand-written loop (burn's
//! custom-training-loop pattern): forward, loss, backward, Adam step.

use crate::mlp::Mlp;
use crate::scorer::{ScoreLayout, ScorerConfig, ScoringNet};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::Rng as _;
use sap_datasets::Trajectory;
use sap_envs::{ContingentView, seed};
use serde::{Deserialize, Serialize};

/// How the aggregated score is fitted to the terminal reward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitLoss {
    /// `1/2 (J - r)^2`, as the paper writes it.
    L2,
    /// `|J - r|`, as the original code did.
    L1,
}

/// Training hyperparameters; defaults are the gridworld appendix's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Adam iterations in total.
    pub iterations: usize,
    /// Trajectories per batch (appendix: 128).
    pub batch: usize,
    /// Learning rate until `lr_decay_at` (appendix: 1e-3).
    pub lr: f64,
    /// Iteration at which the learning rate drops (appendix: 30,000).
    pub lr_decay_at: usize,
    /// Learning rate afterwards (appendix: 1e-4).
    pub lr_after: f64,
    /// Weight of the L1 penalty on score-matrix entries, summed per trajectory.
    /// The gridworld appendix uses none (0); the Mario appendix adds 1e-4 "for
    /// stability over long horizons", the reacher's 2e-5. On the gridworld,
    /// 1e-4 shrinks small rewards towards 0 and costs SAP return (see README).
    pub l1_weight: f32,
    pub loss: FitLoss,
    /// Log the running loss every this many iterations.
    pub log_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: 40_000,
            batch: 128,
            lr: 1e-3,
            lr_decay_at: 30_000,
            lr_after: 1e-4,
            l1_weight: 0.0,
            loss: FitLoss::L2,
            log_every: 1000,
        }
    }
}

pub const MAX_ITERATIONS: usize = 10_000_000;
pub const MAX_BATCH: usize = 65_536;

impl TrainConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            return Err(format!(
                "iterations = {} is outside 1..={MAX_ITERATIONS}",
                self.iterations
            ));
        }
        if !(1..=MAX_BATCH).contains(&self.batch) {
            return Err(format!("batch = {} is outside 1..={MAX_BATCH}", self.batch));
        }
        for (name, v) in [("lr", self.lr), ("lr_after", self.lr_after)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be a positive number"));
            }
        }
        if !(self.l1_weight.is_finite() && self.l1_weight >= 0.0) {
            return Err(format!(
                "l1_weight = {} must be finite and >= 0",
                self.l1_weight
            ));
        }
        if self.log_every == 0 {
            return Err("log_every must be >= 1".into());
        }
        Ok(())
    }

    pub fn lr_at(&self, iteration: usize) -> f64 {
        if iteration < self.lr_decay_at {
            self.lr
        } else {
            self.lr_after
        }
    }
}

/// Agent-centred views of every step of every trajectory, cut once by the world.
#[derive(Debug, Clone)]
pub struct ViewDataset {
    pub view: sap_envs::ViewShape,
    pub actions: usize,
    /// `steps x view.len()`.
    pub views: Vec<f32>,
    pub step_actions: Vec<u16>,
    /// Trajectory `i` owns steps `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<usize>,
    pub labels: Vec<f32>,
}

impl ViewDataset {
    /// Views of the state before each action; labels are the terminal rewards.
    pub fn from_trajectories<E: ContingentView>(
        env: &E,
        trajectories: &[Trajectory<E::State>],
    ) -> Self {
        let labels = trajectories.iter().map(|t| t.terminal_reward).collect();
        Self::with_labels(env, trajectories, labels)
    }

    /// As [`ViewDataset::from_trajectories`] with labels of the caller's (e.g. a relabelling).
    pub fn with_labels<E: ContingentView>(
        env: &E,
        trajectories: &[Trajectory<E::State>],
        labels: Vec<f32>,
    ) -> Self {
        let view = env.view_shape();
        let steps: usize = trajectories.iter().map(|t| t.len()).sum();
        let mut views = vec![0.0; steps * view.len()];
        let mut step_actions = Vec::with_capacity(steps);
        let mut offsets = vec![0];
        let mut s = 0;
        for t in trajectories {
            for (state, &a) in t.states.iter().zip(&t.actions) {
                env.write_view(state, &mut views[s * view.len()..(s + 1) * view.len()]);
                step_actions.push(a);
                s += 1;
            }
            offsets.push(s);
        }
        Self {
            view,
            actions: env.spec().action_count(),
            views,
            step_actions,
            offsets,
            labels,
        }
    }

    pub fn trajectories(&self) -> usize {
        self.labels.len()
    }

    fn steps_of(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i]..self.offsets[i + 1]
    }

    /// Spread of the labels, used to scale them to unit size for training.
    pub fn label_scale(&self) -> f32 {
        let n = self.labels.len().max(1) as f32;
        let mean = self.labels.iter().sum::<f32>() / n;
        let var = self.labels.iter().map(|y| (y - mean).powi(2)).sum::<f32>() / n;
        let std = var.sqrt();
        if std.is_finite() && std > 1e-6 {
            std
        } else {
            1.0
        }
    }
}

/// What training measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    pub iterations: usize,
    /// Mean loss over the last `log_every` iterations (scaled labels).
    pub final_loss: f32,
    /// Root mean squared error of `J` against the labels over all trajectories, label units.
    pub fit_rmse: f32,
    pub seconds: f64,
    /// `(iteration, mean loss)` every `log_every` iterations.
    pub curve: Vec<(usize, f32)>,
}

/// Trains a scorer on `data`. `progress(iteration, running loss)` is called every
/// `log_every` iterations (for logs and progress bars).
pub fn train_scorer(
    data: &ViewDataset,
    scorer: &ScorerConfig,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoringNet, TrainReport), String> {
    config.validate()?;
    if data.trajectories() == 0 {
        return Err("the dataset has no trajectories".into());
    }
    let start = std::time::Instant::now();
    let layout = ScoreLayout {
        view: data.view,
        actions: data.actions,
        spatial: scorer.spatial,
    };
    let device = Device::flex().autodiff();
    let mut model = Mlp::init(
        &layout.dims(&scorer.hidden),
        seed::derive(seed, "scorer/init"),
        &device,
    );
    let mut optim = AdamConfig::new().with_beta_1(0.9).with_beta_2(0.999).init();
    let mut rng = seed::rng(seed::derive(seed, "scorer/batches"));
    let scale = data.label_scale();
    let table = RowTable::build(&data.views, layout.row_dim());
    let mut local = Vec::new();
    let (mut running, mut curve) = (0.0f32, Vec::new());
    for it in 0..config.iterations {
        let batch = Batch::sample(
            data,
            &table,
            &layout,
            config.batch,
            scale,
            &mut rng,
            &mut local,
            &device,
        );
        let loss = batch.loss(&model, config);
        if (it + 1) % config.log_every == 0 || it + 1 == config.iterations {
            // Reading the loss back syncs the device, so only when logging.
            running = loss.clone().into_scalar::<f32>();
            curve.push((it + 1, running));
            progress(it + 1, running);
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(config.lr_at(it), model, grads);
    }
    let net = ScoringNet::new(scorer.clone(), layout, scale, model);
    let fit_rmse = fit_rmse(&net, data);
    let report = TrainReport {
        iterations: config.iterations,
        final_loss: running,
        fit_rmse,
        seconds: start.elapsed().as_secs_f64(),
        curve,
    };
    Ok((net, report))
}

/// RMSE of the aggregated score `J(tau)` against the labels.
pub fn fit_rmse(net: &ScoringNet, data: &ViewDataset) -> f32 {
    let j = trajectory_scores(net, data);
    let se: f32 = j
        .iter()
        .zip(&data.labels)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    (se / data.labels.len().max(1) as f32).sqrt()
}

/// `J(tau)` for every trajectory: the sum of its step scores.
pub fn trajectory_scores(net: &ScoringNet, data: &ViewDataset) -> Vec<f32> {
    let scores = net.step_scores(&data.views);
    let a = data.actions;
    (0..data.trajectories())
        .map(|i| {
            data.steps_of(i)
                .map(|s| scores[s * a + data.step_actions[s] as usize])
                .sum()
        })
        .collect()
}

/// The distinct network input rows of a dataset and, per step row, which one
/// it is. Sub-regions repeat a lot (the same object seen from many places), so
/// the network runs once per distinct row and the batch gathers its outputs:
/// the same loss and gradients as running every row, for a fraction of the work.
#[derive(Debug, Clone)]
pub struct RowTable {
    pub row_dim: usize,
    /// `distinct x row_dim`.
    pub rows: Vec<f32>,
    /// Per step row (step-major, `rows_per_step` per step): index into `rows`.
    pub ids: Vec<u32>,
}

impl RowTable {
    pub fn build(values: &[f32], row_dim: usize) -> Self {
        let mut seen: std::collections::HashMap<Vec<u32>, u32> = std::collections::HashMap::new();
        let mut rows = Vec::new();
        let ids = values
            .chunks(row_dim)
            .map(|r| {
                let key: Vec<u32> = r.iter().map(|v| v.to_bits()).collect();
                *seen.entry(key).or_insert_with(|| {
                    rows.extend_from_slice(r);
                    (rows.len() / row_dim - 1) as u32
                })
            })
            .collect();
        Self { row_dim, rows, ids }
    }

    pub fn distinct(&self) -> usize {
        self.rows.len() / self.row_dim.max(1)
    }
}

/// One training batch: trajectories padded to the longest, as tensors over the
/// distinct rows they use.
struct Batch {
    /// Distinct input rows of this batch, `[distinct, row_dim]`.
    x: Tensor<2>,
    /// Index into the flattened outputs `[distinct * outputs]` for every step row.
    pick: Tensor<1, Int>,
    /// 1 for real steps, 0 for padding, `[trajectories, max_len * rows_per_step]`.
    valid: Tensor<2>,
    /// How often each distinct row occurs in real steps, `[distinct, 1]` (for the L1 term).
    counts: Tensor<2>,
    /// Scaled labels, `[trajectories, 1]`.
    y: Tensor<2>,
    trajectories: usize,
    outputs: usize,
}

impl Batch {
    #[allow(clippy::too_many_arguments)]
    fn sample(
        data: &ViewDataset,
        table: &RowTable,
        layout: &ScoreLayout,
        n: usize,
        scale: f32,
        rng: &mut seed::Rng,
        local: &mut Vec<u32>,
        device: &Device,
    ) -> Self {
        let picks: Vec<usize> = (0..n)
            .map(|_| rng.random_range(0..data.trajectories()))
            .collect();
        let max_len = picks
            .iter()
            .map(|&i| data.steps_of(i).len())
            .max()
            .unwrap_or(0)
            .max(1);
        let k = layout.rows_per_step();
        let cols = layout.outputs();
        let rows = n * max_len * k;
        // `local[global]` is the row's index in this batch, or u32::MAX.
        local.clear();
        local.resize(table.distinct(), u32::MAX);
        let mut x = Vec::new();
        let mut counts = Vec::new();
        let mut pick = vec![0i64; rows];
        let mut valid = vec![0.0f32; rows];
        for (b, &i) in picks.iter().enumerate() {
            for (t, s) in data.steps_of(i).enumerate() {
                let step = b * max_len + t;
                for r in 0..k {
                    let g = table.ids[s * k + r] as usize;
                    if local[g] == u32::MAX {
                        local[g] = counts.len() as u32;
                        x.extend_from_slice(
                            &table.rows[g * table.row_dim..(g + 1) * table.row_dim],
                        );
                        counts.push(0.0f32);
                    }
                    let u = local[g] as usize;
                    counts[u] += 1.0;
                    pick[step * k + r] =
                        (u * cols + layout.column(r, data.step_actions[s] as usize)) as i64;
                    valid[step * k + r] = 1.0;
                }
            }
        }
        let distinct = counts.len();
        let y: Vec<f32> = picks.iter().map(|&i| data.labels[i] / scale).collect();
        Self {
            x: Tensor::from_data(TensorData::new(x, [distinct, table.row_dim]), device),
            pick: Tensor::from_data(TensorData::new(pick, [rows]), device),
            valid: Tensor::from_data(TensorData::new(valid, [n, max_len * k]), device),
            counts: Tensor::from_data(TensorData::new(counts, [distinct, 1]), device),
            y: Tensor::from_data(TensorData::new(y, [n, 1]), device),
            trajectories: n,
            outputs: cols,
        }
    }

    fn loss(&self, model: &Mlp, config: &TrainConfig) -> Tensor<1> {
        let out = model.forward(self.x.clone());
        let [distinct, _] = out.dims();
        let flat: Tensor<1> = out.clone().reshape([distinct * self.outputs]);
        let [b, w] = self.valid.dims();
        let selected: Tensor<2> =
            flat.select(0, self.pick.clone()).reshape([b, w]) * self.valid.clone();
        let j = selected.sum_dim(1);
        let err = j - self.y.clone();
        let fit = match config.loss {
            FitLoss::L2 => err.powi_scalar(2).mean() * 0.5,
            FitLoss::L1 => err.abs().mean(),
        };
        // Sum of |entries| over every score matrix of the batch's real steps.
        let l1 = (out.abs().sum_dim(1) * self.counts.clone()).sum()
            * (config.l1_weight / self.trajectories as f32);
        fit + l1
    }
}
