//! The Mario networks for training: the same layers as [`crate::cnn`], with
//! each 3x3 stride-2 convolution written as a gather of its input patches and
//! one matrix product. On burn's CPU backend this trains several times faster
//! than its `Conv2d` at these small sizes (per-call overhead, not arithmetic,
//! dominates there); the weights export to the same [`ConvParams`], and a
//! test checks both give the same outputs.

use crate::cnn::{
    ConvParams, DynamicsCnnConfig, DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams, conv_out,
    linear_export, linear_module as linear, to_vec,
};
use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;

/// For each output position of a 3x3, stride-2, padding-1 convolution on a
/// `side x side` input, the 9 input positions it reads (row-major taps);
/// `side * side` stands for the zero padding.
pub(crate) fn patch_index(side: usize) -> Vec<i64> {
    let o = conv_out(side);
    let mut idx = Vec::with_capacity(o * o * 9);
    for oy in 0..o {
        for ox in 0..o {
            for ky in 0..3 {
                for kx in 0..3 {
                    let (y, x) = ((2 * oy + ky) as i64 - 1, (2 * ox + kx) as i64 - 1);
                    let inside = (0..side as i64).contains(&y) && (0..side as i64).contains(&x);
                    idx.push(if inside {
                        y * side as i64 + x
                    } else {
                        (side * side) as i64
                    });
                }
            }
        }
    }
    idx
}

/// Appends the first layer's input patches of one channels-first image
/// (`c * side * side` values): per output position, `9 * c` values in tap-major
/// order, zeros for the padding. Inputs need no gradient, so gathering them
/// outside the tensor library costs one pass over the data.
pub fn write_patches(image: &[f32], c: usize, side: usize, out: &mut Vec<f32>) {
    let plane = side * side;
    let o = conv_out(side);
    for oy in 0..o {
        for ox in 0..o {
            for ky in 0..3 {
                let y = (2 * oy + ky).wrapping_sub(1);
                for kx in 0..3 {
                    let x = (2 * ox + kx).wrapping_sub(1);
                    if y < side && x < side {
                        out.extend((0..c).map(|ch| image[ch * plane + y * side + x]));
                    } else {
                        out.extend(std::iter::repeat_n(0.0, c));
                    }
                }
            }
        }
    }
}

/// A convolution's weights (`[c_out, c_in, 3, 3]`) as the matrix of its
/// patch product: `[9 * c_in, c_out]`, row `tap * c_in + c`.
pub(crate) fn conv_matrix(p: &ConvParams) -> Vec<f32> {
    let (ci, co) = (p.c_in, p.c_out);
    let mut w = vec![0.0; 9 * ci * co];
    for o in 0..co {
        for c in 0..ci {
            for tap in 0..9 {
                w[(tap * ci + c) * co + o] = p.weight[(o * ci + c) * 9 + tap];
            }
        }
    }
    w
}

/// The inverse of [`conv_matrix`].
pub(crate) fn conv_from_matrix(w: &[f32], bias: &[f32], ci: usize) -> ConvParams {
    let co = bias.len();
    let mut weight = vec![0.0; co * ci * 9];
    for o in 0..co {
        for c in 0..ci {
            for tap in 0..9 {
                weight[(o * ci + c) * 9 + tap] = w[(tap * ci + c) * co + o];
            }
        }
    }
    ConvParams {
        c_in: ci,
        c_out: co,
        weight,
        bias: bias.to_vec(),
    }
}

/// A 3x3, stride-2, padding-1 convolution on pixel-major maps `[n, side*side, c_in]`.
#[derive(Module, Debug)]
pub struct GemmConv {
    /// `[9 * c_in, c_out]`, row `tap * c_in + c`.
    weight: Param<Tensor<2>>,
    bias: Param<Tensor<1>>,
    side: usize,
}

impl GemmConv {
    pub fn new(p: &ConvParams, side: usize, device: &Device) -> Self {
        let (ci, co) = (p.c_in, p.c_out);
        GemmConv {
            weight: Param::from_tensor(Tensor::from_data(
                TensorData::new(conv_matrix(p), [9 * ci, co]),
                device,
            )),
            bias: Param::from_tensor(Tensor::from_data(
                TensorData::new(p.bias.clone(), [co]),
                device,
            )),
            side,
        }
    }

