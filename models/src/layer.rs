//! Layer parameters as plain arrays and their seeded initialisation, shared
//! by every network: checkpoints store these, burn modules and the
//! tensor-free inference paths load them.
//!
//! Weights are drawn by us from a seed (PyTorch's default `U(-k, k)`,
//! `k = 1/sqrt(fan_in)`), not by burn's global RNG, which parallel tests
//! would race on.

use crate::error::{Error, Result};
use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv3d};
use burn::nn::{Linear, PaddingConfig2d, PaddingConfig3d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use rand::Rng as _;
use sap_envs::seed::Rng;
use serde::{Deserialize, Serialize};

/// One linear layer's parameters: `weight` is `d_input x d_output`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerParams {
    pub d_input: usize,
    pub d_output: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// One 3x3 (`D = 2`) or 3x3x3 (`D = 3`), stride-2, padding-1 convolution:
/// `weight` is `[c_out, c_in, 3, ...]` (`D` threes), row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvParams<const D: usize = 2> {
    pub c_in: usize,
    pub c_out: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Output side of a 3x3, stride-2, padding-1 convolution.
pub fn conv_out(side: usize) -> usize {
    (side + 2 - 3) / 2 + 1
}

pub(crate) fn uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let k = 1.0 / (fan_in as f32).sqrt();
    (0..n).map(|_| rng.random_range(-k..k)).collect()
}

impl<const D: usize> ConvParams<D> {
    /// Taps of one kernel: `3^D`.
    pub const TAPS: usize = 3usize.pow(D as u32);

    pub(crate) fn init(rng: &mut Rng, c_in: usize, c_out: usize) -> Self {
        let fan_in = c_in * Self::TAPS;
        ConvParams {
            c_in,
            c_out,
            weight: uniform(rng, c_out * fan_in, fan_in),
            bias: uniform(rng, c_out, fan_in),
        }
    }

    pub(crate) fn check(&self, c_in: usize, what: &str) -> Result<()> {
        if self.c_in != c_in
            || self.weight.len() != self.c_out * c_in * Self::TAPS
            || self.bias.len() != self.c_out
        {
            return Err(Error::data(format!("{what}: shape does not chain")));
        }
        finite(&self.weight, what)?;
        finite(&self.bias, what)
    }

    /// The weights as a `[c_in * taps, c_out]` matrix, row `c * taps + tap`
    /// (patches laid out channel by channel).
    pub(crate) fn channel_major(&self) -> Vec<f32> {
        let (k, co) = (self.c_in * Self::TAPS, self.c_out);
        let mut w = vec![0.0; k * co];
        for o in 0..co {
            for row in 0..k {
                w[row * co + o] = self.weight[o * k + row];
            }
        }
        w
    }

    /// The weights as a `[taps * c_in, c_out]` matrix, row `tap * c_in + c`
    /// (patches laid out tap by tap, each tap's channels contiguous).
    pub(crate) fn tap_major(&self) -> Vec<f32> {
        let (ci, co, taps) = (self.c_in, self.c_out, Self::TAPS);
        let mut w = vec![0.0; taps * ci * co];
        for o in 0..co {
            for c in 0..ci {
                for tap in 0..taps {
                    w[(tap * ci + c) * co + o] = self.weight[(o * ci + c) * taps + tap];
                }
            }
        }
        w
    }

    /// The inverse of [`ConvParams::tap_major`].
    pub(crate) fn from_tap_major(w: &[f32], bias: &[f32], c_in: usize) -> Self {
        let (co, taps) = (bias.len(), Self::TAPS);
        let mut weight = vec![0.0; co * c_in * taps];
        for o in 0..co {
            for c in 0..c_in {
                for tap in 0..taps {
                    weight[(o * c_in + c) * taps + tap] = w[(tap * c_in + c) * co + o];
                }
            }
        }
        ConvParams {
            c_in,
            c_out: co,
            weight,
            bias: bias.to_vec(),
        }
    }
}

/// Convolutions from `c_in` channels through each of `channels` in turn.
pub(crate) fn conv_chain<const D: usize>(
    rng: &mut Rng,
    mut c_in: usize,
    channels: &[usize],
) -> Vec<ConvParams<D>> {
    channels
        .iter()
        .map(|&c| {
            let p = ConvParams::init(rng, c_in, c);
            c_in = c;
            p
        })
        .collect()
}

