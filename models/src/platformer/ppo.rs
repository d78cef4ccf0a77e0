//! PPO (Schulman et al. 2017) with random network distillation (Burda et al.
//! 2018) on the appendix's small CNN, for any world an [`RlView`] turns into
//! that CNN's input (both Mario backends): the paper's "RL curiosity" baseline (curiosity plus
//! the final sparse reward, trained by interacting with the training level)
//! and, trained on curiosity alone and stopped early, its exploration policy.
//!
//! One loop, top to bottom: `envs` copies of the world step `rollout` times
//! under the current policy; RND's intrinsic reward (how badly a trained
//! predictor matches a fixed random network on the newest frame) and the
//! extrinsic reward get their own value heads and advantages (extrinsic
//! episodic, intrinsic not); then `epochs` passes of `minibatches` clipped
//! policy-gradient steps, and the predictor's steps on the same frames. The
//! networks are the appendix's small CNN trained by its hand-written step
//! ([`ScoreGrad`]) and run by its fast forward ([`FastScorer`]).

use super::net::{ScoreCnnConfig, ScoreCnnParams};
use super::net_grad::ScoreGrad;
use super::net_infer::FastScorer;
use crate::error::{Error, Result};
use crate::im2col::write_patches;
use rand::Rng as _;
use rand::seq::SliceRandom;
use sap_envs::seed;
use sap_envs::{Env, Invalid};
use serde::{Deserialize, Serialize};

/// PPO's and RND's settings (`[ppo]`). The defaults are the SAP authors' RND
/// runs on Mario (`random-network-distillation/run_atari.py`), which follow
/// the RND paper: 32 environments of 128 steps, 4 epochs of 4 minibatches,
/// Adam 1e-4, clip 0.1, entropy 0.001, discounts 0.999 (extrinsic) and 0.99
/// (intrinsic), GAE 0.95, advantage weights 2 and 1, no gradient clipping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Environment steps to train for, all environments together (the
    /// paper's RL baseline: 1e7).
    pub steps: u64,
    pub envs: usize,
    /// Steps each environment takes per update.
    pub rollout: usize,
    pub epochs: usize,
    pub minibatches: usize,
    pub lr: f64,
    pub gamma_ext: f32,
    /// The intrinsic return is not cut at episode ends (RND's non-episodic curiosity).
    pub gamma_int: f32,
    pub gae_lambda: f32,
    /// The probability ratio's clip range.
    pub clip: f32,
    /// Weight of the two value heads' squared errors.
    pub value_coef: f32,
    pub entropy_coef: f32,
    /// Weight of the extrinsic advantage; 0 trains on curiosity alone (the
    /// paper's exploration policy).
    pub ext_coef: f32,
    pub int_coef: f32,
    pub extrinsic: Extrinsic,
    /// The world's reward times this (Mario: 1e-3 per pixel of distance).
    pub extrinsic_scale: f32,
    /// Advantages standardised per minibatch.
    pub normalize_advantages: bool,
    /// Intrinsic rewards divided by the running spread of their discounted sum.
    pub normalize_intrinsic: bool,
    /// RND's frames whitened per pixel by running statistics and clipped to
    /// +-5, which start from `norm_init_steps` random-action steps.
    pub normalize_observations: bool,
    pub norm_init_steps: usize,
    /// Share of each minibatch the predictor trains on (RND: 1 with 32
    /// environments, 0.25 with 128).
    pub predictor_share: f32,
    /// Width of RND's target and predictor outputs (RND: 512).
    pub features: usize,
    /// The CNNs' two conv widths and hidden layer (the appendix's behaviour
    /// cloning network).
    pub channels: [usize; 2],
    pub hidden: usize,
    /// Updates between log lines.
    pub log_every: usize,
}

/// What the extrinsic reward is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Extrinsic {
    /// The episode's summed reward, paid on its last step only (the paper's
    /// "final sparse reward", what SAP learns from).
    Sparse,
    /// The world's per-step reward.
    Dense,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            steps: 10_000_000,
            envs: 32,
            rollout: 128,
            epochs: 4,
            minibatches: 4,
            lr: 1e-4,
            gamma_ext: 0.999,
            gamma_int: 0.99,
            gae_lambda: 0.95,
            clip: 0.1,
            value_coef: 0.5,
            entropy_coef: 0.001,
            ext_coef: 2.0,
            int_coef: 1.0,
            extrinsic: Extrinsic::Sparse,
            extrinsic_scale: 1e-3,
            normalize_advantages: true,
            normalize_intrinsic: true,
            normalize_observations: true,
            norm_init_steps: 4096,
            predictor_share: 1.0,
            features: 512,
            channels: [8, 16],
            hidden: 128,
            log_every: 10,
        }
    }
}

