//! SAP's aggregation step: per-step scores summed over sub-regions and over the
//! trajectory, fitted to the trajectory's single terminal reward, plus an L1
//! penalty on the score-matrix entries. A hand-written loop (burn's
//! custom-training-loop pattern): forward, loss, backward, Adam step, over any
//! network that maps rows to scores ([`RowNet`]) or a hand-written step.

use crate::error::{Error, Result};
use crate::layer::to_vec;
use crate::mlp::Mlp;
use crate::rows::{RowTable, RowTableBuilder, RowValue};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed;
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

/// Whether the aggregated score is fitted to the terminal reward itself or up
/// to a constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Intercept {
    /// `J(tau) ~ r`, as the paper writes it.
    #[default]
    None,
    /// `b + J(tau) ~ r` with `b` fitted too (each batch's mean residual), so
    /// no step carries a constant of every label. Without it, the steps every
    /// trajectory shares (a level's start) carry that constant: with the Mario
    /// labels, where a trajectory cut after a few steps is labelled with the
    /// mean future, the start scores hundreds per step and a planner stays there.
    Fitted,
}

/// How the aggregation fit steps: burn's autodiff on any network, or the
/// hand-written step, which exists for the Mario scoring CNN only (both
/// compute the same gradients and Adam steps, to float rounding).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Trainer {
    /// burn's autodiff on one core.
    #[default]
    Burn,
    /// The hand-written step of [`crate::platformer::net_grad`] on two threads.
    Hand,
}

/// The aggregation fit's hyperparameters. Each world's experiment sets its
/// own; the type's defaults are the gridworld appendix's.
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
    /// Further drops after that, `[iteration, rate]` in order: from each
    /// iteration on, Adam runs at its rate (the authors' Mario code: 1e-3,
    /// then 1e-4 after 1,000 and 1e-5 after 5,000). Empty: none.
    pub lr_later: Vec<(usize, f64)>,
    /// Weight of the L1 penalty on score-matrix entries, summed per trajectory.
    /// The gridworld appendix uses none (0); the Mario appendix adds 1e-4 "for
    /// stability over long horizons", the reacher's 2e-5. On the gridworld,
    /// 1e-4 shrinks small rewards towards 0 and costs SAP return (see README).
    pub l1_weight: f32,
    pub loss: FitLoss,
    pub intercept: Intercept,
    /// Log the running loss every this many iterations.
    pub log_every: usize,
    /// Share of trajectories (seeded) kept out of training; at every log
    /// point the fit's RMSE on them is measured. 0: none.
    pub holdout: f64,
    /// `"burn"` (autodiff, one core) or `"hand"` (the Mario scoring CNN's
    /// hand-written step on two threads, faster).
    pub trainer: Trainer,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: 40_000,
            batch: 128,
            lr: 1e-3,
            lr_decay_at: 30_000,
            lr_after: 1e-4,
            lr_later: vec![],
            l1_weight: 0.0,
            loss: FitLoss::L2,
            intercept: Intercept::None,
            log_every: 1000,
            holdout: 0.0,
            trainer: Trainer::Burn,
        }
    }
}

pub const MAX_ITERATIONS: usize = 10_000_000;
pub const MAX_BATCH: usize = 65_536;

