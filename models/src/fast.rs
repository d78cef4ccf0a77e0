//! Inference of the Mario networks without a tensor library: im2col and one
//! GEMM per layer (ndarray's `general_mat_mul`, i.e. matrixmultiply), into
//! buffers that are reused call after call.
//!
//! burn trains and stores the weights; planning calls these small networks
//! thousands of times per decision on a few hundred inputs each, where a
//! tensor library's per-operation overhead dominates the arithmetic. Loaded
//! from the same [`ScoreCnnParams`]/[`DynamicsCnnParams`], the results equal
//! burn's forward pass to rounding (tests below).

use crate::cnn::{ConvParams, DynamicsCnnParams, ScoreCnnParams, conv_out};
use crate::mlp::LayerParams;
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2};

/// Inputs per batch through the layers: small enough that im2col buffers stay in cache.
const CHUNK: usize = 64;

/// A 3x3, stride-2, padding-1 convolution with weights as `[c_in * 9, c_out]`.
#[derive(Debug, Clone)]
struct Conv {
    c_in: usize,
    c_out: usize,
    /// Rows `c * 9 + tap`, for channels-first inputs.
    w: Vec<f32>,
    /// Rows `tap * c_in + c`, for channels-last inputs: their patches are then
    /// nine contiguous copies.
    w_tap: Vec<f32>,
    bias: Vec<f32>,
}

impl Conv {
    fn new(p: &ConvParams) -> Self {
        let k = p.c_in * 9;
        let mut w = vec![0.0; k * p.c_out];
        let mut w_tap = vec![0.0; k * p.c_out];
        for o in 0..p.c_out {
            for c in 0..p.c_in {
                for tap in 0..9 {
                    let v = p.weight[o * k + c * 9 + tap];
                    w[(c * 9 + tap) * p.c_out + o] = v;
                    w_tap[(tap * p.c_in + c) * p.c_out + o] = v;
                }
            }
        }
        Conv {
            c_in: p.c_in,
            c_out: p.c_out,
            w,
            w_tap,
            bias: p.bias.clone(),
        }
    }

    /// `n` images of `side x side`, channels first (`chw`) or last, to `n`
    /// channels-last outputs of `conv_out(side)` squared, with ReLU.
    fn forward(
        &self,
        input: &[f32],
        n: usize,
        side: usize,
        chw: bool,
        cols: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) {
        let (c_in, so) = (self.c_in, conv_out(side));
        let k = c_in * 9;
        let rows = n * so * so;
        cols.clear();
        cols.resize(rows * k, 0.0);
        let plane = side * side;
        for img in 0..n {
            let base = img * plane * c_in;
            for i in 0..so {
                for j in 0..so {
                    let row = &mut cols[((img * so + i) * so + j) * k..][..k];
                    for ky in 0..3 {
                        let y = (2 * i + ky) as isize - 1;
                        if y < 0 || y >= side as isize {
                            continue;
                        }
                        for kx in 0..3 {
                            let x = (2 * j + kx) as isize - 1;
                            if x < 0 || x >= side as isize {
                                continue;
                            }
                            let (y, x) = (y as usize, x as usize);
                            if chw {
                                for c in 0..c_in {
                                    row[c * 9 + ky * 3 + kx] =
                                        input[base + c * plane + y * side + x];
                                }
                            } else {
                                let at = base + (y * side + x) * c_in;
                                row[(ky * 3 + kx) * c_in..][..c_in]
                                    .copy_from_slice(&input[at..at + c_in]);
                            }
                        }
                    }
                }
            }
        }
        let w = if chw { &self.w } else { &self.w_tap };
        matmul_bias_relu(cols, rows, k, w, self.c_out, &self.bias, true, out);
    }
}

