//! Training the platformer's networks in burn: the scoring CNNs by the
//! aggregation loss, the dynamics CNN and behaviour cloning by supervised
//! losses. Each returns plain weights ([`super::net`]) for checkpoints and
//! the fast inference path.

use super::data::{CloneData, DynamicsData, ViewConfig, ViewKind, WHOLE, WHOLE_DIM};
use crate::aggregate::{AggregationData, TrainConfig, TrainReport, Trainer, fit_aggregation};
use crate::error::{Error, Result};
use crate::layer::to_vec;
use crate::platformer::net::{
    DynamicsCnnConfig, DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams,
};
use crate::platformer::net_grad::fit_aggregation_by_hand;
use crate::platformer::net_train::{DynamicsNet, ScoreNet};
use crate::supervised::{SupervisedConfig, SupervisedReport, fit};

use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use sap_envs::seed;

/// The scoring CNN for a view kind: the appendix's net on each sub-region, or
/// the same layers on the whole 36x36 view with one score per action and
/// `whole_hidden` units in its hidden layer (the appendix's 128 leaves it 6.7
/// times SAP's parameters; 18 matches them).
pub fn score_cnn_config(kind: ViewKind, view: ViewConfig, whole_hidden: usize) -> ScoreCnnConfig {
    let regions = ScoreCnnConfig {
        frames: view.frames,
        layout: view.layout,
        ..Default::default()
    };
    match kind {
        ViewKind::Regions => regions,
        ViewKind::Whole => ScoreCnnConfig {
            side: WHOLE,
            positions: 1,
            hidden: whole_hidden,
            layout: Default::default(),
            ..regions
        },
    }
}

/// Trains a scoring CNN with the aggregation loss; the label scale is folded
/// into the returned weights, so their outputs are in distance units.
pub fn train_score_cnn(
    data: &AggregationData<u8>,
    cnn: &ScoreCnnConfig,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoreCnnParams, TrainReport)> {
    if data.rows_per_step != cnn.positions || data.table.row_dim != cnn.input_len() {
        return Err(Error::data("the data was cut for another view"));
    }
    let mut init = ScoreCnnParams::init(cnn, seed::derive(seed, "scorer/init"));
    // A zero last layer starts every trajectory's sum at 0 rather than at a
    // random sum of hundreds of rows, which the fit would first have to undo.
    init.out.weight.fill(0.0);
    init.out.bias.fill(0.0);
    let (params, scale, report) = match config.trainer {
        Trainer::Burn => {
            let model = ScoreNet::new(&init, &Device::flex().autodiff());
            let (net, scale, report) = fit_aggregation(model, data, config, seed, progress)?;
            (net.export(cnn)?, scale, report)
        }
        Trainer::Hand => fit_aggregation_by_hand(&init, data, config, seed, progress)?,
    };
    Ok((params.scaled(scale), report))
}

fn gather_bytes(src: &[u8], width: usize, idx: &[usize]) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| {
            src[i * width..(i + 1) * width]
                .iter()
                .map(|&b| f32::from(b) / 255.0)
        })
        .collect()
}

fn gather(src: &[f32], width: usize, idx: &[usize]) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| src[i * width..(i + 1) * width].iter().copied())
        .collect()
}

/// `log(1 + e^z) - y z`, the logistic loss of logits `z` for labels `y`, stably.
fn logistic(z: Tensor<2>, y: Tensor<2>) -> Tensor<2> {
    z.clone().clamp_min(0.0) + z.clone().abs().neg().exp().add_scalar(1.0).log() - y * z
}

/// The dynamics network's tensors for examples `idx`.
fn dynamics_inputs(
    d: &DynamicsData,
    c: &DynamicsCnnConfig,
    idx: &[usize],
    device: &Device,
) -> [Tensor<2>; 5] {
    let n = idx.len();
    let t = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [n, w]), device);
    [
        t(gather_bytes(&d.crops, d.crop_len, idx), d.crop_len),
        t(gather(&d.actions, c.actions_len(), idx), c.actions_len()),
        t(gather(&d.shifts, c.shifts_len(), idx), c.shifts_len()),
        t(gather(&d.step, c.horizon, idx), c.horizon),
        t(gather(&d.target, 2, idx), 2),
    ]
}