impl PpoConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        let counts = [
            ("envs", self.envs, 1, 4096),
            ("rollout", self.rollout, 1, 65_536),
            ("epochs", self.epochs, 1, 100),
            ("minibatches", self.minibatches, 1, 65_536),
            ("features", self.features, 1, 4096),
            ("hidden", self.hidden, 1, 4096),
            ("channels[0]", self.channels[0], 1, 512),
            ("channels[1]", self.channels[1], 1, 512),
            ("log_every", self.log_every, 1, usize::MAX),
            ("norm_init_steps", self.norm_init_steps, 0, 10_000_000),
        ];
        for (name, v, lo, hi) in counts {
            if !(lo..=hi).contains(&v) {
                return Err(Invalid(format!("{name} = {v} is outside {lo}..={hi}")));
            }
        }
        if self.minibatches > self.envs * self.rollout {
            return Err(Invalid(format!(
                "minibatches = {} exceed the {} steps of an update",
                self.minibatches,
                self.envs * self.rollout
            )));
        }
        if !(1..=10_000_000_000).contains(&self.steps) {
            return Err(Invalid(format!(
                "steps = {} is outside 1..=1e10",
                self.steps
            )));
        }
        let unit = [
            ("gamma_ext", self.gamma_ext),
            ("gamma_int", self.gamma_int),
            ("gae_lambda", self.gae_lambda),
            ("predictor_share", self.predictor_share),
        ];
        for (name, v) in unit {
            if !(0.0..=1.0).contains(&v) {
                return Err(Invalid(format!("{name} = {v} is outside [0, 1]")));
            }
        }
        let weights = [
            ("clip", self.clip),
            ("value_coef", self.value_coef),
            ("entropy_coef", self.entropy_coef),
            ("ext_coef", self.ext_coef),
            ("int_coef", self.int_coef),
            ("extrinsic_scale", self.extrinsic_scale),
        ];
        for (name, v) in weights {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                return Err(Invalid(format!("{name} = {v} is outside [0, 1e6]")));
            }
        }
        if !(self.lr > 0.0 && self.lr <= 1.0) {
            return Err(Invalid(format!("lr = {} is outside (0, 1]", self.lr)));
        }
        Ok(())
    }

    /// Steps per update.
    pub fn batch(&self) -> usize {
        self.envs * self.rollout
    }
}

/// What PPO's networks read of a world: the policy's image (`channels` of
/// `side x side`) and the newest frame RND judges novelty on (one channel).
pub trait RlView<E: Env> {
    /// `(channels, side)` of the policy's image.
    fn shape(&self) -> (usize, usize);

    /// Writes the policy's image and the novelty frame of `state`.
    fn write(&mut self, env: &E, state: &E::State, policy: &mut [f32], novelty: &mut [f32]);
}

/// The policy's outputs: one logit per action, then the extrinsic and the
/// intrinsic value.
pub fn policy_net(
    config: &PpoConfig,
    (channels, side): (usize, usize),
    actions: usize,
) -> ScoreCnnConfig {
    ScoreCnnConfig {
        in_channels: channels,
        side,
        channels: config.channels,
        hidden: config.hidden,
        actions: actions + 2,
        positions: 1,
        ..Default::default()
    }
}

fn rnd_net(config: &PpoConfig, side: usize) -> ScoreCnnConfig {
    ScoreCnnConfig {
        in_channels: 1,
        side,
        channels: config.channels,
        hidden: config.hidden,
        actions: config.features,
        positions: 1,
        ..Default::default()
    }
}

/// Per-element running mean and variance, merged a batch at a time (Chan et al.).
#[derive(Debug, Clone)]
pub struct RunningStats {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
}

impl RunningStats {
    pub fn new(width: usize) -> Self {
        Self {
            mean: vec![0.0; width],
            var: vec![1.0; width],
            count: 1e-4,
        }
    }

    /// Merges `rows` (each `width` numbers).
    pub fn update(&mut self, rows: &[f32]) {
        let w = self.mean.len();
        let n = (rows.len() / w) as f64;
        if n == 0.0 {
            return;
        }
        let mut mean = vec![0.0f64; w];
        for row in rows.chunks(w) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += f64::from(v);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; w];
        for row in rows.chunks(w) {
            for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (f64::from(v) - m).powi(2);
            }
        }
        let total = self.count + n;
        for k in 0..w {
            let delta = mean[k] - self.mean[k];
            let m2 = self.var[k] * self.count + var[k] + delta * delta * self.count * n / total;
            self.mean[k] += delta * n / total;
            self.var[k] = m2 / total;
        }
        self.count = total;
    }

    /// `(v - mean) / std`, clipped to +-5, in place.
    pub fn whiten(&self, rows: &mut [f32]) {
        let w = self.mean.len();
        for row in rows.chunks_mut(w) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.var) {
                *v = ((f64::from(*v) - m) / (s.sqrt() + 1e-8)).clamp(-5.0, 5.0) as f32;
            }
        }
    }

    /// The first element's spread (the intrinsic return's, a width-1 statistic).
    pub fn std(&self) -> f64 {
        self.var[0].sqrt()
    }
}

