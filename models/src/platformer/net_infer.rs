//! Inference of the Mario networks without a tensor library: im2col and one
//! GEMM per layer (ndarray's `general_mat_mul`, i.e. matrixmultiply), into
//! buffers that are reused call after call.
//!
//! burn trains and stores the weights; planning calls these small networks
//! thousands of times per decision on a few hundred inputs each, where a
//! tensor library's per-operation overhead dominates the arithmetic. Loaded
//! from the same [`ScoreCnnParams`]/[`DynamicsCnnParams`], the results equal
//! burn's forward pass to rounding (`net_paths`).

use crate::layer::{ConvParams, LayerParams, channels_last_rows, conv_out};
use crate::platformer::net::{DynamicsCnnParams, RudderCnnParams, ScoreCnnParams};
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2};
use std::sync::{Arc, Mutex, PoisonError};

/// Inputs per batch through the layers: small enough that im2col buffers stay in cache.
const CHUNK: usize = 64;

/// Side of a convolution's input as `pad` lays it out: one zero row and
/// column before the image, and one after when the side is odd, so that every
/// 3x3 stride-2 patch lies inside and its rows are contiguous.
pub fn padded(side: usize) -> usize {
    2 * conv_out(side) + 1
}

/// Lays out `n` images of `c x side x side` (channels first if `chw`, else
/// channels last, as the convolutions leave them) padded and channels last,
/// the input layout of [`Conv::forward`].
fn pad(input: &[f32], n: usize, c: usize, side: usize, chw: bool, out: &mut Vec<f32>) {
    let (p, plane) = (padded(side), side * side);
    out.clear();
    out.resize(n * p * p * c, 0.0);
    for (src, dst) in input
        .chunks(plane * c)
        .zip(out.chunks_mut(p * p * c))
        .take(n)
    {
        for y in 0..side {
            let row = &mut dst[((y + 1) * p + 1) * c..][..side * c];
            if chw {
                for (x, px) in row.chunks_mut(c).enumerate() {
                    for (ch, v) in px.iter_mut().enumerate() {
                        *v = src[ch * plane + y * side + x];
                    }
                }
            } else {
                row.copy_from_slice(&src[y * side * c..][..side * c]);
            }
        }
    }
}

/// A 3x3, stride-2, padding-1 convolution with weights as `[9 * c_in, c_out]`.
#[derive(Debug, Clone)]
struct Conv {
    c_in: usize,
    c_out: usize,
    /// Rows `c * 9 + tap` (channels-first patches, the frame grid's).
    w: Vec<f32>,
    /// Rows `tap * c_in + c`: the patch of a padded channels-last input is
    /// then three contiguous runs of `3 * c_in` numbers.
    w_tap: Vec<f32>,
    bias: Vec<f32>,
}

impl Conv {
    fn new(p: &ConvParams) -> Self {
        Conv {
            c_in: p.c_in,
            c_out: p.c_out,
            w: p.channel_major(),
            w_tap: p.tap_major(),
            bias: p.bias.clone(),
        }
    }

    /// `n` [`pad`]ded images of side `side` to `n` channels-last outputs of
    /// `conv_out(side)` squared, with ReLU.
    fn forward(
        &self,
        input: &[f32],
        n: usize,
        side: usize,
        cols: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) {
        let (c, so) = (self.c_in, conv_out(side));
        cols.clear();
        cols.resize(n * so * so * 9 * c, 0.0);
        // Copies of a size known when compiling are inlined; these are the
        // networks' channel counts.
        match c {
            4 => patches::<12>(input, n, side, c, cols),
            8 => patches::<24>(input, n, side, c, cols),
            16 => patches::<48>(input, n, side, c, cols),
            32 => patches::<96>(input, n, side, c, cols),
            _ => patches::<0>(input, n, side, c, cols),
        }
        let rows = n * so * so;
        matmul_bias_relu(
            cols,
            rows,
            9 * c,
            &self.w_tap,
            self.c_out,
            &self.bias,
            true,
            out,
        );
    }
}

/// The patches of `n` padded images of `c` channels for a 3x3 stride-2
/// convolution: per output position, three runs of `3 * c` numbers (a row of
/// taps each). `RUN` is `3 * c` when known at compile time (the copies are
/// then inlined), else 0.
fn patches<const RUN: usize>(input: &[f32], n: usize, side: usize, c: usize, cols: &mut [f32]) {
    let (so, p) = (conv_out(side), padded(side));
    let run = if RUN > 0 { RUN } else { 3 * c };
    let mut dst = cols.chunks_exact_mut(run);
    for img in input.chunks(p * p * c).take(n) {
        for i in 0..so {
            for j in 0..so {
                for ky in 0..3 {
                    let at = ((2 * i + ky) * p + 2 * j) * c;
                    if let Some(d) = dst.next() {
                        d.copy_from_slice(&img[at..at + run]);
                    }
                }
            }
        }
    }
}

