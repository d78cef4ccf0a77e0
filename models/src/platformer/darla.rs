//! DARLA (Higgins et al.) on Mario, as the appendix: a denoising autoencoder
//! (DAE), then a beta-VAE (128 latents, beta 0.1) whose reconstruction error
//! is measured through the DAE (DARLA's perceptual loss), both trained on
//! exploration frames; then behaviour cloning on the VAE's frozen latent
//! mean. Its input is the newest frame of behaviour cloning's agent-centred
//! view (36x36): the two cloning baselines differ only in what they read.

use super::data::{CloneData, WHOLE, WHOLE_DIM};
use crate::error::{Error, Result};
use crate::layer::{LayerParams, to_vec};
use crate::mlp::{Mlp, validate_params};
use crate::supervised::{SupervisedConfig, SupervisedReport, fit};
use burn::prelude::*;
use burn::tensor::activation::{log_softmax, sigmoid};
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed::{self, Rng};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

/// Pixels of one input: the newest frame of the whole view.
pub const PIXELS: usize = WHOLE * WHOLE;
const ACTIONS: usize = 5;

/// DARLA's networks (`[darla_net]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DarlaConfig {
    /// Units of the hidden layer each side of the DAE's and the VAE's codes.
    pub hidden: usize,
    /// The VAE's latents and the DAE's code (the appendix: 128 both).
    pub latents: usize,
    /// Weight of the VAE's KL term (the appendix: 0.1).
    pub beta: f32,
    /// Share of pixels the DAE's input loses (masking noise).
    pub mask: f32,
    /// The cloning head's hidden units on the latent.
    pub policy_hidden: usize,
    /// Where the VAE's reconstruction is compared with its input: `"output"`
    /// (the DAE's denoised frame) or `"code"` (the DAE's bottleneck).
    pub perceptual: Perceptual,
}

/// The DAE's features DARLA's loss compares ([`DarlaConfig::perceptual`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Perceptual {
    Code,
    Output,
}

impl Perceptual {
    /// `x` as the DAE's features.
    fn features(self, dae: &Mlp, x: Tensor<2>) -> Tensor<2> {
        match self {
            Perceptual::Code => dae.forward_to(x, 2),
            Perceptual::Output => sigmoid(dae.forward(x)),
        }
    }
}

impl Default for DarlaConfig {
    fn default() -> Self {
        Self {
            hidden: 512,
            latents: 128,
            beta: 0.1,
            mask: 0.3,
            policy_hidden: 128,
            perceptual: Perceptual::Output,
        }
    }
}

impl DarlaConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=4096).contains(&self.hidden) || !(1..=1024).contains(&self.latents) {
            return Err(Invalid(
                "hidden and latents must be in 1..=4096 and 1..=1024".into(),
            ));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0 && (0.0..1.0).contains(&self.mask)) {
            return Err(Invalid("beta must be >= 0 and mask in [0, 1)".into()));
        }
        if !(1..=4096).contains(&self.policy_hidden) {
            return Err(Invalid("policy_hidden must be in 1..=4096".into()));
        }
        Ok(())
    }

    fn dae(&self) -> [usize; 5] {
        [PIXELS, self.hidden, self.latents, self.hidden, PIXELS]
    }

    fn encoder(&self) -> [usize; 3] {
        [PIXELS, self.hidden, 2 * self.latents]
    }

    fn decoder(&self) -> [usize; 3] {
        [self.latents, self.hidden, PIXELS]
    }

    fn policy(&self) -> [usize; 3] {
        [self.latents, self.policy_hidden, ACTIONS]
    }
}

/// DARLA's weights: the DAE, the VAE's encoder (means then log variances)
/// and decoder, and the cloning head on the latent means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DarlaParams {
    pub config: DarlaConfig,
    pub dae: Vec<LayerParams>,
    pub encoder: Vec<LayerParams>,
    pub decoder: Vec<LayerParams>,
    pub policy: Vec<LayerParams>,
}