    /// `[n, side*side, c_in] -> [n, out*out, c_out]`, ReLU applied.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [n, _, ci] = x.dims();
        let device = x.device();
        let o = conv_out(self.side);
        let taps = patch_index(self.side);
        let plane = (self.side * self.side) as i64;
        // One gather along the first axis of `[n * side*side + 1, c_in]` (the
        // last row is the zero padding): burn's backward of a row gather is
        // much cheaper than that of a gather inside a 3-d tensor.
        let zero = n as i64 * plane;
        let mut idx = Vec::with_capacity(n * taps.len());
        for b in 0..n as i64 {
            idx.extend(
                taps.iter()
                    .map(|&t| if t == plane { zero } else { b * plane + t }),
            );
        }
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [n * taps.len()]), &device);
        let rows: Tensor<2> = x.reshape([n * plane as usize, ci]);
        let padded = Tensor::cat(vec![rows, Tensor::zeros([1, ci], &device)], 0);
        let patches: Tensor<2> = padded.select(0, idx).reshape([n * o * o, 9 * ci]);
        let co = self.bias.val().dims()[0];
        let y = patches.matmul(self.weight.val()) + self.bias.val().unsqueeze::<2>();
        relu(y).reshape([n, o * o, co])
    }

    /// The same from the patches of each output position already gathered,
    /// `[n * out*out, 9 * c_in]` (see [`write_patches`]).
    pub fn forward_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<3> {
        let o = conv_out(self.side);
        let co = self.bias.val().dims()[0];
        let y = patches.matmul(self.weight.val()) + self.bias.val().unsqueeze::<2>();
        relu(y).reshape([n, o * o, co])
    }

    pub fn export(&self) -> Result<ConvParams, String> {
        let ci = self.weight.val().dims()[0] / 9;
        Ok(conv_from_matrix(
            &to_vec(self.weight.val())?,
            &to_vec(self.bias.val())?,
            ci,
        ))
    }
}

/// Channels-first images `[n, c * side * side]` as pixel-major maps `[n, side*side, c]`.
fn pixel_major(x: Tensor<2>, c: usize) -> Tensor<3> {
    let [n, d] = x.dims();
    x.reshape([n, c, d / c]).swap_dims(1, 2)
}

/// Pixel-major maps back to channels-first rows, the order the FC layer's weights use.
fn channels_first(x: Tensor<3>) -> Tensor<2> {
    let [n, p, c] = x.dims();
    x.swap_dims(1, 2).reshape([n, c * p])
}

/// The scoring CNN (any side: the 12x12 sub-region net or the 36x36 whole-view
/// net), `[n, c * side * side] -> [n, outputs]`.
#[derive(Module, Debug)]
pub struct ScoreNet {
    c1: GemmConv,
    c2: GemmConv,
    fc: Linear,
    out: Linear,
    c_in: usize,
}

impl ScoreNet {
    pub fn new(p: &ScoreCnnParams, device: &Device) -> Self {
        let s = p.config.side;
        ScoreNet {
            c1: GemmConv::new(&p.c1, s, device),
            c2: GemmConv::new(&p.c2, conv_out(s), device),
            fc: linear(&p.fc, device),
            out: linear(&p.out, device),
            c_in: p.config.in_channels,
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.head(self.c1.forward(pixel_major(x, self.c_in)))
    }

    /// The forward pass from the first layer's patches (`[n * out*out, 9 * c]`).
    pub fn forward_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<2> {
        self.head(self.c1.forward_patches(patches, n))
    }

    fn head(&self, h1: Tensor<3>) -> Tensor<2> {
        let h = self.c2.forward(h1);
        self.out.forward(relu(self.fc.forward(channels_first(h))))
    }

    pub fn export(&self, config: &ScoreCnnConfig) -> Result<ScoreCnnParams, String> {
        let p = ScoreCnnParams {
            config: config.clone(),
            c1: self.c1.export()?,
            c2: self.c2.export()?,
            fc: linear_export(&self.fc)?,
            out: linear_export(&self.out)?,
        };
        p.validate()?;
        Ok(p)
    }
}

/// Rows reach the network as first-layer patches, gathered while the batch is built.
impl crate::train::RowNet for ScoreNet {
    fn prepare(&self) -> crate::train::Prepare {
        crate::train::Prepare::Patches {
            channels: self.c_in,
        }
    }

    fn forward_rows(&self, x: Tensor<2>) -> Tensor<2> {
        let [rows, d] = x.dims();
        let per = d / (9 * self.c_in);
        let patches = x.reshape([rows * per, 9 * self.c_in]);
        self.forward_patches(patches, rows)
    }
}

/// The dynamics CNN: `(crops [n, c*30*30], actions, shifts, step) -> (shift [n, 2], done logit [n, 1])`.
#[derive(Module, Debug)]
pub struct DynamicsNet {
    convs: Vec<GemmConv>,
    enc_actions: Linear,
    enc_shifts: Linear,
    enc_step: Linear,
    fc: Linear,
    shift: Linear,
    done: Linear,
    c_in: usize,
}

impl DynamicsNet {
    pub fn new(p: &DynamicsCnnParams, device: &Device) -> Self {
        let mut side = p.config.side;
        let convs = p
            .convs
            .iter()
            .map(|c| {
                let g = GemmConv::new(c, side, device);
                side = conv_out(side);
                g
            })
            .collect();
        DynamicsNet {
            convs,
            enc_actions: linear(&p.enc_actions, device),
            enc_shifts: linear(&p.enc_shifts, device),
            enc_step: linear(&p.enc_step, device),
            fc: linear(&p.fc, device),
            shift: linear(&p.shift, device),
            done: linear(&p.done, device),
            c_in: p.config.in_channels,
        }
    }

