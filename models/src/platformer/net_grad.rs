//! The scoring CNN's training step written out: the forward pass keeping
//! its activations, the backward pass and Adam, on plain slices with
//! ndarray's matrix products and the batch split over two threads. At these
//! sizes burn's autodiff spends most of a step on per-operation overhead
//! (docs/performance.md); the gradients and the Adam update here are the
//! same as burn's (tests check both), so `[scorer] trainer` picks either.

use super::net::{ScoreCnnConfig, ScoreCnnParams};
use super::net_infer::FastScorer;
use crate::aggregate::{
    AggregationData, AggregationNet, HostBatch, Prepare, TrainConfig, TrainReport, aggregation_loop,
};
use crate::error::Result;
use crate::im2col::patch_index;
use crate::layer::{ConvParams, LayerParams, channels_last_rows};
use crate::rows::{RowTable, RowValue};
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2};

/// `c = beta * c + op(a) * op(b)` on row-major slices: `op(a)` is `[m, k]`
/// (stored `[k, m]` when `ta`), `op(b)` is `[k, n]` (stored `[n, k]` when `tb`).
fn gemm(
    a: (&[f32], bool),
    b: (&[f32], bool),
    (m, k, n): (usize, usize, usize),
    beta: f32,
    c: &mut [f32],
) {
    if m == 0 || n == 0 {
        return;
    }
    let (a, b) = (view(a.0, a.1, m, k), view(b.0, b.1, k, n));
    let mut c = ArrayViewMut2::from_shape((m, n), &mut c[..m * n]).expect("slice holds the matrix");
    general_mat_mul(1.0, &a, &b, beta, &mut c);
}

/// `x` as an `[rows, cols]` matrix, or as the transpose of a stored `[cols, rows]` one.
fn view(x: &[f32], t: bool, rows: usize, cols: usize) -> ArrayView2<'_, f32> {
    let shape = if t { (cols, rows) } else { (rows, cols) };
    let v = ArrayView2::from_shape(shape, &x[..rows * cols]).expect("slice holds the matrix");
    if t { v.reversed_axes() } else { v }
}

/// Adds `bias` to every row of `x` (`[rows, bias.len()]`), then applies ReLU if asked.
fn add_bias(x: &mut [f32], bias: &[f32], relu: bool) {
    for row in x.chunks_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
            if relu && *v < 0.0 {
                *v = 0.0;
            }
        }
    }
}