/// `out = relu?(a [m, k] * b [k, n] + bias)`.
#[allow(clippy::too_many_arguments)]
fn matmul_bias_relu(
    a: &[f32],
    m: usize,
    k: usize,
    b: &[f32],
    n: usize,
    bias: &[f32],
    relu: bool,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.resize(m * n, 0.0);
    for row in out.chunks_mut(n) {
        row.copy_from_slice(bias);
    }
    if m == 0 {
        return;
    }
    let (Ok(a), Ok(b), Ok(mut c)) = (
        ArrayView2::from_shape((m, k), &a[..m * k]),
        ArrayView2::from_shape((k, n), &b[..k * n]),
        ArrayViewMut2::from_shape((m, n), &mut out[..]),
    ) else {
        return;
    };
    general_mat_mul(1.0, &a, &b, 1.0, &mut c);
    if relu {
        for v in out.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

#[derive(Debug, Clone)]
struct Dense {
    d_in: usize,
    d_out: usize,
    w: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    fn new(p: &LayerParams) -> Self {
        Dense {
            d_in: p.d_input,
            d_out: p.d_output,
            w: p.weight.clone(),
            bias: p.bias.clone(),
        }
    }

    /// Reorders the input rows from channels-first flattening (`c, y, x`) to
    /// channels-last (`y, x, c`), as the convs here leave their outputs.
    fn from_chw(p: &LayerParams, channels: usize, side: usize) -> Self {
        let mut d = Self::new(p);
        let plane = side * side;
        for c in 0..channels {
            for s in 0..plane {
                let (from, to) = (c * plane + s, s * channels + c);
                d.w[to * d.d_out..(to + 1) * d.d_out]
                    .copy_from_slice(&p.weight[from * d.d_out..(from + 1) * d.d_out]);
            }
        }
        d
    }

    fn forward(&self, x: &[f32], n: usize, relu: bool, out: &mut Vec<f32>) {
        matmul_bias_relu(x, n, self.d_in, &self.w, self.d_out, &self.bias, relu, out);
    }
}

/// The scoring CNN for inference.
#[derive(Debug, Clone)]
pub struct FastScorer {
    c1: Conv,
    c2: Conv,
    fc: Dense,
    out: Dense,
    side: usize,
    /// The first layer's weights `[c_in * 9, 4 * c_out]` for [`GridMaps`]:
    /// all taps, then only the top row's, the left column's, the corner's.
    parts: Vec<f32>,
    parts_bias: Vec<f32>,
    buf: [Vec<f32>; 4],
}

impl FastScorer {
    pub fn new(p: &ScoreCnnParams) -> Self {
        let s2 = conv_out(conv_out(p.config.side));
        let c1 = Conv::new(&p.c1);
        let taps: [&[usize]; 4] = [&[0, 1, 2, 3, 4, 5, 6, 7, 8], &[0, 1, 2], &[0, 3, 6], &[0]];
        let (k9, oc) = (c1.c_in * 9, c1.c_out);
        let mut parts = vec![0.0; k9 * 4 * oc];
        for (part, taps) in taps.iter().enumerate() {
            for c in 0..c1.c_in {
                for &tap in *taps {
                    let row = c * 9 + tap;
                    parts[row * 4 * oc + part * oc..][..oc]
                        .copy_from_slice(&c1.w[row * oc..(row + 1) * oc]);
                }
            }
        }
        let mut parts_bias = vec![0.0; 4 * oc];
        parts_bias[..oc].copy_from_slice(&c1.bias);
        FastScorer {
            parts,
            parts_bias,
            c1,
            c2: Conv::new(&p.c2),
            fc: Dense::from_chw(&p.fc, p.c2.c_out, s2),
            out: Dense::new(&p.out),
            side: p.config.side,
            buf: Default::default(),
        }
    }

    pub fn outputs(&self) -> usize {
        self.out.d_out
    }

    /// `n` sub-regions `[4, 12, 12]` (channels first) to `n x outputs` scores in `out`.
    pub fn forward(&mut self, x: &[f32], n: usize, out: &mut Vec<f32>) {
        let len = self.c1.c_in * self.side * self.side;
        let w = self.outputs();
        out.clear();
        out.reserve(n * w);
        let [cols, a, b, o] = &mut self.buf;
        // In chunks, so each layer's buffers stay in cache.
        for start in (0..n).step_by(CHUNK) {
            let m = CHUNK.min(n - start);
            let x = &x[start * len..(start + m) * len];
            self.c1.forward(x, m, self.side, true, cols, a);
            self.c2.forward(a, m, conv_out(self.side), false, cols, b);
            self.fc.forward(b, m, true, a);
            self.out.forward(a, m, false, o);
            out.extend_from_slice(o);
        }
    }
}

/// The first layer's responses at every centre of a frame grid (see
/// [`FastScorer::grid_maps`]), shared by all the crops cut from it.
#[derive(Debug, Clone, Default)]
pub struct GridMaps {
    /// Per centre, `4 x c1`: the full 3x3 response plus bias, then the parts
    /// from the tap row above, the tap column left, and their corner tap.
    maps: Vec<f32>,
    span: usize,
    n: usize,
}

impl FastScorer {
    /// The first convolution over the frame stack `frame` (`[c, side, side]`,
    /// zero outside), for every crop whose top-left corner lies in the square
    /// `[lo, lo + n)^2`. Neighbouring crops share most of their first
    /// convolution, so it runs once over the frame; each crop then takes its
    /// own outputs from it, less the taps that fall on its zero padding (its
    /// top row and left column): hence the partial responses.
    pub fn grid_maps(&mut self, frame: &[f32], side: usize, (lo, n): (i32, usize)) -> GridMaps {
        let (c_in, c1) = (self.c1.c_in, self.c1.c_out);
        let so = conv_out(self.side);
        // Centres of first-layer outputs: corner + 2i for i < so.
        let span = n + 2 * (so - 1);
        // The frame from pixel `lo - 1` on, zero-padded, so taps need no bounds checks.
        let ext = span + 2;
        let [pad, cols, ..] = &mut self.buf;
        pad.clear();
        pad.resize(c_in * ext * ext, 0.0);
        for c in 0..c_in {
            for py in 0..ext {
                let y = lo - 1 + py as i32;
                if !(0..side as i32).contains(&y) {
                    continue;
                }
                for px in 0..ext {
                    let x = lo - 1 + px as i32;
                    if (0..side as i32).contains(&x) {
                        pad[(c * ext + py) * ext + px] =
                            frame[(c * side + y as usize) * side + x as usize];
                    }
                }
            }
        }
        let k9 = c_in * 9;
        cols.clear();
        cols.resize(span * span * k9, 0.0);
        for cy in 0..span {
            for cx in 0..span {
                let row = &mut cols[(cy * span + cx) * k9..][..k9];
                for c in 0..c_in {
                    for ky in 0..3 {
                        let at = (c * ext + cy + ky) * ext + cx;
                        row[c * 9 + ky * 3..][..3].copy_from_slice(&pad[at..at + 3]);
                    }
                }
            }
        }
        let mut maps = Vec::new();
        let parts = 4 * c1;
        matmul_bias_relu(
            cols,
            span * span,
            k9,
            &self.parts,
            parts,
            &self.parts_bias,
            false,
            &mut maps,
        );
        GridMaps { maps, span, n }
    }

    /// For each of `cells` (row-major corners of the grid `maps` was made
    /// for, each `< n * n`), the numbers [`FastScorer::forward`] gives on its
    /// crop; on two threads when there are enough.
    pub fn score_grid(&self, maps: &GridMaps, cells: &[u32], out: &mut Vec<f32>) {
        let maps = FirstLayer {
            maps: &maps.maps,
            span: maps.span,
            n: maps.n,
            c1: self.c1.c_out,
            so: conv_out(self.side),
        };
        let total = cells.len();
        let half = if total >= 2 * PARALLEL_MIN {
            total / 2
        } else {
            total
        };
        let layers = (&self.c2, &self.fc, &self.out);
        let (first, second) = std::thread::scope(|s| {
            let second = (half < total).then(|| s.spawn(|| maps.rest(layers, &cells[half..])));
            let first = maps.rest(layers, &cells[..half]);
            (
                first,
                second.map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))),
            )
        });
        out.clear();
        out.extend_from_slice(&first);
        out.extend_from_slice(&second.unwrap_or_default());
    }
}