impl TrainConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            return Err(Invalid(format!(
                "iterations = {} is outside 1..={MAX_ITERATIONS}",
                self.iterations
            )));
        }
        if !(1..=MAX_BATCH).contains(&self.batch) {
            return Err(Invalid(format!(
                "batch = {} is outside 1..={MAX_BATCH}",
                self.batch
            )));
        }
        for (name, v) in [("lr", self.lr), ("lr_after", self.lr_after)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid(format!("{name} = {v} must be a positive number")));
            }
        }
        for (i, &(at, rate)) in self.lr_later.iter().enumerate() {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(Invalid(format!(
                    "lr_later[{i}]: rate {rate} must be a positive number"
                )));
            }
            let before = if i == 0 {
                self.lr_decay_at
            } else {
                self.lr_later[i - 1].0
            };
            if at < before {
                return Err(Invalid(format!(
                    "lr_later[{i}]: iteration {at} comes before the previous drop ({before})"
                )));
            }
        }
        if !(self.l1_weight.is_finite() && self.l1_weight >= 0.0) {
            return Err(Invalid(format!(
                "l1_weight = {} must be finite and >= 0",
                self.l1_weight
            )));
        }
        if self.log_every == 0 {
            return Err(Invalid("log_every must be >= 1".into()));
        }
        if !(0.0..0.5).contains(&self.holdout) {
            return Err(Invalid(format!(
                "holdout = {} is outside [0, 0.5)",
                self.holdout
            )));
        }
        Ok(())
    }

    pub fn lr_at(&self, iteration: usize) -> f64 {
        if iteration < self.lr_decay_at {
            return self.lr;
        }
        self.lr_later
            .iter()
            .rev()
            .find(|(at, _)| iteration >= *at)
            .map_or(self.lr_after, |&(_, rate)| rate)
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
    /// With a hold-out share: `(iteration, seconds, RMSE of J on the held-out
    /// trajectories in label units)` at every log point.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub holdout_curve: Vec<(usize, f64, f32)>,
}
/// What the aggregation loss needs of a dataset: each step's network rows
/// (deduplicated), the action taken, which trajectory owns which steps, and
/// the trajectories' labels. Step `s` reads output column
/// `action * rows_per_step + r` for its row `r`: the score matrix entry of its
/// action and the row's relative position (one column per action when
/// `rows_per_step` is 1, the no-spatial ablation).
#[derive(Debug, Clone)]
pub struct AggregationData<T = f32> {
    pub table: RowTable<T>,
    pub rows_per_step: usize,
    pub actions: usize,
    pub step_actions: Vec<u16>,
    /// Trajectory `i` owns steps `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<usize>,
    pub labels: Vec<f32>,
    /// Padding steps that enter every trajectory's sum (the authors' code).
    pub pad: Option<Pad>,
}

/// Every trajectory is padded to `to` steps with copies of one step: row
/// `row` of the table in every sub-region, action 0. Their score is one
/// constant `c` of the network's, so the fit is `J(real steps) + (to - L) c`:
/// a per-step constant the real steps need not carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pad {
    pub to: usize,
    pub row: u32,
}

impl<T: RowValue> AggregationData<T> {
    pub fn trajectories(&self) -> usize {
        self.labels.len()
    }

    pub fn outputs(&self) -> usize {
        self.actions * self.rows_per_step
    }