/// Reusable buffers of one thread's pass through a network.
pub type Scratch = [Vec<f32>; 5];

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
        Dense {
            w: channels_last_rows(&p.weight, channels, side * side, p.d_output, false),
            ..Self::new(p)
        }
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
    buf: Scratch,
}

impl FastScorer {
    pub fn new(p: &ScoreCnnParams) -> Self {
        let s2 = p.config.sides()[2];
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

    /// Numbers per input of [`FastScorer::forward_padded`].
    pub fn padded_len(&self) -> usize {
        padded(self.side).pow(2) * self.c1.c_in
    }

    /// `n` sub-regions `[4, 12, 12]` (channels first) to `n x outputs` scores in `out`.
    pub fn forward(&mut self, x: &[f32], n: usize, out: &mut Vec<f32>) {
        let mut s = std::mem::take(&mut self.buf);
        pad(x, n, self.c1.c_in, self.side, true, &mut s[4]);
        let input = std::mem::take(&mut s[4]);
        self.forward_padded(&input, n, &mut s, out);
        s[4] = input;
        self.buf = s;
    }

    /// As [`FastScorer::forward`], on sub-regions already padded (`pad`)
    /// channels last (as the planner's `crop_padded` cuts them), with the caller's buffers
    /// so that threads can share one network.
    pub fn forward_padded(&self, x: &[f32], n: usize, s: &mut Scratch, out: &mut Vec<f32>) {
        let (len, w, so) = (self.padded_len(), self.outputs(), conv_out(self.side));
        out.clear();
        out.reserve(n * w);
        let [cols, a, b, o, _] = s;
        // In chunks, so each layer's buffers stay in cache.
        for (start, x) in (0..n).step_by(CHUNK).zip(x.chunks(CHUNK * len)) {
            let m = CHUNK.min(n - start);
            self.c1.forward(x, m, self.side, cols, a);
            pad(a, m, self.c1.c_out, so, false, b);
            self.c2.forward(b, m, so, cols, a);
            self.fc.forward(a, m, true, b);
            self.out.forward(b, m, false, o);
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
    pub fn grid_maps(&self, frame: &[f32], side: usize, (lo, n): (i32, usize)) -> GridMaps {
        let (c_in, c1) = (self.c1.c_in, self.c1.c_out);
        let so = conv_out(self.side);
        // Centres of first-layer outputs: corner + 2i for i < so.
        let span = n + 2 * (so - 1);
        // The frame from pixel `lo - 1` on, zero-padded, so taps need no bounds checks.
        let ext = span + 2;
        let mut frame_pad = vec![0.0; c_in * ext * ext];
        for c in 0..c_in {
            for py in 0..ext {
                let y = lo - 1 + py as i32;
                if !(0..side as i32).contains(&y) {
                    continue;
                }
                for px in 0..ext {
                    let x = lo - 1 + px as i32;
                    if (0..side as i32).contains(&x) {
                        frame_pad[(c * ext + py) * ext + px] =
                            frame[(c * side + y as usize) * side + x as usize];
                    }
                }
            }
        }
        let k9 = c_in * 9;
        let mut cols = vec![0.0; span * span * k9];
        for cy in 0..span {
            for cx in 0..span {
                let row = &mut cols[(cy * span + cx) * k9..][..k9];
                for c in 0..c_in {
                    for ky in 0..3 {
                        let at = (c * ext + cy + ky) * ext + cx;
                        row[c * 9 + ky * 3..][..3].copy_from_slice(&frame_pad[at..at + 3]);
                    }
                }
            }
        }
        let mut maps = Vec::new();
        let parts = 4 * c1;
        matmul_bias_relu(
            &cols,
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
    /// crop; shared with the helper thread a chunk of cells at a time.
    pub fn score_grid(self: &Arc<Self>, maps: GridMaps, cells: Vec<u32>) -> Vec<f32> {
        let total = cells.len();
        let width = self.outputs();
        let out = Arc::new(Mutex::new(vec![0.0; total * width]));
        let (net, maps, cells, output) =
            (self.clone(), Arc::new(maps), Arc::new(cells), out.clone());
        crate::parallel::for_each(
            total.div_ceil(GRID_CHUNK),
            Arc::new(move |i| {
                let chunk = &cells[i * GRID_CHUNK..((i + 1) * GRID_CHUNK).min(total)];
                let first = FirstLayer {
                    maps: &maps.maps,
                    span: maps.span,
                    n: maps.n,
                    c1: net.c1.c_out,
                    so: conv_out(net.side),
                };
                let v = first.rest((&net.c2, &net.fc, &net.out), chunk);
                let mut output = output.lock().unwrap_or_else(PoisonError::into_inner);
                output[i * GRID_CHUNK * width..][..v.len()].copy_from_slice(&v);
            }),
        );
        let mut out = out.lock().unwrap_or_else(PoisonError::into_inner);
        std::mem::take(&mut *out)
    }
}

/// Crops per batch through the grid's remaining layers: larger than
/// [`CHUNK`], as their inputs are small and the weights are packed once per batch.
const GRID_CHUNK: usize = 256;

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
            // This chunk's first-layer outputs from the shared maps, laid out
            // as [`pad`] would (zeros around, channels last).
            let p = padded(so);
            a.clear();
            a.resize(m * p * p * c1, 0.0);
            for (&cell, dst) in chunk.iter().zip(a.chunks_mut(p * p * c1)) {
                let (qy, qx) = (cell as usize / n, cell as usize % n);
                for i in 0..so {
                    for j in 0..so {
                        let at = (qy + 2 * i) * span + qx + 2 * j;
                        let all = &self.maps[at * 4 * c1..][..4 * c1];
                        let (gv, parts) = all.split_at(c1);
                        let d = &mut dst[((i + 1) * p + j + 1) * c1..][..c1];
                        for oc in 0..c1 {
                            let mut v = gv[oc];
                            if i == 0 {
                                v -= parts[oc];
                            }
                            if j == 0 {
                                v -= parts[c1 + oc];
                            }
                            if i == 0 && j == 0 {
                                v += parts[2 * c1 + oc];
                            }
                            d[oc] = v.max(0.0);
                        }
                    }
                }
            }
            c2.forward(&a, m, so, &mut cols, &mut b);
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
    split: SplitHidden,
    buf: Scratch,
}

/// The dynamics' first hidden layer split by input block. Its weights on
/// `[trunk | actions | shifts | step]` act on each block alone, so the
/// trunk's part is worked out once per distinct crop, and the parts of the
/// one-hot blocks (every action history, every plan step) once per network:
/// per rollout step only the shifts' part is left to compute.
#[derive(Debug, Clone)]
struct SplitHidden {
    /// The trunk's rows of the hidden layer, without bias.
    trunk: Dense,
    /// The shifts' rows, with the layer's bias.
    shifts: Dense,
    /// `[code, hidden]`: the actions' part for each history code.
    actions: Vec<f32>,
    /// `[step, hidden]`: the plan step's part.
    steps: Vec<f32>,
    hidden: usize,
    /// Actions per one-hot block: the base of the history codes.
    base: usize,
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
            split: SplitHidden::new(p),
            buf: Default::default(),
        }
    }

    /// The index of an action history (current action first, then the
    /// previous ones) into the precomputed actions' parts.
    pub fn action_code(&self, actions: impl Iterator<Item = usize>) -> u32 {
        let base = self.split.base;
        actions
            .fold((0, 1), |(code, scale), a| {
                (code + a.min(base - 1) * scale, scale * base)
            })
            .0 as u32
    }

    /// Pooled trunk features (`n x 64`) to their part of the hidden layer
    /// (`n x hidden`), for [`FastDynamics::heads_split`].
    pub fn trunk_hidden(&self, pooled: &[f32], n: usize, out: &mut Vec<f32>) {
        self.split.trunk.forward(pooled, n, false, out);
    }

    pub fn hidden_len(&self) -> usize {
        self.split.hidden
    }

    /// [`FastDynamics::heads`] from each rollout's trunk part of the hidden
    /// layer, action history code and plan step (rows of `trunks`, `codes`,
    /// `steps`) and its shifts (`n x 2 * history`).
    #[allow(clippy::too_many_arguments)]
    pub fn heads_split(
        &self,
        trunks: &[&[f32]],
        codes: &[u32],
        steps: &[u32],
        shifts: &[f32],
        s: &mut Scratch,
        shift_out: &mut Vec<f32>,
        done_out: &mut Vec<f32>,
    ) {
        let (n, hid) = (trunks.len(), self.split.hidden);
        let [e, h, ..] = s;
        self.enc_shifts.forward(shifts, n, true, e);
        self.split.shifts.forward(e, n, false, h);
        let last_step = self.split.steps.len() / hid - 1;
        for (i, row) in h.chunks_mut(hid).enumerate().take(n) {
            let a = &self.split.actions[codes[i] as usize * hid..][..hid];
            let k = &self.split.steps[(steps[i] as usize).min(last_step) * hid..][..hid];
            for (((v, &t), &a), &k) in row.iter_mut().zip(trunks[i]).zip(a).zip(k) {
                *v = (*v + t + a + k).max(0.0);
            }
        }
        self.shift.forward(h, n, false, shift_out);
        self.done.forward(h, n, false, done_out);
    }

    pub fn trunk_len(&self) -> usize {
        self.convs.last().map_or(0, |c| c.c_out)
    }

    /// Numbers per input of [`FastDynamics::trunk_padded`].
    pub fn padded_len(&self) -> usize {
        padded(self.side).pow(2) * self.convs.first().map_or(0, |c| c.c_in)
    }

    /// `n` crops `[4, 30, 30]` (channels first) to `n x 64` pooled features.
    pub fn trunk(&mut self, crops: &[f32], n: usize, out: &mut Vec<f32>) {
        let mut s = std::mem::take(&mut self.buf);
        let c = self.convs.first().map_or(0, |c| c.c_in);
        pad(crops, n, c, self.side, true, &mut s[4]);
        let input = std::mem::take(&mut s[4]);
        self.trunk_padded(&input, n, &mut s, out);
        s[4] = input;
        self.buf = s;
    }

    /// As [`FastDynamics::trunk`], on crops already padded (`pad`) channels last
    /// (as the planner's `crop_padded` cuts them), with the caller's buffers.
    pub fn trunk_padded(&self, crops: &[f32], n: usize, s: &mut Scratch, out: &mut Vec<f32>) {
        let (c, len) = (self.trunk_len(), self.padded_len());
        let [cols, cur, next, ..] = s;
        out.clear();
        out.resize(n * c, f32::NEG_INFINITY);
        for (start, x) in (0..n).step_by(CHUNK).zip(crops.chunks(CHUNK * len)) {
            let m = CHUNK.min(n - start);
            let mut side = self.side;
            for (i, conv) in self.convs.iter().enumerate() {
                if i > 0 {
                    pad(cur, m, conv.c_in, side, false, next);
                }
                conv.forward(if i == 0 { x } else { next }, m, side, cols, cur);
                side = conv_out(side);
            }
            // Global max pool over the final `side x side` positions.
            for (o, img) in out[start * c..]
                .chunks_mut(c)
                .zip(cur.chunks(side * side * c))
            {
                for v in img.chunks(c) {
                    for (o, &v) in o.iter_mut().zip(v) {
                        *o = o.max(v);
                    }
                }
            }
        }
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
        let [h, e, f, ..] = &mut self.buf;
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

impl SplitHidden {
    fn new(p: &DynamicsCnnParams) -> Self {
        let (fc, hid) = (&p.fc, p.fc.d_output);
        let t = p.convs.last().map_or(0, |c| c.c_out);
        let enc = p.enc_actions.d_output;
        // The hidden layer's rows `from..from + len` as a layer of their own.
        let rows = |from: usize, len: usize, bias: bool| Dense {
            d_in: len,
            d_out: hid,
            w: fc.weight[from * hid..(from + len) * hid].to_vec(),
            bias: if bias {
                fc.bias.clone()
            } else {
                vec![0.0; hid]
            },
        };
        // A one-hot block's part for each of its codes: encoder, ReLU, rows.
        let table = |encoder: &LayerParams, at: usize, one_hot: Vec<f32>, codes: usize| {
            let mut e = Vec::new();
            let mut out = Vec::new();
            Dense::new(encoder).forward(&one_hot, codes, true, &mut e);
            rows(at, enc, false).forward(&e, codes, false, &mut out);
            out
        };
        let (actions, blocks) = (p.config.actions, p.config.history + 1);
        let codes = actions.pow(blocks as u32);
        let mut hot = vec![0.0; codes * blocks * actions];
        for (code, x) in hot.chunks_mut(blocks * actions).enumerate() {
            let mut rest = code;
            for b in 0..blocks {
                x[b * actions + rest % actions] = 1.0;
                rest /= actions;
            }
        }
        let horizon = p.config.horizon;
        let mut eye = vec![0.0; horizon * horizon];
        for k in 0..horizon {
            eye[k * horizon + k] = 1.0;
        }
        SplitHidden {
            trunk: rows(0, t, false),
            shifts: rows(t + enc, enc, true),
            actions: table(&p.enc_actions, t, hot, codes),
            steps: table(&p.enc_step, t + 2 * enc, eye, horizon),
            hidden: hid,
            base: actions,
        }
    }
}

/// Mario RUDDER's CNN for planning: four convolutions on one channel, then
/// its feature layer with ReLU.
#[derive(Debug, Clone)]
pub struct FastRudderCnn {
    convs: Vec<Conv>,
    fc: Dense,
    side: usize,
}

impl FastRudderCnn {
    pub fn new(p: &RudderCnnParams) -> Self {
        let c = &p.config;
        Self {
            convs: p.convs.iter().map(Conv::new).collect(),
            fc: Dense::from_chw(&p.fc, c.channels[3], c.last_side()),
            side: p.config.side,
        }
    }

    /// `n` crops (`side x side`, one channel) to `n x features`.
    pub fn forward(&self, crops: &[f32], n: usize, out: &mut Vec<f32>) {
        let (mut cols, mut cur, mut next) = (vec![], vec![], vec![]);
        pad(crops, n, 1, self.side, true, &mut next);
        let mut side = self.side;
        for conv in &self.convs {
            conv.forward(&next, n, side, &mut cols, &mut cur);
            side = conv_out(side);
            pad(&cur, n, conv.c_out, side, false, &mut next);
        }
        self.fc.forward(&cur, n, true, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::net::{DynamicsCnnConfig, ScoreCnnConfig};
    use rand::Rng as _;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = sap_envs::seed::rng(seed);
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-4 * scale, "#{i}: {x} vs {y}");
        }
    }

    #[test]
    fn the_frame_grid_equals_scoring_each_crop() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 8);
        let side = 20;
        let frame = random(4 * side * side, 10);
        let (lo, n) = (-12, 33);
        let fast = Arc::new(FastScorer::new(&p));
        let cells: Vec<u32> = (0..(n * n) as u32).collect();
        let maps = fast.grid_maps(&frame, side, (lo, n));
        let grid = fast.score_grid(maps, cells);
        let mut fast = FastScorer::new(&p);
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

    /// The split hidden layer gives the heads of the whole one on one-hot
    /// histories (`net_paths` checks the whole one against burn).
    #[test]
    fn the_split_hidden_layer_gives_the_same_heads() {
        let c = DynamicsCnnConfig::default();
        let p = DynamicsCnnParams::init(&c, 5);
        let n = 9;
        let crops = random(n * c.crop_len(), 6);
        let shifts = random(n * c.shifts_len(), 8);
        let mut fast = FastDynamics::new(&p);
        let (mut trunk, mut fs, mut fd) = (vec![], vec![], vec![]);
        fast.trunk(&crops, n, &mut trunk);
        let mut rng = sap_envs::seed::rng(11);
        let (mut hot, mut step_hot, mut codes, mut steps) = (vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            let acts: Vec<usize> = (0..=c.history)
                .map(|_| rng.random_range(0..c.actions))
                .collect();
            for &a in &acts {
                hot.extend((0..c.actions).map(|i| f32::from(u8::from(i == a))));
            }
            codes.push(fast.action_code(acts.into_iter()));
            let k = rng.random_range(0..c.horizon + 3);
            step_hot.extend((0..c.horizon).map(|i| f32::from(u8::from(i == k.min(c.horizon - 1)))));
            steps.push(k as u32);
        }
        let inputs = DynamicsInputs {
            actions: &hot,
            shifts: &shifts,
            step: &step_hot,
        };
        fast.heads(&trunk, &inputs, n, &mut fs, &mut fd);
        let mut hidden = vec![];
        fast.trunk_hidden(&trunk, n, &mut hidden);
        let rows: Vec<&[f32]> = hidden.chunks(fast.hidden_len()).collect();
        let (mut ss, mut sd, mut scratch) = (vec![], vec![], Scratch::default());
        fast.heads_split(
            &rows,
            &codes,
            &steps,
            &shifts,
            &mut scratch,
            &mut ss,
            &mut sd,
        );
        close(&ss, &fs);
        close(&sd, &fd);
    }
}