/// Crops per batch through the grid's remaining layers: larger than
/// [`CHUNK`], as their inputs are small and the weights are packed once per batch.
const GRID_CHUNK: usize = 256;

/// Fewest crops per thread worth a second thread.
const PARALLEL_MIN: usize = 1024;

/// The first layer's shared maps over a frame grid, borrowed.
struct FirstLayer<'a> {
    maps: &'a [f32],
    span: usize,
    n: usize,
    c1: usize,
    so: usize,
}

impl FirstLayer<'_> {
    /// Scores of the grid's crops at `cells` (row-major corners), through the remaining layers.
    fn rest(&self, (c2, fc, out_layer): (&Conv, &Dense, &Dense), cells: &[u32]) -> Vec<f32> {
        let (span, n, c1, so) = (self.span, self.n, self.c1, self.so);
        let (mut a, mut b, mut cols, mut o) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut out = Vec::with_capacity(cells.len() * out_layer.d_out);
        for chunk in cells.chunks(GRID_CHUNK) {
            let m = chunk.len();
            // This chunk's first-layer outputs, channels last, from the shared maps.
            a.clear();
            a.resize(m * so * so * c1, 0.0);
            for (&cell, dst) in chunk.iter().zip(a.chunks_mut(so * so * c1)) {
                let (qy, qx) = (cell as usize / n, cell as usize % n);
                for i in 0..so {
                    for j in 0..so {
                        let at = (qy + 2 * i) * span + qx + 2 * j;
                        let all = &self.maps[at * 4 * c1..][..4 * c1];
                        let (gv, p) = all.split_at(c1);
                        let d = &mut dst[(i * so + j) * c1..][..c1];
                        for oc in 0..c1 {
                            let mut v = gv[oc];
                            if i == 0 {
                                v -= p[oc];
                            }
                            if j == 0 {
                                v -= p[c1 + oc];
                            }
                            if i == 0 && j == 0 {
                                v += p[2 * c1 + oc];
                            }
                            d[oc] = v.max(0.0);
                        }
                    }
                }
            }
            c2.forward(&a, m, so, false, &mut cols, &mut b);
            fc.forward(&b, m, true, &mut a);
            out_layer.forward(&a, m, false, &mut o);
            out.extend_from_slice(&o);
        }
        out
    }
}