    fn steps_of(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i]..self.offsets[i + 1]
    }

    fn column(&self, r: usize, a: usize) -> usize {
        a * self.rows_per_step + r
    }

    /// Checks the parts agree, so a bad dataset fails here and not in a tensor op.
    pub fn validate(&self) -> Result<()> {
        let steps = self.step_actions.len();
        if self.offsets.first() != Some(&0)
            || self.offsets.last() != Some(&steps)
            || self.offsets.windows(2).any(|w| w[0] > w[1])
            || self.offsets.len() != self.labels.len() + 1
        {
            return Err(Error::data(
                "trajectory offsets do not match the steps and labels",
            ));
        }
        if self.table.ids.len() != steps * self.rows_per_step {
            return Err(Error::data("row ids do not match the steps"));
        }
        if self
            .step_actions
            .iter()
            .any(|&a| usize::from(a) >= self.actions)
        {
            return Err(Error::data("a step's action is out of range"));
        }
        if self.labels.iter().any(|y| !y.is_finite()) {
            return Err(Error::data("a label is not finite"));
        }
        if let Some(p) = self.pad {
            if p.row as usize >= self.table.distinct() {
                return Err(Error::data("the padding row is not in the table"));
            }
            if (0..self.trajectories()).any(|i| self.steps_of(i).len() > p.to) {
                return Err(Error::data(format!(
                    "a trajectory has more than pad_to = {} steps",
                    p.to
                )));
            }
        }
        Ok(())
    }

    /// The trajectories `which` (in that order) as a dataset of their own,
    /// holding only the rows they use.
    pub fn subset(&self, which: &[usize]) -> Self {
        let k = self.rows_per_step;
        let mut rows = RowTableBuilder::new(self.table.row_dim);
        let (mut offsets, mut step_actions, mut labels) = (vec![0], vec![], vec![]);
        for &i in which {
            for s in self.steps_of(i) {
                for r in 0..k {
                    rows.push(self.table.row(self.table.ids[s * k + r] as usize));
                }
                step_actions.push(self.step_actions[s]);
            }
            offsets.push(step_actions.len());
            labels.push(self.labels[i]);
        }
        let pad = self.pad.map(|p| Pad {
            to: p.to,
            row: rows.add(self.table.row(p.row as usize)),
        });
        AggregationData {
            table: rows.finish(),
            rows_per_step: k,
            actions: self.actions,
            step_actions,
            offsets,
            labels,
            pad,
        }
    }

    /// A seeded split of the trajectories: `(training, held out)` indices,
    /// `share` of them held out (none when 0).
    pub fn holdout_split(&self, share: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
        let n = self.trajectories();
        let held = ((n as f64 * share).round() as usize).min(n.saturating_sub(1));
        let mut order: Vec<usize> = (0..n).collect();
        if held == 0 {
            return (order, vec![]);
        }
        let mut rng = seed::rng(seed::derive(seed, "scorer/holdout"));
        for k in 0..held {
            let r = rng.random_range(k..n);
            order.swap(k, r);
        }
        let mut train = order.split_off(held);
        let mut held_out = order;
        train.sort_unstable();
        held_out.sort_unstable();
        (train, held_out)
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

    /// The padding steps' weight in trajectory `i`'s sum (0 without padding).
    fn pad_weight(&self, i: usize) -> f32 {
        self.pad
            .map_or(0.0, |p| p.to.saturating_sub(self.steps_of(i).len()) as f32)
    }

    /// `J(tau)` of every trajectory from the network's outputs for every
    /// distinct row (with its padding steps, if any).
    pub fn trajectory_scores(&self, outputs: &[f32]) -> Vec<f32> {
        let (k, cols) = (self.rows_per_step, self.outputs());
        let pad_step: f32 = self.pad.map_or(0.0, |p| {
            (0..k)
                .map(|r| outputs[p.row as usize * cols + self.column(r, 0)])
                .sum()
        });
        (0..self.trajectories())
            .map(|i| {
                self.pad_weight(i) * pad_step
                    + self
                        .steps_of(i)
                        .map(|s| {
                            let a = usize::from(self.step_actions[s]);
                            (0..k)
                                .map(|r| {
                                    let id = self.table.ids[s * k + r] as usize;
                                    outputs[id * cols + self.column(r, a)]
                                })
                                .sum::<f32>()
                        })
                        .sum::<f32>()
            })
            .collect()
    }

    /// The fitted intercept of [`Intercept::Fitted`]: the mean of `r - J(tau)`,
    /// from the outputs for every distinct row.
    pub fn mean_residual(&self, outputs: &[f32]) -> f32 {
        let j = self.trajectory_scores(outputs);
        let sum: f32 = self.labels.iter().zip(&j).map(|(r, j)| r - j).sum();
        sum / self.labels.len().max(1) as f32
    }

    /// RMSE of `offset + J(tau)` against the labels, from the outputs for every distinct row.
    pub fn fit_rmse(&self, outputs: &[f32], offset: f32) -> f32 {
        let j = self.trajectory_scores(outputs);
        let se: f32 = j
            .iter()
            .zip(&self.labels)
            .map(|(a, b)| (offset + a - b).powi(2))
            .sum();
        (se / self.labels.len().max(1) as f32).sqrt()
    }
}

/// A network that maps `[n, row_dim]` input rows to `[n, outputs]` scores.
/// How a row is copied into a batch: as it is, or as the first 3x3,
/// stride-2 convolution's input patches of a `channels`-channel square image
/// (gathered while the batch is built, off the tensor library).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prepare {
    Copy,
    Patches { channels: usize },
}

impl Prepare {
    fn side(channels: usize, row_dim: usize) -> usize {
        ((row_dim / channels.max(1)) as f64).sqrt().round() as usize
    }

