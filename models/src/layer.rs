//! Layer parameters as plain arrays and their seeded initialisation, shared
//! by every network: checkpoints store these, burn modules and the
//! tensor-free inference paths load them.
//!
//! Weights are drawn by us from a seed (PyTorch's default `U(-k, k)`,
//! `k = 1/sqrt(fan_in)`), not by burn's global RNG, which parallel tests
//! would race on.

use crate::error::{Error, Result};
use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::nn::{Linear, PaddingConfig2d};
use burn::prelude::*;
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

/// One 3x3, stride-2, padding-1 convolution: `weight` is `[c_out, c_in, 3, 3]`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvParams {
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

impl ConvParams {
    pub(crate) fn init(rng: &mut Rng, c_in: usize, c_out: usize) -> Self {
        let fan_in = c_in * 9;
        ConvParams {
            c_in,
            c_out,
            weight: uniform(rng, c_out * fan_in, fan_in),
            bias: uniform(rng, c_out, fan_in),
        }
    }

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
        Ok(ConvParams {
            c_in,
            c_out,
            weight: to_vec(conv.weight.val())?,
            bias: match &conv.bias {
                Some(b) => to_vec(b.val())?,
                None => vec![0.0; c_out],
            },
        })
    }

    pub(crate) fn check(&self, c_in: usize, what: &str) -> Result<()> {
        if self.c_in != c_in
            || self.weight.len() != self.c_out * c_in * 9
            || self.bias.len() != self.c_out
        {
            return Err(Error::data(format!("{what}: shape does not chain")));
        }
        finite(&self.weight, what)?;
        finite(&self.bias, what)
    }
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