/// A loaded [`conv_chain`]: as many convolutions as `channels`, each's shape chaining.
pub(crate) fn check_conv_chain<const D: usize>(
    convs: &[ConvParams<D>],
    mut c_in: usize,
    channels: &[usize],
) -> Result<()> {
    if convs.len() != channels.len() {
        return Err(Error::data(format!(
            "expected {} convolutions",
            channels.len()
        )));
    }
    for (i, (p, &want)) in convs.iter().zip(channels).enumerate() {
        p.check(c_in, &format!("conv {i}"))?;
        if p.c_out != want {
            return Err(Error::data(format!(
                "conv {i}: channels differ from the config"
            )));
        }
        c_in = want;
    }
    Ok(())
}

impl ConvParams<2> {
    pub(crate) fn module(&self, device: &Device) -> Conv2d {
        let w = TensorData::new(self.weight.clone(), [self.c_out, self.c_in, 3, 3]);
        let b = TensorData::new(self.bias.clone(), [self.c_out]);
        Conv2d {
            weight: Param::from_tensor(Tensor::from_data(w, device)),
            bias: Some(Param::from_tensor(Tensor::from_data(b, device))),
            stride: [2, 2],
            kernel_size: [3, 3],
            dilation: [1, 1],
            groups: 1,
            padding: PaddingConfig2d::Explicit(1, 1, 1, 1),
        }
    }

    pub(crate) fn export(conv: &Conv2d) -> Result<Self> {
        let [c_out, c_in, _, _] = conv.weight.val().dims();
        conv_export(c_in, c_out, conv.weight.val(), conv.bias.as_ref())
    }
}

impl ConvParams<3> {
    pub(crate) fn module(&self, device: &Device) -> Conv3d {
        let w = TensorData::new(self.weight.clone(), [self.c_out, self.c_in, 3, 3, 3]);
        let b = TensorData::new(self.bias.clone(), [self.c_out]);
        Conv3d {
            weight: Param::from_tensor(Tensor::from_data(w, device)),
            bias: Some(Param::from_tensor(Tensor::from_data(b, device))),
            stride: [2, 2, 2],
            kernel_size: [3, 3, 3],
            dilation: [1, 1, 1],
            groups: 1,
            padding: PaddingConfig3d::Explicit(1, 1, 1),
        }
    }

    pub(crate) fn export(conv: &Conv3d) -> Result<Self> {
        let [c_out, c_in, ..] = conv.weight.val().dims();
        conv_export(c_in, c_out, conv.weight.val(), conv.bias.as_ref())
    }
}

fn conv_export<const D: usize, const K: usize>(
    c_in: usize,
    c_out: usize,
    weight: Tensor<K>,
    bias: Option<&Param<Tensor<1>>>,
) -> Result<ConvParams<D>> {
    Ok(ConvParams {
        c_in,
        c_out,
        weight: to_vec(weight)?,
        bias: match bias {
            Some(b) => to_vec(b.val())?,
            None => vec![0.0; c_out],
        },
    })
}

/// A chain of 3x3, stride-2 convolutions, each with ReLU, as one burn path
/// lays out its maps: [`Conv2dStack`] (burn's own convolution, the plain
/// reference) or `im2col::GemmStack` (what training runs). The Mario networks
/// are written once over it (`platformer::net`).
pub trait ConvStack: Module + Sized {
    /// The chain `convs` over inputs of `c_in` channels, `side` pixels a side.
    fn new(convs: &[&ConvParams], c_in: usize, side: usize, device: &Device) -> Self;
    /// Channels-first rows `[n, c_in * side * side]` to the last maps,
    /// flattened channels first (`[n, channels * positions]`), the order the
    /// next layer's weights read.
    fn flat(&self, x: Tensor<2>) -> Tensor<2>;
    /// The same rows to each channel's maximum over positions, `[n, channels]`.
    fn pooled(&self, x: Tensor<2>) -> Tensor<2>;
    fn export(&self) -> Result<Vec<ConvParams>>;
}