    pub fn len(self, row_dim: usize) -> usize {
        match self {
            Prepare::Copy => row_dim,
            Prepare::Patches { channels } => {
                let o = crate::layer::conv_out(Self::side(channels, row_dim));
                o * o * 9 * channels
            }
        }
    }

    pub fn apply(self, row: &[f32], out: &mut Vec<f32>) {
        match self {
            Prepare::Copy => out.extend_from_slice(row),
            Prepare::Patches { channels } => {
                crate::im2col::write_patches(row, channels, Self::side(channels, row.len()), out)
            }
        }
    }
}

/// A network that maps input rows, prepared as [`RowNet::prepare`] says, to
/// `[n, outputs]` scores.
pub trait RowNet: Module {
    fn prepare(&self) -> Prepare {
        Prepare::Copy
    }

    fn forward_rows(&self, x: Tensor<2>) -> Tensor<2>;
}

impl RowNet for Mlp {
    fn forward_rows(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward(x)
    }
}

/// Runs `net` (inference) on every distinct row of `table`, in chunks.
pub fn row_outputs<T: RowValue, M: RowNet>(
    net: &M,
    table: &RowTable<T>,
    device: &Device,
) -> Result<Vec<f32>> {
    const CHUNK: usize = 4096;
    let mut out = Vec::new();
    let (mut x, mut row) = (Vec::new(), Vec::new());
    let prep = net.prepare();
    let d = prep.len(table.row_dim);
    for start in (0..table.distinct()).step_by(CHUNK) {
        let n = CHUNK.min(table.distinct() - start);
        x.clear();
        for g in start..start + n {
            row.clear();
            row.extend(table.row(g).iter().map(|v| v.value()));
            prep.apply(&row, &mut x);
        }
        let t = Tensor::<2>::from_data(TensorData::new(x.clone(), [n, d]), device);
        out.extend(to_vec(net.forward_rows(t))?);
    }
    Ok(out)
}

/// What the aggregation loop trains: a burn module by autodiff, or the
/// scoring CNN's hand-written step ([`crate::platformer::net_grad`]).
pub(crate) trait AggregationNet {
    fn prepare(&self) -> Prepare;
    /// One Adam step at `lr` on `batch`; the loss if `read` (reading a burn
    /// loss back syncs the device, so only when logging).
    fn step(&mut self, batch: HostBatch, config: &TrainConfig, lr: f64, read: bool) -> Option<f32>;
    /// The network's outputs (scaled units) for every distinct row of `table`.
    fn outputs<T: RowValue>(&self, table: &RowTable<T>) -> Result<Vec<f32>>;
}

struct BurnNet<M: RowNet> {
    model: M,
    optim: burn::optim::ModuleOptimizer,
    device: Device,
}

impl<M: RowNet> AggregationNet for BurnNet<M> {
    fn prepare(&self) -> Prepare {
        self.model.prepare()
    }