/// Column sums of `x` (`[rows, out.len()]`) into `out`.
fn column_sums(x: &[f32], out: &mut [f32]) {
    out.fill(0.0);
    for row in x.chunks(out.len()) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// Zeroes the gradient where the ReLU was off.
fn relu_back(grad: &mut [f32], activation: &[f32]) {
    for (g, &h) in grad.iter_mut().zip(activation) {
        if h <= 0.0 {
            *g = 0.0;
        }
    }
}

/// The parameters in training layout: `[w1, b1, w2, b2, wf, bf, wo, bo]`,
/// each weight a `[d_in, d_out]` matrix over pixel-major inputs.
pub type Tensors = [Vec<f32>; 8];

/// The shapes one network's pass needs.
#[derive(Debug, Clone, Copy)]
struct Dims {
    c: usize,
    a: usize,
    b: usize,
    o1: usize,
    o2: usize,
    hidden: usize,
    outputs: usize,
}

impl Dims {
    fn of(c: &ScoreCnnConfig) -> Self {
        let [_, o1, o2] = c.sides();
        Dims {
            c: c.in_channels,
            a: c.channels[0],
            b: c.channels[1],
            o1,
            o2,
            hidden: c.hidden,
            outputs: c.outputs(),
        }
    }

    /// Numbers per input row: the first layer's patches.
    fn row_len(&self) -> usize {
        self.o1 * self.o1 * 9 * self.c
    }

    fn flat(&self) -> usize {
        self.o2 * self.o2 * self.b
    }
}

/// One slice of a batch's activations, kept for its backward pass.
#[derive(Debug, Default)]
struct Pass {
    h1: Vec<f32>,
    p2: Vec<f32>,
    h2: Vec<f32>,
    h3: Vec<f32>,
    out: Vec<f32>,
}

/// A batch's loss of the network's outputs and its gradient with respect to them.
pub type LossFn<'a> = dyn FnMut(&[f32]) -> (f32, Vec<f32>) + 'a;

/// The scoring CNN with its Adam state.
#[derive(Debug, Clone)]
pub struct ScoreGrad {
    config: ScoreCnnConfig,
    dims: Dims,
    /// The second conv's input position per tap (`None`: its zero padding).
    taps2: Vec<Option<usize>>,
    pub params: Tensors,
    moment_1: Tensors,
    moment_2: Tensors,
    time: i32,
}

/// burn's Adam (`AdamConfig::new()`): betas 0.9 and 0.999, epsilon 1e-5.
const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-5;

impl ScoreGrad {
    pub fn new(p: &ScoreCnnParams) -> Self {
        let dims = Dims::of(&p.config);
        let plane = dims.o2 * dims.o2;
        let params: Tensors = [
            p.c1.tap_major(),
            p.c1.bias.clone(),
            p.c2.tap_major(),
            p.c2.bias.clone(),
            channels_last_rows(&p.fc.weight, dims.b, plane, dims.hidden, false),
            p.fc.bias.clone(),
            p.out.weight.clone(),
            p.out.bias.clone(),
        ];
        let zeros = params.clone().map(|t| vec![0.0; t.len()]);
        ScoreGrad {
            config: p.config.clone(),
            dims,
            taps2: patch_index(dims.o1)
                .into_iter()
                .map(|t| usize::try_from(t).ok().filter(|&q| q < dims.o1 * dims.o1))
                .collect(),
            params,
            moment_1: zeros.clone(),
            moment_2: zeros,
            time: 0,
        }
    }

    pub fn export(&self) -> Result<ScoreCnnParams> {
        let d = self.dims;
        let t = &self.params;
        let p = ScoreCnnParams {
            config: self.config.clone(),
            c1: ConvParams::from_tap_major(&t[0], &t[1], d.c),
            c2: ConvParams::from_tap_major(&t[2], &t[3], d.a),
            fc: LayerParams {
                d_input: d.flat(),
                d_output: d.hidden,
                weight: channels_last_rows(&t[4], d.b, d.o2 * d.o2, d.hidden, true),
                bias: t[5].clone(),
            },
            out: LayerParams {
                d_input: d.hidden,
                d_output: d.outputs,
                weight: t[6].clone(),
                bias: t[7].clone(),
            },
        };
        p.validate()?;
        Ok(p)
    }

    pub fn in_channels(&self) -> usize {
        self.dims.c
    }

    /// Numbers per input row (the first layer's patches, [`crate::aggregate::Prepare`]).
    pub fn row_len(&self) -> usize {
        self.dims.row_len()
    }

    /// The outputs of `n` rows of first-layer patches: the forward pass alone.
    #[cfg(test)]
    pub(crate) fn forward(&self, x: &[f32], n: usize) -> Vec<f32> {
        let mut s = Pass::default();
        self.forward_part(x, n, &mut s);
        s.out
    }

    fn forward_part(&self, x: &[f32], n: usize, s: &mut Pass) {
        let (d, t) = (self.dims, &self.params);
        let (p1, p2) = (d.o1 * d.o1, d.o2 * d.o2);
        s.h1.resize(n * p1 * d.a, 0.0);
        gemm(
            (x, false),
            (&t[0], false),
            (n * p1, 9 * d.c, d.a),
            0.0,
            &mut s.h1,
        );
        add_bias(&mut s.h1, &t[1], true);
        s.p2.resize(n * p2 * 9 * d.a, 0.0);
        for (r, patch) in s.p2.chunks_mut(p2 * 9 * d.a).enumerate() {
            let h1 = &s.h1[r * p1 * d.a..(r + 1) * p1 * d.a];
            for (dst, tap) in patch.chunks_mut(d.a).zip(&self.taps2) {
                match tap {
                    Some(q) => dst.copy_from_slice(&h1[q * d.a..(q + 1) * d.a]),
                    None => dst.fill(0.0),
                }
            }
        }
        s.h2.resize(n * p2 * d.b, 0.0);
        gemm(
            (&s.p2, false),
            (&t[2], false),
            (n * p2, 9 * d.a, d.b),
            0.0,
            &mut s.h2,
        );
        add_bias(&mut s.h2, &t[3], true);
        s.h3.resize(n * d.hidden, 0.0);
        gemm(
            (&s.h2, false),
            (&t[4], false),
            (n, d.flat(), d.hidden),
            0.0,
            &mut s.h3,
        );
        add_bias(&mut s.h3, &t[5], true);
        s.out.resize(n * d.outputs, 0.0);
        gemm(
            (&s.h3, false),
            (&t[6], false),
            (n, d.hidden, d.outputs),
            0.0,
            &mut s.out,
        );
        add_bias(&mut s.out, &t[7], false);
    }

    /// The weight gradients of one slice from its output gradients `dout`.
    fn backward_part(&self, x: &[f32], n: usize, s: &Pass, dout: &[f32]) -> Tensors {
        let (d, t) = (self.dims, &self.params);
        let (p1, p2) = (d.o1 * d.o1, d.o2 * d.o2);
        let mut g: Tensors = t.clone().map(|v| vec![0.0; v.len()]);
        gemm(
            (&s.h3, true),
            (dout, false),
            (d.hidden, n, d.outputs),
            0.0,
            &mut g[6],
        );
        column_sums(dout, &mut g[7]);
        let mut dh3 = vec![0.0; n * d.hidden];
        gemm(
            (dout, false),
            (&t[6], true),
            (n, d.outputs, d.hidden),
            0.0,
            &mut dh3,
        );
        relu_back(&mut dh3, &s.h3);
        gemm(
            (&s.h2, true),
            (&dh3, false),
            (d.flat(), n, d.hidden),
            0.0,
            &mut g[4],
        );
        column_sums(&dh3, &mut g[5]);
        let mut dh2 = vec![0.0; n * d.flat()];
        gemm(
            (&dh3, false),
            (&t[4], true),
            (n, d.hidden, d.flat()),
            0.0,
            &mut dh2,
        );
        relu_back(&mut dh2, &s.h2);
        gemm(
            (&s.p2, true),
            (&dh2, false),
            (9 * d.a, n * p2, d.b),
            0.0,
            &mut g[2],
        );
        column_sums(&dh2, &mut g[3]);
        let mut dp2 = vec![0.0; n * p2 * 9 * d.a];
        gemm(
            (&dh2, false),
            (&t[2], true),
            (n * p2, d.b, 9 * d.a),
            0.0,
            &mut dp2,
        );
        let mut dh1 = vec![0.0; n * p1 * d.a];
        for (r, patch) in dp2.chunks(p2 * 9 * d.a).enumerate() {
            let dst = &mut dh1[r * p1 * d.a..(r + 1) * p1 * d.a];
            for (src, tap) in patch.chunks(d.a).zip(&self.taps2) {
                if let Some(q) = tap {
                    for (o, v) in dst[q * d.a..(q + 1) * d.a].iter_mut().zip(src) {
                        *o += v;
                    }
                }
            }
        }
        relu_back(&mut dh1, &s.h1);
        gemm(
            (x, true),
            (&dh1, false),
            (9 * d.c, n * p1, d.a),
            0.0,
            &mut g[0],
        );
        column_sums(&dh1, &mut g[1]);
        g
    }

    /// One step: the outputs of `n` rows (`[n, outputs]`), then
    /// `loss(outputs) -> (loss, d loss / d outputs)`, the gradients and an
    /// Adam update at `lr`. Returns the loss. The rows are split between
    /// this thread and one more.
    pub fn step(&mut self, x: &[f32], n: usize, lr: f64, loss: &mut LossFn<'_>) -> f32 {
        let (len, k) = (self.row_len(), self.dims.outputs);
        let half = n.div_ceil(2);
        let (xa, xb) = x[..n * len].split_at(half * len);
        let (na, nb) = (half, n - half);
        let (mut sa, mut sb) = (Pass::default(), Pass::default());
        std::thread::scope(|scope| {
            let other = scope.spawn(|| self.forward_part(xb, nb, &mut sb));
            self.forward_part(xa, na, &mut sa);
            other
                .join()
                .unwrap_or_else(|e| std::panic::resume_unwind(e));
        });
        let mut out = std::mem::take(&mut sa.out);
        out.extend_from_slice(&sb.out);
        let (value, dout) = loss(&out);
        let (da, db) = dout.split_at(na * k);
        let (mut ga, gb) = std::thread::scope(|scope| {
            let other = scope.spawn(|| self.backward_part(xb, nb, &sb, db));
            let ga = self.backward_part(xa, na, &sa, da);
            (
                ga,
                other
                    .join()
                    .unwrap_or_else(|e| std::panic::resume_unwind(e)),
            )
        });
        for (a, b) in ga.iter_mut().zip(&gb) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.adam(&ga, lr as f32);
        value
    }

    /// burn's Adam update (see `burn-optim`'s `adam.rs`).
    fn adam(&mut self, grads: &Tensors, lr: f32) {
        self.time += 1;
        let bc2 = (1.0 - BETA_2.powi(self.time)).sqrt();
        let factor = bc2 / (1.0 - BETA_1.powi(self.time));
        for (((p, m), v), g) in self
            .params
            .iter_mut()
            .zip(&mut self.moment_1)
            .zip(&mut self.moment_2)
            .zip(grads)
        {
            for i in 0..p.len() {
                m[i] = m[i] * BETA_1 + g[i] * (1.0 - BETA_1);
                v[i] = v[i] * BETA_2 + g[i] * g[i] * (1.0 - BETA_2);
                p[i] -= lr * (m[i] * factor) / (v[i].sqrt() + EPSILON * bc2);
            }
        }
    }
}

impl AggregationNet for ScoreGrad {
    fn prepare(&self) -> Prepare {
        Prepare::Patches {
            channels: self.in_channels(),
        }
    }

    fn step(&mut self, mut host: HostBatch, config: &TrainConfig, lr: f64, _: bool) -> Option<f32> {
        let n = host.x_dims[0];
        let x = std::mem::take(&mut host.x);
        Some(ScoreGrad::step(self, &x, n, lr, &mut |out| {
            host.loss(out, config)
        }))
    }

    fn outputs<T: RowValue>(&self, table: &RowTable<T>) -> Result<Vec<f32>> {
        let params = self.export()?;
        let mut net = FastScorer::new(&params);
        const CHUNK: usize = 4096;
        let (mut x, mut out, mut all) = (Vec::new(), Vec::new(), Vec::new());
        for start in (0..table.distinct()).step_by(CHUNK) {
            let n = CHUNK.min(table.distinct() - start);
            x.clear();
            for g in start..start + n {
                x.extend(table.row(g).iter().map(|v| v.value()));
            }
            net.forward(&x, n, &mut out);
            all.extend_from_slice(&out);
        }
        Ok(all)
    }
}

/// [`crate::aggregate::fit_aggregation`] for the scoring CNN by its hand-written step.
pub fn fit_aggregation_by_hand<T: RowValue>(
    init: &ScoreCnnParams,
    data: &AggregationData<T>,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoreCnnParams, f32, TrainReport)> {
    let mut net = crate::platformer::net_grad::ScoreGrad::new(init);
    let (scale, report) = aggregation_loop(&mut net, data, config, seed, progress)?;
    Ok((net.export()?, scale, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::{
        AggregationData, FitLoss, Intercept, Pad, TrainConfig, fit_aggregation,
    };
    use crate::platformer::net_grad::fit_aggregation_by_hand;
    use crate::platformer::net_train::ScoreNet;
    use crate::rows::RowTableBuilder;
    use burn::prelude::*;
    use rand::Rng as _;

    fn data(seed: u64, pad: bool) -> AggregationData {
        let mut rng = sap_envs::seed::rng(seed);
        let mut b = RowTableBuilder::new(4 * 144);
        let pool: Vec<Vec<f32>> = (0..40)
            .map(|_| (0..4 * 144).map(|_| rng.random_range(0.0..1.0)).collect())
            .collect();
        let (mut offsets, mut labels, mut actions) = (vec![0], vec![], vec![]);
        for _ in 0..12 {
            let len = rng.random_range(1..7);
            for _ in 0..len * 8 {
                b.push(&pool[rng.random_range(0..pool.len())]);
            }
            actions.extend((0..len).map(|_| rng.random_range(0..5u16)));
            offsets.push(actions.len());
            labels.push(rng.random_range(-200.0..900.0));
        }
        let row = b.add(&vec![0.0; 4 * 144]);
        AggregationData {
            table: b.finish(),
            rows_per_step: 8,
            actions: 5,
            step_actions: actions,
            offsets,
            labels,
            pad: pad.then_some(Pad { to: 8, row }),
        }
    }

    /// A few Adam steps by hand land on burn's weights, for every loss,
    /// intercept and the entry penalty, with and without padding steps.
    #[test]
    fn hand_steps_follow_burns_autodiff() {
        let init = ScoreCnnParams::init(&ScoreCnnConfig::default(), 7);
        for (loss, intercept, l1_weight, pad) in [
            (FitLoss::L2, Intercept::None, 0.0, false),
            (FitLoss::L1, Intercept::None, 2e-2, true),
            (FitLoss::L2, Intercept::Fitted, 1e-2, true),
            (FitLoss::L1, Intercept::Fitted, 0.0, false),
        ] {
            let config = TrainConfig {
                iterations: 4,
                batch: 5,
                lr: 1e-3,
                l1_weight,
                loss,
                intercept,
                log_every: 1,
                ..TrainConfig::default()
            };
            let d = data(3, pad);
            let burn = ScoreNet::new(&init, &Device::flex().autodiff());
            let (burn, _, rb) =
                fit_aggregation(burn, &d, &config, 5, &mut |_, _| {}).expect("burn");
            let burn = burn.export(&init.config).expect("export");
            let (hand, _, rh) =
                fit_aggregation_by_hand(&init, &d, &config, 5, &mut |_, _| {}).expect("hand");
            for ((i, b), h) in rb.curve.iter().zip(&rh.curve) {
                assert!(
                    (b - h.1).abs() <= 1e-4 * b.abs().max(1.0),
                    "{loss:?} loss at {i}: {b} vs {}",
                    h.1
                );
            }
            let flat = |p: &ScoreCnnParams| -> Vec<f32> {
                [&p.c1.weight, &p.c1.bias, &p.c2.weight, &p.c2.bias]
                    .into_iter()
                    .chain([&p.fc.weight, &p.fc.bias, &p.out.weight, &p.out.bias])
                    .flatten()
                    .copied()
                    .collect()
            };
            let (b, h, start) = (flat(&burn), flat(&hand), flat(&init));
            let moved = b.iter().zip(&start).filter(|(x, y)| x != y).count();
            assert!(moved > b.len() / 2, "training moved the weights");
            let worst = b
                .iter()
                .zip(&h)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max);
            assert!(
                worst < 2e-6,
                "{loss:?} {intercept:?}: weights differ by {worst}"
            );
        }
    }

    #[test]
    fn layouts_round_trip() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 2);
        assert_eq!(ScoreGrad::new(&p).export().expect("valid"), p);
    }
}
