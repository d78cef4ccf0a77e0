//! The Mario networks for training: the layers of [`super::net`], with each
//! convolution a [`GemmConv`] (a gather and one matrix product), which burn
//! trains several times faster here than its `Conv2d`. The weights export to
//! the same parameters, and a test checks both give the same outputs.

use super::net::{DynamicsCnnConfig, DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams};
use crate::aggregate::{Prepare, RowNet};
use crate::error::Result;
use crate::im2col::{GemmConv, channels_first, gemm_chain, pixel_major};
use crate::layer::{conv_out, linear_export, linear_module as linear};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;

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

    pub fn export(&self, config: &ScoreCnnConfig) -> Result<ScoreCnnParams> {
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
impl RowNet for ScoreNet {
    fn prepare(&self) -> Prepare {
        Prepare::Patches {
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
        DynamicsNet {
            convs: gemm_chain(&p.convs, p.config.side, device),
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

    pub fn export(&self, config: &DynamicsCnnConfig) -> Result<DynamicsCnnParams> {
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
    use crate::layer::to_vec;
    use crate::platformer::net::{DynamicsCnn, ScoreCnn};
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
            let prep = RowNet::prepare(&net);
            for row in x_rows.chunks(config.input_len()) {
                prep.apply(row, &mut prepared);
            }
            let d = prep.len(config.input_len());
            let c = RowNet::forward_rows(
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