impl DarlaParams {
    pub fn validate(&self) -> Result<()> {
        let c = &self.config;
        c.validate()?;
        let check = |p: &[LayerParams], dims: &[usize], what: &str| {
            if p.len() + 1 != dims.len() {
                return Err(Error::data(format!(
                    "{what}: expected {} layers",
                    dims.len() - 1
                )));
            }
            validate_params(p, dims[0], dims[dims.len() - 1])
                .map_err(|e| Error::data(format!("{what}: {e}")))
        };
        check(&self.dae, &c.dae(), "dae")?;
        check(&self.encoder, &c.encoder(), "encoder")?;
        check(&self.decoder, &c.decoder(), "decoder")?;
        check(&self.policy, &c.policy(), "policy")
    }
}

impl crate::checkpoint::Checked for DarlaParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

/// The newest frame of each of `idx`'s whole views, as `[n, PIXELS]` in `[0, 1]`.
fn frames(data: &CloneData, idx: &[usize], device: &Device) -> Tensor<2> {
    let at = WHOLE_DIM - PIXELS;
    let v: Vec<f32> = idx
        .iter()
        .flat_map(|&i| {
            data.views[i * WHOLE_DIM + at..(i + 1) * WHOLE_DIM]
                .iter()
                .map(|&b| f32::from(b) / 255.0)
        })
        .collect();
    Tensor::from_data(TensorData::new(v, [idx.len(), PIXELS]), device)
}

/// Uniform numbers in `[0, 1)` from `rng`, shaped `[n, d]`.
fn uniform(rng: &RefCell<Rng>, n: usize, d: usize, device: &Device) -> Tensor<2> {
    let mut r = rng.borrow_mut();
    let v: Vec<f32> = (0..n * d).map(|_| r.random_range(0.0..1.0)).collect();
    Tensor::from_data(TensorData::new(v, [n, d]), device)
}

/// Standard normal numbers from `rng` (Box-Muller), shaped `[n, d]`.
fn normal(rng: &RefCell<Rng>, n: usize, d: usize, device: &Device) -> Tensor<2> {
    let mut r = rng.borrow_mut();
    let v: Vec<f32> = (0..n * d)
        .map(|_| {
            let (u, w): (f32, f32) = (r.random_range(f32::EPSILON..1.0), r.random_range(0.0..1.0));
            (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * w).cos()
        })
        .collect();
    Tensor::from_data(TensorData::new(v, [n, d]), device)
}

/// The VAE's means and log variances of `x`.
fn encode(encoder: &Mlp, x: Tensor<2>, latents: usize) -> (Tensor<2>, Tensor<2>) {
    let h = encoder.forward(x);
    let [n, _] = h.dims();
    (
        h.clone().slice([0..n, 0..latents]),
        h.slice([0..n, latents..2 * latents]).clamp(-10.0, 10.0),
    )
}