/// Trains the dynamics CNN: squared error of the shift plus the logistic
/// loss of the done head. The held-out figures are the shift's RMSE in frame
/// pixels and the done head's accuracy.
pub fn train_dynamics(
    data: &DynamicsData,
    cnn: &DynamicsCnnConfig,
    config: &SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(DynamicsCnnParams, SupervisedReport)> {
    config.validate()?;
    if data.len() < 2 || data.crop_len != cnn.crop_len() {
        return Err(Error::data("the dynamics data does not fit the network"));
    }
    let start = std::time::Instant::now();
    let device = Device::flex().autodiff();
    let init = DynamicsCnnParams::init(cnn, seed::derive(seed, "dynamics/init"));
    let run = |m: &DynamicsNet, idx: &[usize], device: &Device| {
        let [crops, a, s, k, target] = dynamics_inputs(data, cnn, idx, device);
        let (shift, done) = m.forward(crops, a, s, k);
        let y = Tensor::<1>::from_data(
            TensorData::new(idx.iter().map(|&i| data.done[i]).collect(), [idx.len()]),
            device,
        )
        .reshape([idx.len(), 1]);
        (shift, done, target, y)
    };
    let train = config.split(data.len());
    let loss = |m: &DynamicsNet, idx: &[usize]| {
        let (shift, done, target, y) = run(m, idx, &device);
        let se = (shift - target).powi_scalar(2).sum_dim(1).mean();
        se + logistic(done, y).mean()
    };
    let model = DynamicsNet::new(&init, &device);
    let (net, final_loss, curve) = fit(
        model,
        train,
        config,
        seed::derive(seed, "dynamics/batches"),
        &loss,
        progress,
    );
    // Held-out figures, in chunks.
    let plain = Device::flex();
    let (mut se, mut right, mut n) = (0.0f64, 0usize, 0usize);
    // Mean done probability on examples that ended and on those that did not.
    let (mut p_end, mut n_end, mut p_on) = (0.0f64, 0usize, 0.0f64);
    let held: Vec<usize> = (train..data.len()).collect();
    for chunk in held.chunks(1024) {
        let (shift, done, target, y) = run(&net, chunk, &plain);
        let (shift, done, target, y) = (to_vec(shift)?, to_vec(done)?, to_vec(target)?, to_vec(y)?);
        for (p, q) in shift.iter().zip(&target) {
            se += f64::from((p - q) * crate::platformer::net::SHIFT_SCALE).powi(2);
        }
        right += done
            .iter()
            .zip(&y)
            .filter(|(z, y)| (**z > 0.0) == (**y > 0.5))
            .count();
        for (z, y) in done.iter().zip(&y) {
            let p = 1.0 / (1.0 + f64::from(-z).exp());
            if *y > 0.5 {
                p_end += p;
                n_end += 1;
            } else {
                p_on += p;
            }
        }
        n += chunk.len();
    }
    let params = net.export(cnn)?;
    let holdout = serde_json::json!({
        "examples": n,
        "shift_rmse_px": if n > 0 { (se / (2 * n) as f64).sqrt() } else { 0.0 },
        "done_accuracy": if n > 0 { right as f64 / n as f64 } else { 0.0 },
        "done_share": n_end as f64 / n.max(1) as f64,
        "done_p_when_ended": p_end / n_end.max(1) as f64,
        "done_p_otherwise": p_on / (n - n_end).max(1) as f64,
    });
    Ok((
        params,
        SupervisedReport {
            iterations: config.iterations,
            final_loss,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout,
        },
    ))
}

/// Behaviour cloning: the whole-view CNN's five outputs as action logits,
/// cross-entropy against the applied actions. The held-out figure is the
/// share of examples whose most likely action is the one taken.
pub fn train_clone(
    data: &CloneData,
    config: &SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoreCnnParams, SupervisedReport)> {
    config.validate()?;
    let cnn = score_cnn_config(ViewKind::Whole, ViewConfig::PAPER, 128);
    let n_all = data.actions.len();
    if n_all < 2 || data.views.len() != n_all * WHOLE_DIM {
        return Err(Error::data("behaviour cloning needs at least two examples"));
    }
    let start = std::time::Instant::now();
    let device = Device::flex().autodiff();
    let init = ScoreCnnParams::init(&cnn, seed::derive(seed, "bc/init"));
    let actions = cnn.actions;
    let run = |m: &ScoreNet, idx: &[usize], device: &Device| {
        let n = idx.len();
        let x = Tensor::<2>::from_data(
            TensorData::new(gather_bytes(&data.views, WHOLE_DIM, idx), [n, WHOLE_DIM]),
            device,
        );
        let mut hot = vec![0.0f32; n * actions];
        for (r, &i) in idx.iter().enumerate() {
            hot[r * actions + usize::from(data.actions[i]).min(actions - 1)] = 1.0;
        }
        let hot = Tensor::<2>::from_data(TensorData::new(hot, [n, actions]), device);
        (m.forward(x), hot)
    };
    let train = config.split(n_all);
    let loss = |m: &ScoreNet, idx: &[usize]| {
        let (logits, hot) = run(m, idx, &device);
        (log_softmax(logits, 1) * hot).sum_dim(1).mean().neg()
    };
    let model = ScoreNet::new(&init, &device);
    let (net, final_loss, curve) = fit(
        model,
        train,
        config,
        seed::derive(seed, "bc/batches"),
        &loss,
        progress,
    );
    let plain = Device::flex();
    let (mut right, mut n) = (0usize, 0usize);
    let held: Vec<usize> = (train..n_all).collect();
    for chunk in held.chunks(1024) {
        let (logits, _) = run(&net, chunk, &plain);
        let logits = to_vec(logits)?;
        for (row, &i) in logits.chunks(actions).zip(chunk) {
            let best = crate::platformer::planner::greedy_actions(row, actions)[0];
            right += usize::from(best == data.actions[i]);
        }
        n += chunk.len();
    }
    Ok((
        net.export(&cnn)?,
        SupervisedReport {
            iterations: config.iterations,
            final_loss,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout: serde_json::json!({
                "examples": n,
                "accuracy": if n > 0 { right as f64 / n as f64 } else { 0.0 },
            }),
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::Intercept;
    use crate::platformer::net_infer::FastScorer;
    use crate::rows::RowTableBuilder;
    use rand::Rng as _;

    /// Sub-region `k` of a synthetic world: a bright square at one of four
    /// places, each with a known reward.
    fn pattern(k: usize) -> Vec<u8> {
        let mut img = vec![0u8; 4 * 144];
        let (x0, y0) = [(0, 0), (6, 0), (0, 6), (6, 6)][k];
        for c in 0..4 {
            for y in y0..y0 + 6 {
                for x in x0..x0 + 6 {
                    img[c * 144 + y * 12 + x] = 200;
                }
            }
        }
        img
    }

    const REWARD: [f32; 4] = [3.0, -2.0, 0.0, 1.0];

    /// 400 trajectories of 3-11 steps of random patterns, labelled with their
    /// rewards' sum plus `bonus`; with `start`, every trajectory's first step
    /// shows pattern 0 in all eight sub-regions and later steps never do, as
    /// every episode of a level begins in the same place.
    fn synthetic(start: bool, bonus: f32) -> AggregationData<u8> {
        let mut rng = seed::rng(11);
        let mut b = RowTableBuilder::new(4 * 144);
        let (mut offsets, mut labels, mut actions) = (vec![0], vec![], vec![]);
        let mut steps = 0;
        for _ in 0..400 {
            let len = rng.random_range(3..12);
            let mut total = bonus;
            for j in 0..len {
                for _ in 0..8 {
                    let k = match (start, j) {
                        (true, 0) => 0,
                        (true, _) => rng.random_range(1..4),
                        (false, _) => rng.random_range(0..4),
                    };
                    if !start || j > 0 {
                        total += REWARD[k];
                    }
                    b.push(&pattern(k));
                }
                actions.push(rng.random_range(0..5u16));
            }
            steps += len;
            offsets.push(steps);
            labels.push(total);
        }
        AggregationData {
            table: b.finish(),
            rows_per_step: 8,
            actions: 5,
            step_actions: actions,
            offsets,
            labels,
            pad: None,
        }
    }

    fn synthetic_config(intercept: Intercept) -> TrainConfig {
        TrainConfig {
            iterations: 1500,
            batch: 32,
            lr: 3e-3,
            lr_decay_at: 1000,
            lr_after: 3e-4,
            lr_later: vec![],
            l1_weight: 0.0,
            intercept,
            log_every: 100,
            ..Default::default()
        }
    }

    /// The mean of pattern `k`'s score-matrix entries.
    fn learned(params: &ScoreCnnParams, k: usize) -> f32 {
        let mut net = FastScorer::new(params);
        let mut out = Vec::new();
        let x: Vec<f32> = pattern(k).iter().map(|&v| f32::from(v) / 255.0).collect();
        net.forward(&x, 1, &mut out);
        out.iter().sum::<f32>() / out.len() as f32
    }

    #[test]
    fn the_aggregation_loss_recovers_a_known_per_region_reward() {
        let data = synthetic(false, 0.0);
        assert_eq!(data.table.distinct(), 4, "rows are stored once");
        for trainer in [Trainer::Burn, Trainer::Hand] {
            let config = TrainConfig {
                trainer,
                ..synthetic_config(Intercept::None)
            };
            let (params, report) = train_score_cnn(
                &data,
                &score_cnn_config(ViewKind::Regions, ViewConfig::PAPER, 128),
                &config,
                5,
                &mut |_, _| {},
            )
            .expect("trains");
            assert!(
                report.fit_rmse < 0.5,
                "{trainer:?}: fit RMSE {}",
                report.fit_rmse
            );
            // Every (action, position) entry of every pattern's score matrix is its reward.
            for (k, &r) in REWARD.iter().enumerate() {
                let mean = learned(&params, k);
                assert!(
                    (mean - r).abs() < 0.25,
                    "{trainer:?} pattern {k}: learned {mean}, reward {r}"
                );
            }
        }
    }

    /// A constant in every label (the Mario labels' mean future, say) lands
    /// on the one step all trajectories share, their start, unless the fit
    /// takes a constant of its own.
    #[test]
    fn a_fitted_intercept_keeps_the_shared_start_from_carrying_a_constant() {
        let bonus = 40.0;
        let data = synthetic(true, bonus);
        for (intercept, start) in [(Intercept::None, bonus / 8.0), (Intercept::Fitted, 0.0)] {
            let config = synthetic_config(intercept);
            let (params, report) = train_score_cnn(
                &data,
                &score_cnn_config(ViewKind::Regions, ViewConfig::PAPER, 128),
                &config,
                5,
                &mut |_, _| {},
            )
            .expect("trains");
            assert!(
                report.fit_rmse < 0.5,
                "{intercept:?}: fit RMSE {}",
                report.fit_rmse
            );
            let got = learned(&params, 0);
            assert!(
                (got - start).abs() < 0.5,
                "{intercept:?}: the start scores {got}, expected {start}"
            );
            // Pattern 0 is the start, checked just above; the others keep their rewards.
            for (k, &r) in REWARD.iter().enumerate().skip(1) {
                let mean = learned(&params, k);
                assert!(
                    (mean - r).abs() < 0.25,
                    "{intercept:?}: pattern {k} learned {mean}, reward {r}"
                );
            }
        }
    }
}
