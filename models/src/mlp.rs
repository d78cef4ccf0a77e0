//! A plain multi-layer perceptron, seeded by us rather than by burn's global
//! RNG (which parallel tests would race on), with its weights exportable as
//! plain arrays for JSON checkpoints.

use crate::error::{Error, Result};
use crate::layer::{LayerParams, linear_export, linear_init, linear_module};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use sap_envs::seed;

/// `d_input -> hidden... -> d_output`, ReLU between layers, none after the last.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// Layer sizes `dims = [d_input, hidden..., d_output]`, initialised like
    /// PyTorch's `nn.Linear`: weights and biases from `U(-k, k)`, `k = 1/sqrt(fan_in)`.
    pub fn init(dims: &[usize], seed: u64, device: &Device) -> Self {
        let mut rng = seed::rng(seed);
        let params: Vec<LayerParams> = dims
            .windows(2)
            .map(|w| linear_init(&mut rng, w[0], w[1]))
            .collect();
        Self::from_params(&params, device)
    }

    pub fn from_params(params: &[LayerParams], device: &Device) -> Self {
        Self {
            layers: params.iter().map(|p| linear_module(p, device)).collect(),
        }
    }

    pub fn to_params(&self) -> Result<Vec<LayerParams>> {
        self.layers.iter().map(linear_export).collect()
    }

    /// The first `layers` layers, each followed by its ReLU (a hidden code).
    pub fn forward_to(&self, mut x: Tensor<2>, layers: usize) -> Tensor<2> {
        for layer in self.layers.iter().take(layers) {
            x = relu(layer.forward(x));
        }
        x
    }

    /// `[rows, d_input] -> [rows, d_output]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len().saturating_sub(1);
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }
}

/// Checks that layer shapes chain and values are finite (for loaded checkpoints).
pub fn validate_params(params: &[LayerParams], d_input: usize, d_output: usize) -> Result<()> {
    let mut d = d_input;
    for (i, p) in params.iter().enumerate() {
        if p.d_input != d || p.weight.len() != p.d_input * p.d_output || p.bias.len() != p.d_output
        {
            return Err(Error::data(format!(
                "layer {i}: shapes do not chain (expected input {d})"
            )));
        }
        if !p.weight.iter().chain(&p.bias).all(|v| v.is_finite()) {
            return Err(Error::data(format!("layer {i}: non-finite weights")));
        }
        d = p.d_output;
    }
    if params.is_empty() || d != d_output {
        return Err(Error::data(format!(
            "network output is {d}, expected {d_output}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn init_is_seeded_and_params_round_trip() {
        let device = Device::flex();
        let a = Mlp::init(&[3, 5, 2], 1, &device)
            .to_params()
            .expect("params");
        let b = Mlp::init(&[3, 5, 2], 1, &device)
            .to_params()
            .expect("params");
        assert_eq!(a, b);
        assert_ne!(
            a,
            Mlp::init(&[3, 5, 2], 2, &device)
                .to_params()
                .expect("params")
        );
        let back = Mlp::from_params(&a, &device).to_params().expect("params");
        assert_eq!(a, back);
        assert!(validate_params(&a, 3, 2).is_ok());
        assert!(validate_params(&a, 4, 2).is_err());
    }

    #[test]
    fn forward_matches_hand_computation() {
        let device = Device::flex();
        let params = vec![
            LayerParams {
                d_input: 2,
                d_output: 2,
                weight: vec![1.0, -1.0, 2.0, 0.5],
                bias: vec![0.0, -3.0],
            },
            LayerParams {
                d_input: 2,
                d_output: 1,
                weight: vec![1.0, 2.0],
                bias: vec![0.5],
            },
        ];
        let net = Mlp::from_params(&params, &device);
        let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0], [1, 2]), &device);
        let y = net
            .forward(x)
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        // hidden = relu([1 + 4, -1 + 1 - 3]) = [5, 0]; out = 5 + 0 + 0.5.
        assert_eq!(y, vec![5.5]);
    }
}