    pub fn forward(
        &self,
        crops: Tensor<2>,
        actions: Tensor<2>,
        shifts: Tensor<2>,
        step: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let mut x = pixel_major(crops, self.c_in);
        for c in &self.convs {
            x = c.forward(x);
        }
        let pooled: Tensor<2> = x.max_dim(1).flatten(1, 2);
        let h = Tensor::cat(
            vec![
                pooled,
                relu(self.enc_actions.forward(actions)),
                relu(self.enc_shifts.forward(shifts)),
                relu(self.enc_step.forward(step)),
            ],
            1,
        );
        let h = relu(self.fc.forward(h));
        (self.shift.forward(h.clone()), self.done.forward(h))
    }

    pub fn export(&self, config: &DynamicsCnnConfig) -> Result<DynamicsCnnParams, String> {
        let p = DynamicsCnnParams {
            config: config.clone(),
            convs: self
                .convs
                .iter()
                .map(GemmConv::export)
                .collect::<Result<_, _>>()?,
            enc_actions: linear_export(&self.enc_actions)?,
            enc_shifts: linear_export(&self.enc_shifts)?,
            enc_step: linear_export(&self.enc_step)?,
            fc: linear_export(&self.fc)?,
            shift: linear_export(&self.shift)?,
            done: linear_export(&self.done)?,
        };
        p.validate()?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cnn::{DynamicsCnn, ScoreCnn};
    use rand::Rng as _;

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    fn inputs(n: usize, len: usize, seed: u64) -> Vec<f32> {
        let mut rng = sap_envs::seed::rng(seed);
        (0..n * len).map(|_| rng.random_range(0.0..1.0)).collect()
    }

    #[test]
    fn gemm_nets_match_burn_conv2d_and_export_the_same_weights() {
        let device = Device::flex();
        for side in [12, 36] {
            let config = ScoreCnnConfig {
                side,
                ..Default::default()
            };
            let p = ScoreCnnParams::init(&config, 7);
            let x = inputs(5, config.input_len(), 1);
            let x_rows = x.clone();
            let a = ScoreNet::new(&p, &device).forward(Tensor::from_data(
                TensorData::new(x.clone(), [5, config.input_len()]),
                &device,
            ));
            let b = ScoreCnn::new(&p, &device).forward(Tensor::from_data(
                TensorData::new(x, [5, 4, side, side]),
                &device,
            ));
            let b = to_vec(b).expect("v");
            close(&to_vec(a).expect("v"), &b);
            let net = ScoreNet::new(&p, &device);
            let mut prepared = Vec::new();
            let prep = crate::train::RowNet::prepare(&net);
            for row in x_rows.chunks(config.input_len()) {
                prep.apply(row, &mut prepared);
            }
            let d = prep.len(config.input_len());
            let c = crate::train::RowNet::forward_rows(
                &net,
                Tensor::from_data(TensorData::new(prepared, [5, d]), &device),
            );
            close(&to_vec(c).expect("v"), &b);
            assert_eq!(net.export(&config).expect("exports"), p);
        }
        let config = DynamicsCnnConfig::default();
        let p = DynamicsCnnParams::init(&config, 3);
        let n = 4;
        let t = |len: usize, seed| {
            Tensor::<2>::from_data(TensorData::new(inputs(n, len, seed), [n, len]), &device)
        };
        let (crops, a, s, k) = (
            t(config.crop_len(), 1),
            t(config.actions_len(), 2),
            t(config.shifts_len(), 3),
            t(config.horizon, 4),
        );
        let (s1, d1) =
            DynamicsNet::new(&p, &device).forward(crops.clone(), a.clone(), s.clone(), k.clone());
        let (s2, d2) =
            DynamicsCnn::new(&p, &device).forward(crops.reshape([n, 4, 30, 30]), a, s, k);
        close(&to_vec(s1).expect("v"), &to_vec(s2).expect("v"));
        close(&to_vec(d1).expect("v"), &to_vec(d2).expect("v"));
        assert_eq!(
            DynamicsNet::new(&p, &device)
                .export(&config)
                .expect("exports"),
            p
        );
    }
}