/// The dynamics network's inputs besides the crop, `n` rows each: the
/// actions one-hot, the previous position shifts, the planning step one-hot.
#[derive(Debug, Clone, Copy)]
pub struct DynamicsInputs<'a> {
    pub actions: &'a [f32],
    pub shifts: &'a [f32],
    pub step: &'a [f32],
}

/// The dynamics CNN for inference, split so that the conv trunk (which
/// depends only on the crop) can be computed once per distinct position.
#[derive(Debug, Clone)]
pub struct FastDynamics {
    convs: Vec<Conv>,
    enc_actions: Dense,
    enc_shifts: Dense,
    enc_step: Dense,
    fc: Dense,
    shift: Dense,
    done: Dense,
    side: usize,
    buf: [Vec<f32>; 4],
}

impl FastDynamics {
    pub fn new(p: &DynamicsCnnParams) -> Self {
        FastDynamics {
            convs: p.convs.iter().map(Conv::new).collect(),
            enc_actions: Dense::new(&p.enc_actions),
            enc_shifts: Dense::new(&p.enc_shifts),
            enc_step: Dense::new(&p.enc_step),
            fc: Dense::new(&p.fc),
            shift: Dense::new(&p.shift),
            done: Dense::new(&p.done),
            side: p.config.side,
            buf: Default::default(),
        }
    }

    pub fn trunk_len(&self) -> usize {
        self.convs.last().map_or(0, |c| c.c_out)
    }

    /// `n` crops `[4, 30, 30]` (channels first) to `n x 64` pooled features.
    pub fn trunk(&mut self, crops: &[f32], n: usize, out: &mut Vec<f32>) {
        let c = self.trunk_len();
        let len = self.convs.first().map_or(0, |c| c.c_in) * self.side * self.side;
        let [cols, a, b, _] = &mut self.buf;
        let (mut cur, mut next) = (std::mem::take(a), std::mem::take(b));
        out.clear();
        out.resize(n * c, f32::NEG_INFINITY);
        for start in (0..n).step_by(CHUNK) {
            let m = CHUNK.min(n - start);
            let mut side = self.side;
            for (i, conv) in self.convs.iter().enumerate() {
                if i == 0 {
                    let x = &crops[start * len..(start + m) * len];
                    conv.forward(x, m, side, true, cols, &mut cur);
                } else {
                    conv.forward(&cur, m, side, false, cols, &mut next);
                    std::mem::swap(&mut cur, &mut next);
                }
                side = conv_out(side);
            }
            // Global max pool over the final `side x side` positions.
            for img in 0..m {
                let o = &mut out[(start + img) * c..(start + img + 1) * c];
                for s in 0..side * side {
                    let v = &cur[(img * side * side + s) * c..][..c];
                    for (o, &v) in o.iter_mut().zip(v) {
                        *o = o.max(v);
                    }
                }
            }
        }
        (*a, *b) = (cur, next);
    }

