//! A plain multi-layer perceptron, seeded by us rather than by burn's global
//! RNG (which parallel tests would race on), with its weights exportable as
//! plain arrays for JSON checkpoints.

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use rand::Rng as _;
use sap_envs::seed;
use serde::{Deserialize, Serialize};

/// One linear layer's parameters: `weight` is `d_input x d_output`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerParams {
    pub d_input: usize,
    pub d_output: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// `d_input -> hidden... -> d_output`, ReLU between layers, none after the last.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

fn linear(p: &LayerParams, device: &Device) -> Linear {
    let weight = Tensor::<2>::from_data(
        TensorData::new(p.weight.clone(), [p.d_input, p.d_output]),
        device,
    );
    let bias = Tensor::<1>::from_data(TensorData::new(p.bias.clone(), [p.d_output]), device);
    Linear {
        weight: Param::from_tensor(weight),
        bias: Some(Param::from_tensor(bias)),
    }
}

impl Mlp {
    /// Layer sizes `dims = [d_input, hidden..., d_output]`, initialised like
    /// PyTorch's `nn.Linear`: weights and biases from `U(-k, k)`, `k = 1/sqrt(fan_in)`.
    pub fn init(dims: &[usize], seed: u64, device: &Device) -> Self {
        let mut rng = seed::rng(seed);
        let params: Vec<LayerParams> = dims
            .windows(2)
            .map(|w| {
                let k = 1.0 / (w[0] as f32).sqrt();
                let mut draw = |n: usize| {
                    (0..n)
                        .map(|_| rng.random_range(-k..k))
                        .collect::<Vec<f32>>()
                };
                let weight = draw(w[0] * w[1]);
                let bias = draw(w[1]);
                LayerParams {
                    d_input: w[0],
                    d_output: w[1],
                    weight,
                    bias,
                }
            })
            .collect();
        Self::from_params(&params, device)
    }

    pub fn from_params(params: &[LayerParams], device: &Device) -> Self {
        Self {
            layers: params.iter().map(|p| linear(p, device)).collect(),
        }
    }

    pub fn to_params(&self) -> Result<Vec<LayerParams>, String> {
        self.layers
            .iter()
            .map(|l| {
                let [d_input, d_output] = l.weight.val().dims();
                let weight = l
                    .weight
                    .val()
                    .into_data()
                    .try_into_vec::<f32>()
                    .map_err(|e| format!("{e:?}"))?;
                let bias = match &l.bias {
                    Some(b) => b
                        .val()
                        .into_data()
                        .try_into_vec::<f32>()
                        .map_err(|e| format!("{e:?}"))?,
                    None => vec![0.0; d_output],
                };
                Ok(LayerParams {
                    d_input,
                    d_output,
                    weight,
                    bias,
                })
            })
            .collect()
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
pub fn validate_params(
    params: &[LayerParams],
    d_input: usize,
    d_output: usize,
) -> Result<(), String> {
    let mut d = d_input;
    for (i, p) in params.iter().enumerate() {
        if p.d_input != d || p.weight.len() != p.d_input * p.d_output || p.bias.len() != p.d_output
        {
            return Err(format!(
                "layer {i}: shapes do not chain (expected input {d})"
            ));
        }
        if !p.weight.iter().chain(&p.bias).all(|v| v.is_finite()) {
            return Err(format!("layer {i}: non-finite weights"));
        }
        d = p.d_output;
    }
    if params.is_empty() || d != d_output {
        return Err(format!("network output is {d}, expected {d_output}"));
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