/// Random network distillation: a fixed random network's outputs on a frame,
/// and a predictor trained to match them on the frames the agent visits; its
/// error is the frame's novelty.
#[derive(Debug)]
pub struct Rnd {
    target: Pair,
    predictor: ScoreGrad,
    fast: Pair,
    obs: RunningStats,
    whiten: bool,
    side: usize,
    scratch: Vec<f32>,
}

impl Rnd {
    pub fn new(config: &PpoConfig, side: usize, seed: u64) -> Self {
        let net = rnd_net(config, side);
        let target = ScoreCnnParams::init(&net, seed::derive(seed, "rnd/target"));
        let predictor = ScoreCnnParams::init(&net, seed::derive(seed, "rnd/predictor"));
        Self {
            target: Pair::new(&target),
            fast: Pair::new(&predictor),
            predictor: ScoreGrad::new(&predictor),
            obs: RunningStats::new(side * side),
            whiten: config.normalize_observations,
            side,
            scratch: vec![],
        }
    }

    fn len(&self) -> usize {
        self.side * self.side
    }

    /// Merges raw frames into the whitening statistics.
    pub fn observe(&mut self, frames: &[f32]) {
        if self.whiten {
            self.obs.update(frames);
        }
    }

    /// Raw frames as the networks read them.
    fn whitened(&self, frames: &[f32]) -> Vec<f32> {
        let mut x = frames.to_vec();
        if self.whiten {
            self.obs.whiten(&mut x);
        }
        x
    }

    /// The novelty of each raw frame: the predictor's mean squared error.
    pub fn novelty(&mut self, frames: &[f32]) -> Vec<f32> {
        let x = self.whitened(frames);
        let n = frames.len() / self.len();
        let (mut t, mut p) = (vec![], vec![]);
        self.target.forward(&x, n, &mut t);
        self.fast.forward(&x, n, &mut p);
        let k = self.target.outputs();
        t.chunks(k)
            .zip(p.chunks(k))
            .map(|(t, p)| t.iter().zip(p).map(|(a, b)| (a - b).powi(2)).sum::<f32>() / k as f32)
            .collect()
    }

    /// Targets and patches of raw frames, for [`Rnd::train_on`].
    fn prepare(&mut self, frames: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let x = self.whitened(frames);
        let mut t = vec![];
        self.target.forward(&x, frames.len() / self.len(), &mut t);
        (x, t)
    }

    /// One predictor step on whitened frames `x` with their targets `t`;
    /// returns the loss.
    fn train_on(&mut self, x: &[f32], t: &[f32], lr: f64) -> f32 {
        let n = x.len() / self.len();
        if n == 0 {
            return 0.0;
        }
        self.scratch.clear();
        for frame in x.chunks(self.len()) {
            write_patches(frame, 1, self.side, &mut self.scratch);
        }
        let k = self.target.outputs();
        let scale = 2.0 / (n * k) as f32;
        self.predictor.step(&self.scratch, n, lr, &mut |out| {
            let loss =
                out.iter().zip(t).map(|(p, t)| (p - t).powi(2)).sum::<f32>() / (n * k) as f32;
            (
                loss,
                out.iter().zip(t).map(|(p, t)| scale * (p - t)).collect(),
            )
        })
    }

    /// One predictor step on raw frames (tests and callers outside the loop).
    pub fn train(&mut self, frames: &[f32], lr: f64) -> Result<f32> {
        let (x, t) = self.prepare(frames);
        let loss = self.train_on(&x, &t, lr);
        self.refresh()?;
        Ok(loss)
    }

    fn refresh(&mut self) -> Result<()> {
        self.fast = Pair::new(&self.predictor.export()?);
        Ok(())
    }
}

/// A network and its copy, running the two halves of a batch on two threads.
#[derive(Debug, Clone)]
struct Pair([FastScorer; 2]);

impl Pair {
    fn new(p: &ScoreCnnParams) -> Self {
        let net = FastScorer::new(p);
        Pair([net.clone(), net])
    }

    fn outputs(&self) -> usize {
        self.0[0].outputs()
    }

    /// `n` inputs of `x` to their outputs in `out`.
    fn forward(&mut self, x: &[f32], n: usize, out: &mut Vec<f32>) {
        let (half, len) = (n.div_ceil(2), x.len() / n.max(1));
        let (xa, xb) = x.split_at(half * len);
        let [a, b] = &mut self.0;
        let mut tail = vec![];
        std::thread::scope(|scope| {
            let other = scope.spawn(|| b.forward(xb, n - half, &mut tail));
            a.forward(xa, half, out);
            other
                .join()
                .unwrap_or_else(|e| std::panic::resume_unwind(e));
        });
        out.extend_from_slice(&tail);
    }
}