    /// The heads on `n` pooled features and history vectors: writes
    /// `n x 2` shifts and `n` done logits.
    pub fn heads(
        &mut self,
        trunk: &[f32],
        inputs: &DynamicsInputs,
        n: usize,
        shift_out: &mut Vec<f32>,
        done_out: &mut Vec<f32>,
    ) {
        let t = self.trunk_len();
        let [h, e, f, _] = &mut self.buf;
        let enc = self.enc_actions.d_out;
        let width = t + 3 * enc;
        h.clear();
        h.resize(n * width, 0.0);
        for i in 0..n {
            h[i * width..i * width + t].copy_from_slice(&trunk[i * t..(i + 1) * t]);
        }
        for (k, (dense, x)) in [
            (&self.enc_actions, inputs.actions),
            (&self.enc_shifts, inputs.shifts),
            (&self.enc_step, inputs.step),
        ]
        .into_iter()
        .enumerate()
        {
            dense.forward(x, n, true, e);
            let at = t + k * enc;
            for i in 0..n {
                h[i * width + at..i * width + at + enc].copy_from_slice(&e[i * enc..(i + 1) * enc]);
            }
        }
        self.fc.forward(h, n, true, f);
        self.shift.forward(f, n, false, shift_out);
        self.done.forward(f, n, false, done_out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cnn::{DynamicsCnn, DynamicsCnnConfig, ScoreCnn, ScoreCnnConfig};
    use burn::prelude::*;
    use rand::Rng as _;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = sap_envs::seed::rng(seed);
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-4 * scale, "#{i}: fast {x} vs burn {y}");
        }
    }

    fn tensor4(v: &[f32], shape: [usize; 4], d: &Device) -> Tensor<4> {
        Tensor::from_data(TensorData::new(v.to_vec(), shape), d)
    }

    fn tensor2(v: &[f32], shape: [usize; 2], d: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v.to_vec(), shape), d)
    }

    fn data(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_into_vec::<f32>().expect("f32")
    }

    #[test]
    fn fast_scorer_equals_burn() {
        let d = Device::flex();
        let config = ScoreCnnConfig::default();
        let p = ScoreCnnParams::init(&config, 3);
        p.validate().expect("valid");
        let n = 37;
        let x = random(n * config.input_len(), 4);
        let burn = data(ScoreCnn::new(&p, &d).forward(tensor4(&x, [n, 4, 12, 12], &d)));
        let mut fast = FastScorer::new(&p);
        let mut out = vec![];
        fast.forward(&x, n, &mut out);
        close(&out, &burn);
        // Exported weights round-trip.
        assert_eq!(ScoreCnn::new(&p, &d).export(&config).expect("export"), p);
    }

    #[test]
    fn the_frame_grid_equals_scoring_each_crop() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 8);
        let side = 20;
        let frame = random(4 * side * side, 10);
        let (lo, n) = (-12, 33);
        let mut fast = FastScorer::new(&p);
        let mut grid = vec![];
        let cells: Vec<u32> = (0..(n * n) as u32).collect();
        let maps = fast.grid_maps(&frame, side, (lo, n));
        fast.score_grid(&maps, &cells, &mut grid);
        // Each crop cut by hand (zero outside the frame) and scored alone.
        let mut crops = vec![];
        for qy in 0..n as i32 {
            for qx in 0..n as i32 {
                for c in 0..4 {
                    for y in 0..12 {
                        for x in 0..12 {
                            let (fy, fx) = (lo + qy + y, lo + qx + x);
                            let inside =
                                (0..side as i32).contains(&fy) && (0..side as i32).contains(&fx);
                            crops.push(if inside {
                                frame[c * side * side + fy as usize * side + fx as usize]
                            } else {
                                0.0
                            });
                        }
                    }
                }
            }
        }
        let mut each = vec![];
        fast.forward(&crops, n * n, &mut each);
        close(&grid, &each);
    }

    #[test]
    fn fast_dynamics_equals_burn() {
        let d = Device::flex();
        let c = DynamicsCnnConfig::default();
        let p = DynamicsCnnParams::init(&c, 5);
        p.validate().expect("valid");
        let n = 9;
        let crops = random(n * c.crop_len(), 6);
        let acts = random(n * c.actions_len(), 7);
        let shifts = random(n * c.shifts_len(), 8);
        let step = random(n * c.horizon, 9);
        let net = DynamicsCnn::new(&p, &d);
        let (s, done) = net.forward(
            tensor4(&crops, [n, 4, 30, 30], &d),
            tensor2(&acts, [n, c.actions_len()], &d),
            tensor2(&shifts, [n, c.shifts_len()], &d),
            tensor2(&step, [n, c.horizon], &d),
        );
        let mut fast = FastDynamics::new(&p);
        let (mut trunk, mut fs, mut fd) = (vec![], vec![], vec![]);
        fast.trunk(&crops, n, &mut trunk);
        close(
            &trunk,
            &data(net.trunk(tensor4(&crops, [n, 4, 30, 30], &d))),
        );
        let inputs = DynamicsInputs {
            actions: &acts,
            shifts: &shifts,
            step: &step,
        };
        fast.heads(&trunk, &inputs, n, &mut fs, &mut fd);
        close(&fs, &data(s));
        close(&fd, &data(done));
        assert_eq!(net.export(&c).expect("export"), p);
    }
}