/// Trains the DAE, then the VAE through it, then the cloning head, each with
/// its own loop (`[darla_dae]`, `[darla_vae]`, `[darla_bc]`). The held-out
/// figures: each autoencoder's mean squared pixel error on held-out frames,
/// the latents the VAE uses (KL above 0.01 nats), and the head's accuracy.
pub fn train_darla(
    data: &CloneData,
    config: &DarlaConfig,
    loops: [&SupervisedConfig; 3],
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(DarlaParams, SupervisedReport)> {
    config.validate()?;
    let [dae_loop, vae_loop, bc_loop] = loops;
    for l in loops {
        l.validate()?;
    }
    let n_all = data.actions.len();
    if n_all < 2 || data.views.len() != n_all * WHOLE_DIM {
        return Err(Error::data("DARLA needs at least two frames"));
    }
    let start = std::time::Instant::now();
    let device = Device::flex().autodiff();
    let train = dae_loop.split(n_all);
    let noise = RefCell::new(seed::rng(seed::derive(seed, "darla/noise")));
    let mut done = 0;

    // The DAE: reconstruct each frame from a copy with `mask` of its pixels zeroed.
    let dae_loss = |m: &Mlp, idx: &[usize]| {
        let x = frames(data, idx, &device);
        let keep = uniform(&noise, idx.len(), PIXELS, &device)
            .greater_equal_elem(config.mask)
            .float();
        (sigmoid(m.forward(x.clone() * keep)) - x)
            .powi_scalar(2)
            .mean()
    };
    let init = Mlp::init(&config.dae(), seed::derive(seed, "darla/dae"), &device);
    let (dae, dae_final, mut curve) = fit(
        init,
        train,
        dae_loop,
        seed::derive(seed, "darla/dae/batches"),
        &dae_loss,
        &mut |i, l| progress(done + i, l),
    );
    done += dae_loop.iterations;
    let frozen_dae = dae.clone().no_grad();

    // The beta-VAE: its reconstruction compared through the DAE, plus beta KL.
    let k = config.latents;
    let vae_loss = |m: &Vae, idx: &[usize]| {
        let x = frames(data, idx, &device);
        let n = idx.len();
        let (mu, logvar) = encode(&m.encoder, x.clone(), k);
        let z = mu.clone() + (logvar.clone() * 0.5).exp() * normal(&noise, n, k, &device);
        let recon = sigmoid(m.decoder.forward(z));
        let p = config.perceptual;
        let target = p.features(&frozen_dae, x).detach();
        let seen = p.features(&frozen_dae, recon);
        let rec = (seen - target).powi_scalar(2).sum() / n as f32;
        let kl = (logvar.clone().exp() + mu.powi_scalar(2) - logvar - 1.0).sum() * (0.5 / n as f32);
        rec + kl * config.beta
    };
    let vae = Vae {
        encoder: Mlp::init(
            &config.encoder(),
            seed::derive(seed, "darla/encoder"),
            &device,
        ),
        decoder: Mlp::init(
            &config.decoder(),
            seed::derive(seed, "darla/decoder"),
            &device,
        ),
    };
    let (vae, vae_final, c) = fit(
        vae,
        train,
        vae_loop,
        seed::derive(seed, "darla/vae/batches"),
        &vae_loss,
        &mut |i, l| progress(done + i, l),
    );
    curve.extend(c.into_iter().map(|(i, l)| (done + i, l)));
    done += vae_loop.iterations;

    // Behaviour cloning on the frozen latent means.
    let plain = Device::flex();
    let encoder = Mlp::from_params(&vae.encoder.to_params()?, &plain);
    let mut means = Vec::with_capacity(n_all * k);
    let all: Vec<usize> = (0..n_all).collect();
    for chunk in all.chunks(1024) {
        let (mu, _) = encode(&encoder, frames(data, chunk, &plain), k);
        means.extend(to_vec(mu)?);
    }
    let latent = |idx: &[usize], device: &Device| {
        let v: Vec<f32> = idx
            .iter()
            .flat_map(|&i| means[i * k..(i + 1) * k].iter().copied())
            .collect();
        Tensor::<2>::from_data(TensorData::new(v, [idx.len(), k]), device)
    };
    let hot = |idx: &[usize], device: &Device| {
        let mut h = vec![0.0f32; idx.len() * ACTIONS];
        for (r, &i) in idx.iter().enumerate() {
            h[r * ACTIONS + usize::from(data.actions[i]).min(ACTIONS - 1)] = 1.0;
        }
        Tensor::<2>::from_data(TensorData::new(h, [idx.len(), ACTIONS]), device)
    };
    let bc_loss = |m: &Mlp, idx: &[usize]| {
        let logits = m.forward(latent(idx, &device));
        (log_softmax(logits, 1) * hot(idx, &device))
            .sum_dim(1)
            .mean()
            .neg()
    };
    let init = Mlp::init(
        &config.policy(),
        seed::derive(seed, "darla/policy"),
        &device,
    );
    let (policy, bc_final, c) = fit(
        init,
        train,
        bc_loop,
        seed::derive(seed, "darla/bc/batches"),
        &bc_loss,
        &mut |i, l| progress(done + i, l),
    );
    curve.extend(c.into_iter().map(|(i, l)| (done + i, l)));

    let params = DarlaParams {
        config: config.clone(),
        dae: dae.to_params()?,
        encoder: vae.encoder.to_params()?,
        decoder: vae.decoder.to_params()?,
        policy: policy.to_params()?,
    };
    params.validate()?;
    let held: Vec<usize> = (train..n_all).collect();
    let frozen = FrozenDarla::new(&params)?;
    let (mut dae_se, mut vae_se, mut right, mut kl) = (0.0f64, 0.0f64, 0usize, vec![0.0f64; k]);
    let (mut seen_se, mut mean_se) = (0.0f64, 0.0f64);
    let mean_frame = frames(data, &held, &plain).mean_dim(0);
    let through = |t: Tensor<2>| config.perceptual.features(&frozen.dae, t);
    for chunk in held.chunks(1024) {
        let x = frames(data, chunk, &plain);
        let r = frozen.reconstruct(x.clone());
        let sq = |a: Tensor<2>, b: Tensor<2>| {
            to_vec((a - b).powi_scalar(2).sum()).map(|v| f64::from(v[0]))
        };
        let seen = through(x.clone());
        seen_se += sq(through(r.vae.clone()), seen.clone())?;
        let mean = mean_frame.clone().repeat_dim(0, chunk.len());
        mean_se += sq(through(mean), seen)?;
        dae_se += sq(r.dae, x.clone())?;
        vae_se += sq(r.vae, x.clone())?;
        let (mu, logvar) = encode(&frozen.encoder, x, k);
        let (mu, logvar) = (to_vec(mu)?, to_vec(logvar)?);
        for (j, (m, l)) in mu.iter().zip(&logvar).enumerate() {
            kl[j % k] += 0.5 * f64::from(l.exp() + m * m - l - 1.0);
        }
        let logits = to_vec(frozen.policy.forward(latent(chunk, &plain)))?;
        for (row, &i) in logits.chunks(ACTIONS).zip(chunk) {
            let best = crate::platformer::planner::greedy_actions(row, ACTIONS)[0];
            right += usize::from(best == data.actions[i]);
        }
    }
    let h = held.len().max(1) as f64;
    let holdout = serde_json::json!({
        "frames": held.len(),
        "dae_pixel_mse": dae_se / (h * PIXELS as f64),
        "vae_pixel_mse": vae_se / (h * PIXELS as f64),
        // The VAE's own error (through the DAE, per frame), and the mean frame's there.
        "vae_perceptual_se": seen_se / h,
        "mean_frame_perceptual_se": mean_se / h,
        "active_latents": kl.iter().filter(|&&v| v / h > 0.01).count(),
        "action_accuracy": right as f64 / h,
        "final_losses": {"dae": dae_final, "vae": vae_final, "bc": bc_final},
    });
    Ok((
        params,
        SupervisedReport {
            iterations: done + bc_loop.iterations,
            final_loss: bc_final,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout,
        },
    ))
}

/// The beta-VAE being trained.
#[derive(Module, Debug)]
struct Vae {
    encoder: Mlp,
    decoder: Mlp,
}

/// Frames as each autoencoder gives them back, `[n, PIXELS]`.
#[derive(Debug)]
pub struct Reconstructions {
    pub dae: Tensor<2>,
    pub vae: Tensor<2>,
}

/// DARLA for acting and showing: the networks on the plain CPU device.
#[derive(Debug, Clone)]
pub struct FrozenDarla {
    dae: Mlp,
    encoder: Mlp,
    decoder: Mlp,
    policy: Mlp,
    latents: usize,
    device: Device,
}

impl FrozenDarla {
    pub fn new(p: &DarlaParams) -> Result<Self> {
        p.validate()?;
        let device = Device::flex();
        Ok(Self {
            dae: Mlp::from_params(&p.dae, &device),
            encoder: Mlp::from_params(&p.encoder, &device),
            decoder: Mlp::from_params(&p.decoder, &device),
            policy: Mlp::from_params(&p.policy, &device),
            latents: p.config.latents,
            device,
        })
    }

    /// `[n, PIXELS]` frames through the DAE (unmasked) and through the VAE
    /// (decoded from the latent means).
    pub fn reconstruct(&self, x: Tensor<2>) -> Reconstructions {
        let (mu, _) = encode(&self.encoder, x.clone(), self.latents);
        Reconstructions {
            dae: sigmoid(self.dae.forward(x)),
            vae: sigmoid(self.decoder.forward(mu)),
        }
    }

    /// [`FrozenDarla::reconstruct`] of frames given as numbers.
    pub fn reconstruct_frames(&self, frames: &[f32]) -> Result<[Vec<f32>; 2]> {
        let n = frames.len() / PIXELS;
        let x = Tensor::from_data(
            TensorData::new(frames[..n * PIXELS].to_vec(), [n, PIXELS]),
            &self.device,
        );
        let r = self.reconstruct(x);
        Ok([to_vec(r.dae)?, to_vec(r.vae)?])
    }

    /// The cloning head's action probabilities for one whole view (`WHOLE_DIM`).
    pub fn probabilities(&self, view: &[f32]) -> Result<Vec<f32>> {
        let x = Tensor::from_data(
            TensorData::new(view[WHOLE_DIM - PIXELS..WHOLE_DIM].to_vec(), [1, PIXELS]),
            &self.device,
        );
        let (mu, _) = encode(&self.encoder, x, self.latents);
        let p = burn::tensor::activation::softmax(self.policy.forward(mu), 1);
        to_vec(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::collect::collect_data;
    use crate::platformer::collect::dataset_world;
    use crate::platformer::config::PlatformerExperiment;
    use crate::platformer::data::clone_data;

    /// A short run on exploration frames: the DAE reconstructs held-out
    /// frames far better than their mean frame would, the VAE (seen through
    /// the DAE, as it is trained) better than the mean too while using its
    /// latents; the weights survive a round trip
    /// and clone into a policy with valid probabilities.
    #[test]
    fn autoencoders_learn_frames_and_the_head_clones_actions() {
        let mut exp = PlatformerExperiment::default();
        exp.explore.trajectories = 30;
        exp.env.max_steps = 200;
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = collect_data(&exp, level, 2, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("world");
        let d = clone_data(&env, &data.trajectories, 3000, 1);
        let small = |iterations, lr| SupervisedConfig {
            iterations,
            lr,
            holdout: 0.1,
            ..SupervisedConfig::sized(iterations, 32, 3000)
        };
        let (dae, vae, bc) = (small(400, 1e-3), small(600, 1e-3), small(200, 1e-3));
        let (p, report) = train_darla(
            &d,
            &DarlaConfig::default(),
            [&dae, &vae, &bc],
            3,
            &mut |_, _| {},
        )
        .expect("trains");
        let h = &report.holdout;
        eprintln!("darla: {h}");
        // The held-out frames' spread about their mean frame.
        let n = d.actions.len();
        let held: Vec<usize> = (dae.split(n)..n).collect();
        let x = to_vec(frames(&d, &held, &Device::flex())).expect("floats");
        let mut mean = vec![0.0f64; PIXELS];
        for f in x.chunks(PIXELS) {
            for (m, &v) in mean.iter_mut().zip(f) {
                *m += f64::from(v) / held.len() as f64;
            }
        }
        let spread = x
            .chunks(PIXELS)
            .flat_map(|f| {
                f.iter()
                    .zip(&mean)
                    .map(|(&v, m)| (f64::from(v) - m).powi(2))
            })
            .sum::<f64>()
            / x.len() as f64;
        let mse = |k: &str| h[k].as_f64().expect("mse");
        assert!(
            mse("dae_pixel_mse") < 0.5 * spread,
            "{h} vs spread {spread}"
        );
        // The VAE is fitted through the DAE, and there it beats the mean frame.
        assert!(
            mse("vae_perceptual_se") < 0.8 * mse("mean_frame_perceptual_se"),
            "{h}"
        );
        assert!(h["active_latents"].as_u64() > Some(0), "{h}");
        let back: DarlaParams =
            serde_json::from_str(&serde_json::to_string(&p).expect("json")).expect("parses");
        assert_eq!(back, p);
        let frozen = FrozenDarla::new(&back).expect("valid");
        let view: Vec<f32> = d.views[..WHOLE_DIM]
            .iter()
            .map(|&b| f32::from(b) / 255.0)
            .collect();
        let probs = frozen.probabilities(&view).expect("probabilities");
        assert_eq!(probs.len(), ACTIONS);
        assert!((probs.iter().sum::<f32>() - 1.0).abs() < 1e-4, "{probs:?}");
        let mut bad = p.clone();
        bad.encoder.pop();
        assert!(bad.validate().is_err());
    }
}