/// One update's figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoLog {
    pub steps: u64,
    pub episodes: u64,
    /// Mean summed world reward of the episodes that ended since the last line.
    pub episode_return: f32,
    /// Mean raw intrinsic reward per step of the last update.
    pub intrinsic: f32,
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub approx_kl: f32,
    pub rnd_loss: f32,
    pub seconds: f64,
}

/// A training run's summary (stored in the checkpoint).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoReport {
    pub steps: u64,
    pub updates: u64,
    pub episodes: u64,
    pub seconds: f64,
    pub steps_per_second: f64,
    pub curve: Vec<PpoLog>,
}

/// The softmax of `logits` into `p`; returns `log p`.
fn log_softmax(logits: &[f32], p: &mut [f32]) -> Vec<f32> {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let z: f32 = logits.iter().map(|l| (l - m).exp()).sum();
    let lz = m + z.ln();
    for (q, l) in p.iter_mut().zip(logits) {
        *q = (l - lz).exp();
    }
    logits.iter().map(|l| l - lz).collect()
}

/// Generalised advantage estimates of one environment's `rewards`, time-major
/// with stride `envs`; `cut[t]` stops the return at step `t` (episode ends;
/// all false for the intrinsic return). Returns (advantages, returns).
fn gae(
    rewards: &[f32],
    values: &[f32],
    last: &[f32],
    cut: &[bool],
    (gamma, lambda): (f32, f32),
    envs: usize,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    for (e, &end_value) in last.iter().enumerate().take(envs) {
        let mut running = 0.0;
        let mut next_value = end_value;
        for t in (0..n / envs).rev() {
            let i = t * envs + e;
            let keep = if cut[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * next_value * keep - values[i];
            running = delta + gamma * lambda * keep * running;
            adv[i] = running;
            next_value = values[i];
        }
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// One update's experience, time-major (`t * envs + e`).
#[derive(Debug, Default)]
struct Buffer {
    /// The policy's images.
    images: Vec<f32>,
    /// RND's raw frames of the state each step led to.
    next_frames: Vec<f32>,
    actions: Vec<usize>,
    logp: Vec<f32>,
    v_ext: Vec<f32>,
    v_int: Vec<f32>,
    r_ext: Vec<f32>,
    done: Vec<bool>,
}

/// The environments in flight, with their images and episode accumulators.
struct Fleet<E: Env> {
    envs: Vec<E>,
    images: Vec<f32>,
    frames: Vec<f32>,
    returns: Vec<f32>,
    episodes: u64,
    seed: u64,
}

impl<E: Env> Fleet<E> {
    fn start<V: RlView<E>>(envs: Vec<E>, view: &mut V, seed: u64) -> Result<Self> {
        let (c, side) = view.shape();
        let n = envs.len();
        let mut fleet = Fleet {
            images: vec![0.0; n * c * side * side],
            frames: vec![0.0; n * side * side],
            returns: vec![0.0; n],
            envs,
            episodes: 0,
            seed,
        };
        for e in 0..n {
            fleet.reset(e);
            fleet.write(e, view)?;
        }
        Ok(fleet)
    }

    fn reset(&mut self, e: usize) {
        let s = seed::nth(self.seed, self.episodes);
        self.episodes += 1;
        self.envs[e].reset(s);
        self.returns[e] = 0.0;
    }

    fn write<V: RlView<E>>(&mut self, e: usize, view: &mut V) -> Result<()> {
        let (c, side) = view.shape();
        let (il, fl) = (c * side * side, side * side);
        let state = self.envs[e].state().ok_or(sap_envs::EnvError::NotReset)?;
        view.write(
            &self.envs[e],
            state,
            &mut self.images[e * il..(e + 1) * il],
            &mut self.frames[e * fl..(e + 1) * fl],
        );
        Ok(())
    }

    /// Steps environment `e`; the frame of the state it reached is written
    /// to `next_frame`, and a finished episode is reset (its summed reward
    /// returned) before the environment's image is rewritten.
    fn step<V: RlView<E>>(
        &mut self,
        e: usize,
        action: usize,
        view: &mut V,
        next_frame: &mut [f32],
    ) -> Result<(f32, Option<f32>)> {
        let out = self.envs[e].advance(action)?;
        self.returns[e] += out.reward;
        self.write(e, view)?;
        let fl = next_frame.len();
        next_frame.copy_from_slice(&self.frames[e * fl..(e + 1) * fl]);
        let finished = out.done().then_some(self.returns[e]);
        if out.done() {
            self.reset(e);
            self.write(e, view)?;
        }
        Ok((out.reward, finished))
    }
}

/// PPO with RND trained in the worlds `make` builds (one per environment),
/// read through `view`. Returns the policy network (logits, then the two
/// values) and the run's report; `progress` sees every log line.
pub fn train_ppo<E: Env, V: RlView<E>>(
    make: &dyn Fn() -> Result<E>,
    view: &mut V,
    config: &PpoConfig,
    seed: u64,
    progress: &mut dyn FnMut(&PpoLog),
) -> Result<(ScoreCnnParams, PpoReport)> {
    Error::in_section("ppo", config.validate())?;
    let start = std::time::Instant::now();
    let envs = (0..config.envs)
        .map(|_| make())
        .collect::<Result<Vec<E>>>()?;
    let actions = envs[0].spec().action_count();
    let (c, side) = view.shape();
    let (il, fl) = (c * side * side, side * side);
    let net = policy_net(config, (c, side), actions);
    let mut init = ScoreCnnParams::init(&net, seed::derive(seed, "ppo/init"));
    // Small heads: a near-uniform policy and values near 0 (RND's 0.01 scale).
    init.out.weight.iter_mut().for_each(|w| *w *= 0.01);
    init.out.bias.fill(0.0);
    let mut policy = ScoreGrad::new(&init);
    let mut fast = Pair::new(&init);
    let mut rnd = Rnd::new(config, side, seed);
    let mut rng = seed::rng(seed::derive(seed, "ppo/actions"));
    let mut batches = seed::rng(seed::derive(seed, "ppo/minibatches"));
    let mut fleet = Fleet::start(envs, view, seed::derive(seed, "ppo/episodes"))?;
    let n_env = config.envs;

    // The whitening statistics start from random-action steps.
    if config.normalize_observations && config.norm_init_steps > 0 {
        let mut frames = vec![0.0; config.norm_init_steps * fl];
        for (i, frame) in frames.chunks_mut(fl).enumerate() {
            let a = rng.random_range(0..actions);
            fleet.step(i % n_env, a, view, frame)?;
        }
        rnd.observe(&frames);
    }

    let mut report = PpoReport::default();
    let mut int_filter = vec![0.0f64; n_env];
    let mut int_stats = RunningStats::new(1);
    let (mut finished, mut finished_sum) = (0u64, 0.0f64);
    let mut steps = 0u64;
    let mut out = vec![];
    let mut probs = vec![0.0; actions];
    let mut buf = Buffer::default();
    while steps < config.steps {
        buf.images.clear();
        buf.next_frames.resize(config.batch() * fl, 0.0);
        buf.actions.clear();
        buf.logp.clear();
        buf.v_ext.clear();
        buf.v_int.clear();
        buf.r_ext.clear();
        buf.done.clear();
        for t in 0..config.rollout {
            fast.forward(&fleet.images, n_env, &mut out);
            buf.images.extend_from_slice(&fleet.images);
            for e in 0..n_env {
                let row = &out[e * (actions + 2)..(e + 1) * (actions + 2)];
                let logp = log_softmax(&row[..actions], &mut probs);
                let mut u: f32 = rng.random_range(0.0..1.0);
                let mut a = actions - 1;
                for (k, &q) in probs.iter().enumerate() {
                    if u < q {
                        a = k;
                        break;
                    }
                    u -= q;
                }
                buf.actions.push(a);
                buf.logp.push(logp[a]);
                buf.v_ext.push(row[actions]);
                buf.v_int.push(row[actions + 1]);
                let i = t * n_env + e;
                let (r, end) =
                    fleet.step(e, a, view, &mut buf.next_frames[i * fl..(i + 1) * fl])?;
                let r_ext = match config.extrinsic {
                    Extrinsic::Dense => r,
                    Extrinsic::Sparse => end.unwrap_or(0.0),
                };
                buf.r_ext.push(r_ext * config.extrinsic_scale);
                buf.done.push(end.is_some());
                if let Some(g) = end {
                    finished += 1;
                    finished_sum += f64::from(g);
                }
            }
        }
        steps += config.batch() as u64;
        fast.forward(&fleet.images, n_env, &mut out);
        let last_ext: Vec<f32> = out.chunks(actions + 2).map(|r| r[actions]).collect();
        let last_int: Vec<f32> = out.chunks(actions + 2).map(|r| r[actions + 1]).collect();

        // Intrinsic rewards, normalised by the spread of their discounted sum.
        let raw = rnd.novelty(&buf.next_frames);
        let mut r_int = raw.clone();
        if config.normalize_intrinsic {
            let mut sums = Vec::with_capacity(raw.len());
            for (i, &r) in raw.iter().enumerate() {
                let e = i % n_env;
                int_filter[e] = int_filter[e] * f64::from(config.gamma_int) + f64::from(r);
                sums.push(int_filter[e] as f32);
            }
            int_stats.update(&sums);
            let std = int_stats.std().max(1e-8) as f32;
            r_int.iter_mut().for_each(|r| *r /= std);
        }
        rnd.observe(&buf.next_frames);
        let (adv_ext, ret_ext) = gae(
            &buf.r_ext,
            &buf.v_ext,
            &last_ext,
            &buf.done,
            (config.gamma_ext, config.gae_lambda),
            n_env,
        );
        let never = vec![false; raw.len()];
        let (adv_int, ret_int) = gae(
            &r_int,
            &buf.v_int,
            &last_int,
            &never,
            (config.gamma_int, config.gae_lambda),
            n_env,
        );
        let adv: Vec<f32> = adv_ext
            .iter()
            .zip(&adv_int)
            .map(|(e, i)| config.ext_coef * e + config.int_coef * i)
            .collect();
        // RND trains on the frames whitened with the statistics just updated,
        // so their targets are recomputed rather than taken from `novelty`.
        let (frames_x, frames_t) = rnd.prepare(&buf.next_frames);

        // Epochs of clipped policy-gradient steps on shuffled minibatches.
        let n = config.batch();
        let size = n / config.minibatches;
        let mut order: Vec<usize> = (0..n).collect();
        let mut log = PpoLog::default();
        let mut count = 0.0f32;
        let mut patches = vec![];
        for _ in 0..config.epochs {
            order.shuffle(&mut batches);
            for mb in order.chunks(size).filter(|c| c.len() == size) {
                patches.clear();
                for &i in mb {
                    write_patches(&buf.images[i * il..(i + 1) * il], c, side, &mut patches);
                }
                let mut a: Vec<f32> = mb.iter().map(|&i| adv[i]).collect();
                if config.normalize_advantages {
                    let m = a.iter().sum::<f32>() / a.len() as f32;
                    let s =
                        (a.iter().map(|v| (v - m).powi(2)).sum::<f32>() / a.len() as f32).sqrt();
                    a.iter_mut().for_each(|v| *v = (*v - m) / (s + 1e-8));
                }
                let mut stats = [0.0f32; 4];
                policy.step(&patches, mb.len(), config.lr, &mut |out| {
                    ppo_loss(
                        out,
                        mb,
                        &a,
                        (&buf, &ret_ext, &ret_int),
                        actions,
                        config,
                        &mut stats,
                    )
                });
                log.policy_loss += stats[0];
                log.value_loss += stats[1];
                log.entropy += stats[2];
                log.approx_kl += stats[3];
                // The predictor on a share of the same frames.
                let k = ((mb.len() as f32 * config.predictor_share).round() as usize).min(mb.len());
                let (mut x, mut t) = (Vec::with_capacity(k * fl), vec![]);
                let w = rnd.target.outputs();
                for &i in &mb[..k] {
                    x.extend_from_slice(&frames_x[i * fl..(i + 1) * fl]);
                    t.extend_from_slice(&frames_t[i * w..(i + 1) * w]);
                }
                log.rnd_loss += rnd.train_on(&x, &t, config.lr);
                count += 1.0;
            }
        }
        fast = Pair::new(&policy.export()?);
        rnd.refresh()?;
        report.updates += 1;
        if report.updates % config.log_every as u64 == 0 || steps >= config.steps {
            for v in [
                &mut log.policy_loss,
                &mut log.value_loss,
                &mut log.entropy,
                &mut log.approx_kl,
                &mut log.rnd_loss,
            ] {
                *v /= count.max(1.0);
            }
            log.steps = steps;
            log.episodes = fleet.episodes;
            log.episode_return = if finished > 0 {
                (finished_sum / finished as f64) as f32
            } else {
                f32::NAN
            };
            log.intrinsic = raw.iter().sum::<f32>() / raw.len() as f32;
            log.seconds = start.elapsed().as_secs_f64();
            (finished, finished_sum) = (0, 0.0);
            progress(&log);
            report.curve.push(log);
        }
    }
    report.steps = steps;
    report.episodes = fleet.episodes;
    report.seconds = start.elapsed().as_secs_f64();
    report.steps_per_second = steps as f64 / report.seconds;
    Ok((policy.export()?, report))
}

/// PPO's loss of one minibatch and its gradient with respect to the
/// network's outputs; `stats` gets (policy loss, value loss, entropy, KL).
fn ppo_loss(
    out: &[f32],
    mb: &[usize],
    adv: &[f32],
    (buf, ret_ext, ret_int): (&Buffer, &[f32], &[f32]),
    actions: usize,
    config: &PpoConfig,
    stats: &mut [f32; 4],
) -> (f32, Vec<f32>) {
    let w = actions + 2;
    let n = mb.len() as f32;
    let mut grad = vec![0.0; out.len()];
    let mut p = vec![0.0; actions];
    let (mut pl, mut vl, mut ent, mut kl) = (0.0, 0.0, 0.0, 0.0);
    for (r, &i) in mb.iter().enumerate() {
        let row = &out[r * w..(r + 1) * w];
        let g = &mut grad[r * w..(r + 1) * w];
        let logp = log_softmax(&row[..actions], &mut p);
        let a = buf.actions[i];
        let ratio = (logp[a] - buf.logp[i]).exp();
        let (unclipped, clipped) = (
            ratio * adv[r],
            ratio.clamp(1.0 - config.clip, 1.0 + config.clip) * adv[r],
        );
        pl -= unclipped.min(clipped);
        kl += buf.logp[i] - logp[a];
        // The gradient flows where the unclipped term is the smaller.
        let d_logp = if unclipped <= clipped {
            -adv[r] * ratio
        } else {
            0.0
        };
        let h: f32 = -p.iter().zip(&logp).map(|(q, l)| q * l).sum::<f32>();
        ent += h;
        for j in 0..actions {
            let hot = if j == a { 1.0 } else { 0.0 };
            // d(-c H)/dz_j = c p_j (log p_j + H).
            g[j] = (d_logp * (hot - p[j]) + config.entropy_coef * p[j] * (logp[j] + h)) / n;
        }
        let (de, di) = (row[actions] - ret_ext[i], row[actions + 1] - ret_int[i]);
        vl += 0.5 * (de * de + di * di);
        g[actions] = config.value_coef * de / n;
        g[actions + 1] = config.value_coef * di / n;
    }
    *stats = [pl / n, vl / n, ent / n, kl / n];
    let loss = (pl + config.value_coef * vl - config.entropy_coef * ent) / n;
    (loss, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::{AgentPosition, EnvError, EnvSpec, Info, Observation, Outcome};

    /// A corridor of 8 cells, the agent starting in cell 2: stepping into
    /// cell 0 ends the episode with 0.1, into cell 7 with 1. The optimum goes
    /// right, past the nearer, smaller reward; 20 steps at most.
    #[derive(Debug)]
    struct Corridor {
        spec: EnvSpec,
        state: Option<Cell>,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Cell {
        at: i32,
        step: u32,
    }

    const CELLS: i32 = 8;

    impl Corridor {
        fn new() -> Self {
            Corridor {
                spec: EnvSpec {
                    name: "corridor".into(),
                    action_names: ["left", "right", "stay"].map(String::from).to_vec(),
                    observation_shape: vec![1],
                },
                state: None,
            }
        }
    }

    impl Env for Corridor {
        type State = Cell;

        fn spec(&self) -> &EnvSpec {
            &self.spec
        }

        fn reset(&mut self, _seed: u64) -> (Observation, Info) {
            let s = Cell { at: 2, step: 0 };
            let obs = self.observe(&s);
            self.state = Some(s);
            (obs, Info::new())
        }

        fn advance(&mut self, action: usize) -> Result<Outcome, EnvError> {
            sap_envs::ready_to_advance(self, action)?;
            let s = self.state.as_mut().ok_or(EnvError::NotReset)?;
            s.at += [-1, 1, 0][action];
            s.step += 1;
            let reward = match s.at {
                0 => 0.1,
                x if x == CELLS - 1 => 1.0,
                _ => 0.0,
            };
            let (terminated, truncated) =
                self.status(self.state.as_ref().ok_or(EnvError::NotReset)?);
            Ok(Outcome {
                reward,
                terminated,
                truncated,
            })
        }

        fn state(&self) -> Option<&Cell> {
            self.state.as_ref()
        }

        fn set_state(&mut self, state: &Cell) -> Result<(), EnvError> {
            self.state = Some(state.clone());
            Ok(())
        }

        fn observe(&self, state: &Cell) -> Observation {
            Observation {
                shape: vec![1],
                data: vec![state.at as f32],
            }
        }

        fn info(&self, _: &Cell) -> Info {
            Info::new()
        }

        fn agent_position(&self, state: &Cell) -> AgentPosition {
            AgentPosition {
                x: state.at,
                y: 0,
                z: 0,
            }
        }

        fn status(&self, state: &Cell) -> (bool, bool) {
            let terminated = state.at == 0 || state.at == CELLS - 1;
            (terminated, !terminated && state.step >= 20)
        }

        fn render_state(&self, _: &Cell) -> image::RgbImage {
            image::RgbImage::new(1, 1)
        }
    }

    /// The agent's cell as a lit column of an 8x8 image.
    struct Column;

    fn column(at: i32, out: &mut [f32]) {
        out.fill(0.0);
        for row in out.chunks_mut(CELLS as usize) {
            row[at as usize] = 1.0;
        }
    }

    impl RlView<Corridor> for Column {
        fn shape(&self) -> (usize, usize) {
            (1, CELLS as usize)
        }

        fn write(&mut self, _: &Corridor, state: &Cell, policy: &mut [f32], novelty: &mut [f32]) {
            column(state.at, policy);
            column(state.at, novelty);
        }
    }

    fn tiny(steps: u64) -> PpoConfig {
        PpoConfig {
            steps,
            envs: 16,
            rollout: 32,
            lr: 1e-3,
            extrinsic_scale: 1.0,
            features: 16,
            hidden: 32,
            norm_init_steps: 256,
            log_every: 1,
            ..Default::default()
        }
    }

    /// The greedy action in each inner cell.
    fn greedy(params: &ScoreCnnParams) -> Vec<u8> {
        let mut net = FastScorer::new(params);
        let mut image = vec![0.0; 64];
        let mut out = vec![];
        (1..CELLS - 1)
            .map(|at| {
                column(at, &mut image);
                net.forward(&image, 1, &mut out);
                crate::platformer::planner::greedy_actions(&out[..3], 3)[0]
            })
            .collect()
    }

    #[test]
    fn ppo_walks_past_the_near_reward_to_the_far_one() {
        let make = || Ok(Corridor::new());
        let mut logs = vec![];
        let (params, report) = train_ppo(&make, &mut Column, &tiny(20_000), 3, &mut |l| {
            logs.push(l.clone())
        })
        .expect("trains");
        assert_eq!(report.steps, 20_480, "whole updates of 512 steps");
        // Right from every cell: the shortest way to the larger reward.
        assert_eq!(greedy(&params), vec![1; 6]);
        let last = logs.last().expect("logged");
        assert!(last.episode_return > 0.95, "{last:?}");
        // Early on, random walks find the near reward too.
        assert!(logs[0].episode_return < 0.7, "{:?}", logs[0]);
        // The same seed, the same network.
        let (again, _) =
            train_ppo(&make, &mut Column, &tiny(2_000), 3, &mut |_| {}).expect("trains");
        let (once, _) =
            train_ppo(&make, &mut Column, &tiny(2_000), 3, &mut |_| {}).expect("trains");
        assert_eq!(again, once);
    }

    #[test]
    fn rnd_novelty_falls_on_frames_it_has_seen() {
        let config = PpoConfig {
            features: 32,
            hidden: 64,
            ..Default::default()
        };
        let mut rnd = Rnd::new(&config, 8, 5);
        let frames = |cells: std::ops::Range<i32>| -> Vec<f32> {
            let mut f = vec![0.0; 64 * cells.len()];
            for (k, at) in cells.enumerate() {
                column(at, &mut f[k * 64..(k + 1) * 64]);
            }
            f
        };
        let (seen, unseen) = (frames(0..4), frames(4..8));
        rnd.observe(&frames(0..8));
        let mean = |v: Vec<f32>| v.iter().sum::<f32>() / v.len() as f32;
        let (before_seen, before_unseen) = (mean(rnd.novelty(&seen)), mean(rnd.novelty(&unseen)));
        for _ in 0..300 {
            rnd.train(&seen, 1e-3).expect("trains");
        }
        let (after_seen, after_unseen) = (mean(rnd.novelty(&seen)), mean(rnd.novelty(&unseen)));
        assert!(
            after_seen < 0.05 * before_seen,
            "{before_seen} -> {after_seen}"
        );
        assert!(
            after_seen < 0.2 * after_unseen,
            "seen {after_seen} vs unseen {after_unseen} (before {before_unseen})"
        );
    }

    #[test]
    fn running_stats_match_the_whole_batch() {
        let mut s = RunningStats::new(2);
        let rows: Vec<f32> = (0..40)
            .map(|i| (i as f32 * 0.37).sin() * 3.0 + (i % 2) as f32)
            .collect();
        for part in rows.chunks(8) {
            s.update(part);
        }
        for k in 0..2 {
            let col: Vec<f64> = rows.chunks(2).map(|row| f64::from(row[k])).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!(
                (s.mean[k] - m).abs() < 1e-3 && (s.var[k] - v).abs() < 1e-2,
                "{k}: {} {}",
                s.mean[k],
                s.var[k]
            );
        }
    }

    #[test]
    fn gae_cuts_at_episode_ends_and_bootstraps_the_rest() {
        // One environment, three steps, the episode ending after the second.
        let (adv, ret) = gae(
            &[1.0, 2.0, 3.0],
            &[0.5, 0.5, 0.5],
            &[10.0],
            &[false, true, false],
            (0.9, 1.0),
            1,
        );
        let r2 = 3.0 + 0.9 * 10.0;
        let r1 = 2.0;
        let r0 = 1.0 + 0.9 * r1;
        for (got, want) in ret.iter().zip([r0, r1, r2]) {
            assert!((got - want).abs() < 1e-5, "{ret:?}");
        }
        assert!((adv[0] - (r0 - 0.5)).abs() < 1e-5);
    }
}