/// burn's `Conv2d` chain on `[n, c, side, side]` maps.
#[derive(Module, Debug)]
pub struct Conv2dStack {
    convs: Vec<Conv2d>,
    c_in: usize,
    side: usize,
}

impl Conv2dStack {
    fn maps(&self, x: Tensor<2>) -> Tensor<4> {
        let [n, _] = x.dims();
        let mut x = x.reshape([n, self.c_in, self.side, self.side]);
        for c in &self.convs {
            x = relu(c.forward(x));
        }
        x
    }
}

impl ConvStack for Conv2dStack {
    fn new(convs: &[&ConvParams], c_in: usize, side: usize, device: &Device) -> Self {
        Conv2dStack {
            convs: convs.iter().map(|c| c.module(device)).collect(),
            c_in,
            side,
        }
    }

    fn flat(&self, x: Tensor<2>) -> Tensor<2> {
        self.maps(x).flatten(1, 3)
    }

    fn pooled(&self, x: Tensor<2>) -> Tensor<2> {
        let x: Tensor<3> = self.maps(x).flatten(2, 3);
        x.max_dim(2).flatten(1, 2)
    }

    fn export(&self) -> Result<Vec<ConvParams>> {
        self.convs.iter().map(ConvParams::<2>::export).collect()
    }
}

/// A layer's weight rows (`d_out` numbers each) over a flattened map of
/// `channels x plane`, from channels-first order (`c, position`) to
/// channels-last (`position, c`), the order the fast convolutions leave
/// their outputs in; `back` undoes it.
pub(crate) fn channels_last_rows(
    w: &[f32],
    channels: usize,
    plane: usize,
    d_out: usize,
    back: bool,
) -> Vec<f32> {
    let mut out = vec![0.0; w.len()];
    for c in 0..channels {
        for s in 0..plane {
            let (chw, hwc) = (c * plane + s, s * channels + c);
            let (from, to) = if back { (hwc, chw) } else { (chw, hwc) };
            out[to * d_out..(to + 1) * d_out].copy_from_slice(&w[from * d_out..(from + 1) * d_out]);
        }
    }
    out
}

pub(crate) fn finite(v: &[f32], what: &str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::data(format!("{what}: non-finite weight")))
    }
}

/// [`to_vec`] where no error can be returned (a planner's score): our own
/// networks' outputs are f32 tensors, so a failure is a bug and stops loudly
/// here rather than as an empty vector and a wrong index later.
pub(crate) fn read_f32<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    to_vec(t).expect("a network output is an f32 tensor")
}

pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Tensor(format!("{e:?}")))
}

pub(crate) fn linear_init(rng: &mut Rng, d_input: usize, d_output: usize) -> LayerParams {
    LayerParams {
        d_input,
        d_output,
        weight: uniform(rng, d_input * d_output, d_input),
        bias: uniform(rng, d_output, d_input),
    }
}

pub(crate) fn linear_module(p: &LayerParams, device: &Device) -> Linear {
    let w = TensorData::new(p.weight.clone(), [p.d_input, p.d_output]);
    let b = TensorData::new(p.bias.clone(), [p.d_output]);
    Linear {
        weight: Param::from_tensor(Tensor::from_data(w, device)),
        bias: Some(Param::from_tensor(Tensor::from_data(b, device))),
    }
}

pub(crate) fn linear_export(l: &Linear) -> Result<LayerParams> {
    let [d_input, d_output] = l.weight.val().dims();
    Ok(LayerParams {
        d_input,
        d_output,
        weight: to_vec(l.weight.val())?,
        bias: match &l.bias {
            Some(b) => to_vec(b.val())?,
            None => vec![0.0; d_output],
        },
    })
}

pub(crate) fn check_linear(
    p: &LayerParams,
    d_input: usize,
    d_output: usize,
    what: &str,
) -> Result<()> {
    if p.d_input != d_input
        || p.d_output != d_output
        || p.weight.len() != d_input * d_output
        || p.bias.len() != d_output
    {
        return Err(Error::data(format!(
            "{what}: expected {d_input} -> {d_output}"
        )));
    }
    finite(&p.weight, what)?;
    finite(&p.bias, what)
}