    fn step(&mut self, host: HostBatch, config: &TrainConfig, lr: f64, read: bool) -> Option<f32> {
        let batch = host.into_device(&self.device);
        let loss = batch.loss(self.model.forward_rows(batch.x.clone()), config);
        let value = read.then(|| loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        self.model = self.optim.step(lr, self.model.clone(), grads);
        value
    }

    fn outputs<T: RowValue>(&self, table: &RowTable<T>) -> Result<Vec<f32>> {
        row_outputs(&self.model.valid(), table, &Device::flex())
    }
}
/// Fits `model` (on an autodiff device) to `data` with the aggregation loss;
/// returns the trained network for inference and what training measured.
/// `progress(iteration, running loss)` is called every `log_every` iterations.
pub fn fit_aggregation<T: RowValue, M: RowNet>(
    model: M,
    data: &AggregationData<T>,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(M, f32, TrainReport)> {
    let mut net = BurnNet {
        model,
        optim: AdamConfig::new().with_beta_1(0.9).with_beta_2(0.999).init(),
        device: Device::flex().autodiff(),
    };
    let (scale, report) = aggregation_loop(&mut net, data, config, seed, progress)?;
    Ok((net.model.valid(), scale, report))
}
pub(crate) fn aggregation_loop<T: RowValue, N: AggregationNet>(
    net: &mut N,
    data: &AggregationData<T>,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(f32, TrainReport)> {
    config.validate()?;
    data.validate()?;
    if data.trajectories() == 0 {
        return Err(Error::data("the dataset has no trajectories"));
    }
    let start = std::time::Instant::now();
    let scale = data.label_scale();
    let prep = net.prepare();
    let (mut running, mut curve) = (0.0f32, Vec::new());
    let (train, held) = data.holdout_split(config.holdout, seed);
    let held = (!held.is_empty()).then(|| data.subset(&held));
    let mut holdout_curve = Vec::new();
    let fit = |outputs: Vec<f32>, d: &AggregationData<T>| {
        let outputs: Vec<f32> = outputs.into_iter().map(|v| v * scale).collect();
        let offset = match config.intercept {
            Intercept::None => 0.0,
            Intercept::Fitted => d.mean_residual(&outputs),
        };
        d.fit_rmse(&outputs, offset)
    };
    // Batches are drawn and gathered on another thread while the network
    // trains on the previous one; one thread draws them all, in order, so the
    // sequence is the seed's alone.
    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<HostBatch>(1);
        let train = &train;
        scope.spawn(move || {
            let mut rng = seed::rng(seed::derive(seed, "scorer/batches"));
            let mut local = Vec::new();
            for _ in 0..config.iterations {
                let b =
                    HostBatch::sample(data, train, prep, config.batch, scale, &mut rng, &mut local);
                if tx.send(b).is_err() {
                    break;
                }
            }
        });
        for it in 0..config.iterations {
            let Ok(host) = rx.recv() else { break };
            let log = (it + 1) % config.log_every == 0 || it + 1 == config.iterations;
            let loss = net.step(host, config, config.lr_at(it), log);
            if let (true, Some(loss)) = (log, loss) {
                running = loss;
                curve.push((it + 1, running));
                progress(it + 1, running);
                if let Some(h) = &held {
                    let rmse = fit(net.outputs(&h.table)?, h);
                    holdout_curve.push((it + 1, start.elapsed().as_secs_f64(), rmse));
                }
            }
        }
        Ok(())
    })?;
    let report = TrainReport {
        iterations: config.iterations,
        final_loss: running,
        fit_rmse: fit(net.outputs(&data.table)?, data),
        seconds: start.elapsed().as_secs_f64(),
        curve,
        holdout_curve,
    };
    Ok((scale, report))
}

/// The sign of `v`, 0 at 0 (the subgradient burn's `abs` takes).
fn sign(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// One training batch as plain arrays, built off the training thread.
pub(crate) struct HostBatch {
    pub(crate) x: Vec<f32>,
    pub(crate) x_dims: [usize; 2],
    pick: Vec<i64>,
    valid: Vec<f32>,
    valid_dims: [usize; 2],
    counts: Vec<f32>,
    y: Vec<f32>,
    outputs: usize,
}

/// One training batch: trajectories padded to the longest, as tensors over the
/// distinct rows they use.
struct Batch {
    /// Distinct input rows of this batch, `[distinct, row_dim]`.
    x: Tensor<2>,
    /// Index into the flattened outputs `[distinct * outputs]` for every step row.
    pick: Tensor<1, Int>,
    /// 1 for real steps, 0 for the batch's own padding, the padding steps'
    /// count for [`Pad`] rows: `[trajectories, width]`.
    valid: Tensor<2>,
    /// How often each distinct row occurs in the steps (padding steps
    /// included), `[distinct, 1]` (for the L1 term).
    counts: Tensor<2>,
    /// Scaled labels, `[trajectories, 1]`.
    y: Tensor<2>,
    trajectories: usize,
    outputs: usize,
}

impl HostBatch {
    /// `n` trajectories drawn from `from` (indices into `data`).
    fn sample<T: RowValue>(
        data: &AggregationData<T>,
        from: &[usize],
        prep: Prepare,
        n: usize,
        scale: f32,
        rng: &mut seed::Rng,
        local: &mut Vec<u32>,
    ) -> Self {
        let table = &data.table;
        let picks: Vec<usize> = (0..n)
            .map(|_| from[rng.random_range(0..from.len())])
            .collect();
        let max_len = picks
            .iter()
            .map(|&i| data.steps_of(i).len())
            .max()
            .unwrap_or(0)
            .max(1);
        let k = data.rows_per_step;
        let cols = data.outputs();
        // Per trajectory: its steps' rows, then one set of padding rows
        // weighted by the padding steps' count.
        let width = max_len * k + if data.pad.is_some() { k } else { 0 };
        let rows = n * width;
        // `local[global]` is the row's index in this batch, or u32::MAX.
        local.clear();
        local.resize(table.distinct(), u32::MAX);
        let (mut x, mut row) = (Vec::new(), Vec::new());
        let d = prep.len(table.row_dim);
        let mut counts = Vec::new();
        let mut pick = vec![0i64; rows];
        let mut valid = vec![0.0f32; rows];
        let mut local_id = |g: usize, counts: &mut Vec<f32>, x: &mut Vec<f32>| {
            if local[g] == u32::MAX {
                local[g] = counts.len() as u32;
                row.clear();
                row.extend(table.row(g).iter().map(|v| v.value()));
                prep.apply(&row, x);
                counts.push(0.0f32);
            }
            local[g] as usize
        };
        for (b, &i) in picks.iter().enumerate() {
            for (t, s) in data.steps_of(i).enumerate() {
                for r in 0..k {
                    let u = local_id(table.ids[s * k + r] as usize, &mut counts, &mut x);
                    counts[u] += 1.0;
                    let at = b * width + t * k + r;
                    pick[at] =
                        (u * cols + data.column(r, usize::from(data.step_actions[s]))) as i64;
                    valid[at] = 1.0;
                }
            }
            if let Some(p) = data.pad {
                let weight = data.pad_weight(i);
                let u = local_id(p.row as usize, &mut counts, &mut x);
                counts[u] += weight * k as f32;
                for r in 0..k {
                    let at = b * width + max_len * k + r;
                    pick[at] = (u * cols + data.column(r, 0)) as i64;
                    valid[at] = weight;
                }
            }
        }
        let distinct = counts.len();
        Self {
            x,
            x_dims: [distinct, d],
            pick,
            valid,
            valid_dims: [n, width],
            counts,
            y: picks.iter().map(|&i| data.labels[i] / scale).collect(),
            outputs: cols,
        }
    }

    /// [`Batch::loss`] and its gradient with respect to the outputs
    /// (`[distinct, outputs]`), on the host.
    pub(crate) fn loss(&self, out: &[f32], config: &TrainConfig) -> (f32, Vec<f32>) {
        let [n, w] = self.valid_dims;
        let inv = 1.0 / n as f32;
        let mut err: Vec<f32> = (0..n)
            .map(|b| {
                let row = b * w..(b + 1) * w;
                let j: f32 = self.pick[row.clone()]
                    .iter()
                    .zip(&self.valid[row])
                    .map(|(&p, &v)| v * out[p as usize])
                    .sum();
                j - self.y[b]
            })
            .collect();
        if config.intercept == Intercept::Fitted {
            let mean = err.iter().sum::<f32>() * inv;
            err.iter_mut().for_each(|e| *e -= mean);
        }
        let (fit, mut d_j): (f32, Vec<f32>) = match config.loss {
            FitLoss::L2 => (
                err.iter().map(|e| e * e).sum::<f32>() * inv * 0.5,
                err.iter().map(|e| e * inv).collect(),
            ),
            FitLoss::L1 => (
                err.iter().map(|e| e.abs()).sum::<f32>() * inv,
                err.iter().map(|e| sign(*e) * inv).collect(),
            ),
        };
        if config.intercept == Intercept::Fitted {
            // The batch's mean is taken off J as well: project it out.
            let mean = d_j.iter().sum::<f32>() * inv;
            d_j.iter_mut().for_each(|g| *g -= mean);
        }
        let mut grad = vec![0.0f32; out.len()];
        for (b, g) in d_j.iter().enumerate() {
            let row = b * w..(b + 1) * w;
            for (&p, &v) in self.pick[row.clone()].iter().zip(&self.valid[row]) {
                grad[p as usize] += v * g;
            }
        }
        let k = config.l1_weight * inv;
        let mut l1 = 0.0;
        for ((o, g), &c) in out
            .chunks(self.outputs)
            .zip(grad.chunks_mut(self.outputs))
            .zip(&self.counts)
        {
            l1 += c * o.iter().map(|v| v.abs()).sum::<f32>();
            for (g, v) in g.iter_mut().zip(o) {
                *g += k * c * sign(*v);
            }
        }
        (fit + k * l1, grad)
    }

    fn into_device(self, device: &Device) -> Batch {
        let [distinct, _] = self.x_dims;
        let [n, _] = self.valid_dims;
        let rows = self.pick.len();
        Batch {
            x: Tensor::from_data(TensorData::new(self.x, self.x_dims), device),
            pick: Tensor::from_data(TensorData::new(self.pick, [rows]), device),
            valid: Tensor::from_data(TensorData::new(self.valid, self.valid_dims), device),
            counts: Tensor::from_data(TensorData::new(self.counts, [distinct, 1]), device),
            y: Tensor::from_data(TensorData::new(self.y, [n, 1]), device),
            trajectories: n,
            outputs: self.outputs,
        }
    }
}

impl Batch {
    /// The aggregation loss of the network's outputs `[distinct, outputs]` for this batch.
    fn loss(&self, out: Tensor<2>, config: &TrainConfig) -> Tensor<1> {
        let [distinct, _] = out.dims();
        let flat: Tensor<1> = out.clone().reshape([distinct * self.outputs]);
        let [b, w] = self.valid.dims();
        let selected: Tensor<2> =
            flat.select(0, self.pick.clone()).reshape([b, w]) * self.valid.clone();
        let j = selected.sum_dim(1);
        let mut err = j - self.y.clone();
        if config.intercept == Intercept::Fitted {
            // The batch's best constant taken off: a shift of every J is free.
            err = err.clone() - err.mean_dim(0);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Trajectories of 2..=9 copies of one step, every label 90. `J = L s`
    /// cannot fit them all; padded to 10 steps, `J = L s + (10 - L) c`
    /// fits them with `s = c = 9`: the padding frees a per-step constant.
    #[test]
    fn padding_steps_free_a_per_step_constant() {
        let lengths: Vec<usize> = (0..64).map(|i| 2 + i % 8).collect();
        let data = |pad: bool| {
            let mut b = RowTableBuilder::new(2);
            let mut offsets = vec![0];
            for &l in &lengths {
                for _ in 0..l {
                    b.push(&[1.0f32, 0.5]);
                }
                offsets.push(offsets.last().copied().unwrap_or(0) + l);
            }
            let row = b.add(&[0.0, 0.0]);
            AggregationData {
                table: b.finish(),
                rows_per_step: 1,
                actions: 1,
                step_actions: vec![0; offsets.last().copied().unwrap_or(0)],
                offsets,
                labels: vec![90.0; lengths.len()],
                pad: pad.then_some(Pad { to: 10, row }),
            }
        };
        let config = TrainConfig {
            iterations: 1500,
            batch: 16,
            lr: 1e-2,
            lr_decay_at: 1000,
            lr_after: 1e-3,
            log_every: 100,
            ..TrainConfig::default()
        };
        let rmse = |pad: bool| {
            let model = Mlp::init(&[2, 8, 1], 0, &Device::flex().autodiff());
            let d = data(pad);
            d.validate().expect("valid");
            let (_, _, report) =
                fit_aggregation(model, &d, &config, 0, &mut |_, _| {}).expect("fits");
            report.fit_rmse
        };
        let (without, with) = (rmse(false), rmse(true));
        // Without: the best s leaves the short and long ones far off.
        assert!(without > 20.0, "without padding: {without}");
        assert!(with < 2.0, "with padding: {with}");
        // A sample longer than the padding is refused.
        let mut long = data(true);
        long.pad = Some(Pad { to: 5, row: 1 });
        assert!(long.validate().is_err());
    }

    /// A seeded share of trajectories is held out of training; the curve
    /// reports the fit on them, which a learnable label makes small.
    #[test]
    fn held_out_trajectories_measure_the_fit() {
        // Label = 10 x the number of "a" steps: learnable per step.
        let mut b = RowTableBuilder::new(2);
        let (mut offsets, mut labels) = (vec![0], vec![]);
        for i in 0..80usize {
            let (a, z) = (i % 5, i % 3 + 1);
            for k in 0..a + z {
                b.push(if k < a { &[1.0f32, 0.0] } else { &[0.0, 1.0] });
            }
            offsets.push(offsets.last().copied().unwrap_or(0) + a + z);
            labels.push(10.0 * a as f32);
        }
        let steps = offsets.last().copied().unwrap_or(0);
        let data = AggregationData {
            table: b.finish(),
            rows_per_step: 1,
            actions: 1,
            step_actions: vec![0; steps],
            offsets,
            labels,
            pad: None,
        };
        let (train, held) = data.holdout_split(0.25, 3);
        assert_eq!((train.len(), held.len()), (60, 20));
        assert_eq!(data.holdout_split(0.25, 3).1, held, "seeded");
        assert_ne!(data.holdout_split(0.25, 4).1, held);
        assert!(held.iter().all(|i| !train.contains(i)));
        // A subset scores its trajectories as the whole data does.
        let sub = data.subset(&held);
        sub.validate().expect("valid");
        let row_score = |r: &[f32]| 3.0 * r[0] - r[1];
        let outputs = |d: &AggregationData| -> Vec<f32> {
            (0..d.table.distinct())
                .map(|g| row_score(d.table.row(g)))
                .collect()
        };
        let all = data.trajectory_scores(&outputs(&data));
        let want: Vec<f32> = held.iter().map(|&i| all[i]).collect();
        assert_eq!(sub.trajectory_scores(&outputs(&sub)), want);
        let config = TrainConfig {
            iterations: 600,
            batch: 16,
            lr: 1e-2,
            log_every: 100,
            holdout: 0.25,
            ..TrainConfig::default()
        };
        let model = Mlp::init(&[2, 8, 1], 0, &Device::flex().autodiff());
        let (_, _, report) =
            fit_aggregation(model, &data, &config, 3, &mut |_, _| {}).expect("fits");
        assert_eq!(report.holdout_curve.len(), 6);
        let (first, last) = (report.holdout_curve[0].2, report.holdout_curve[5].2);
        assert!(
            last < 2.0 && last < first,
            "held-out RMSE {first} -> {last}"
        );
        let without = TrainConfig {
            holdout: 0.0,
            ..config
        };
        let model = Mlp::init(&[2, 8, 1], 0, &Device::flex().autodiff());
        let (_, _, r) = fit_aggregation(model, &data, &without, 3, &mut |_, _| {}).expect("fits");
        assert!(r.holdout_curve.is_empty());
    }

    /// The authors' Mario schedule: 1e-3, 1e-4 from iteration 1,000, 1e-5
    /// from 5,000; drops out of order are refused.
    #[test]
    fn later_drops_follow_the_first() {
        let c = TrainConfig {
            lr: 1e-3,
            lr_decay_at: 1000,
            lr_after: 1e-4,
            lr_later: vec![(5000, 1e-5)],
            ..TrainConfig::default()
        };
        c.validate().expect("valid");
        let at = |i| c.lr_at(i);
        assert_eq!(
            (at(0), at(999), at(1000), at(4999), at(5000), at(19_999)),
            (1e-3, 1e-3, 1e-4, 1e-4, 1e-5, 1e-5)
        );
        let early = TrainConfig {
            lr_later: vec![(500, 1e-5)],
            ..c.clone()
        };
        assert!(early.validate().is_err());
        let zero = TrainConfig {
            lr_later: vec![(6000, 0.0)],
            ..c
        };
        assert!(zero.validate().is_err());
    }
}
