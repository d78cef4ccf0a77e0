//! RUDDER (Arjona-Medina et al.), the paper's LSTM baseline, for any world:
//! an LSTM reads one feature vector per step and predicts the trajectory's
//! final return after every step; the reward it redistributes to step `t` is
//! the change of that prediction, `f(tau_1..t) - f(tau_1..t-1)`. MPC then
//! maximises the sum of those over a plan, which is the prediction after the
//! plan minus the one before it, with the same planner as every method.
//!
//! A world supplies the features ([`StepFeatures`]); the reacher feeds its
//! hand's sub-region shares directly, Mario feeds a CNN's features of the
//! agent's crop (`platformer::rudder`). With `stride` 2 (Mario's appendix) the
//! LSTM reads every second step, in training and in planning alike.

use crate::error::{Error, Result};
use crate::layer::LayerParams;
use crate::layer::{check_linear, linear_export, linear_init, linear_module};
use crate::plan::{Dynamics, Plan, PlannerConfig, Scorer, plan};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};
use sap_envs::Invalid;
use sap_envs::seed::{self, Rng};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RudderConfig {
    /// LSTM units (the issue: 64).
    pub hidden: usize,
    /// The LSTM reads every `stride`-th step of an episode (reacher: 1;
    /// Mario's appendix down-samples its trajectories by 2).
    pub stride: usize,
}

impl Default for RudderConfig {
    fn default() -> Self {
        Self {
            hidden: 64,
            stride: 1,
        }
    }
}

impl RudderConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=1024).contains(&self.hidden) {
            return Err(Invalid(format!(
                "hidden = {} is outside 1..=1024",
                self.hidden
            )));
        }
        if !(1..=16).contains(&self.stride) {
            return Err(Invalid(format!(
                "stride = {} is outside 1..=16",
                self.stride
            )));
        }
        Ok(())
    }
}

/// The LSTM's weights. Gates are laid out `[input, forget, cell, output]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RudderParams {
    pub config: RudderConfig,
    pub features: usize,
    /// `features -> 4 * hidden`, with the gates' biases.
    pub input: LayerParams,
    /// `hidden -> 4 * hidden`.
    pub recurrent: LayerParams,
    /// `hidden -> 1`: the predicted return.
    pub out: LayerParams,
}

impl RudderParams {
    pub fn init(config: &RudderConfig, features: usize, seed: u64) -> Self {
        let mut rng = seed::rng(seed);
        let h = config.hidden;
        let mut input = linear_init(&mut rng, features, 4 * h);
        // A forget-gate bias of 1 keeps the memory at the start of training.
        input.bias[h..2 * h].iter_mut().for_each(|b| *b = 1.0);
        Self {
            input,
            recurrent: linear_init(&mut rng, h, 4 * h),
            out: linear_init(&mut rng, h, 1),
            config: config.clone(),
            features,
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        let h = self.config.hidden;
        check_linear(&self.input, self.features, 4 * h, "input")?;
        check_linear(&self.recurrent, h, 4 * h, "recurrent")?;
        check_linear(&self.out, h, 1, "out")
    }

    /// The same LSTM predicting `k` times the return (to fold a training
    /// label scale into the weights).
    pub fn scaled(mut self, k: f32) -> Self {
        self.out.weight.iter_mut().for_each(|w| *w *= k);
        self.out.bias.iter_mut().for_each(|b| *b *= k);
        self
    }
}

impl crate::checkpoint::Checked for RudderParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

/// Steps per block of [`RudderNet::forward`].
const BLOCK: usize = 32;

#[derive(Module, Debug)]
pub struct RudderNet {
    input: Linear,
    recurrent: Linear,
    out: Linear,
}

impl RudderNet {
    pub fn new(p: &RudderParams, device: &Device) -> Self {
        Self {
            input: linear_module(&p.input, device),
            recurrent: linear_module(&p.recurrent, device),
            out: linear_module(&p.out, device),
        }
    }

    /// `[n, steps, features]` -> the predicted return after every step `[n, steps]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [n, steps, f] = x.dims();
        let hidden = self.recurrent.weight.val().dims()[0];
        let device = x.device();
        let z_in: Tensor<3> =
            self.input
                .forward(x.reshape([n * steps, f]))
                .reshape([n, steps, 4 * hidden]);
        let mut h = Tensor::<2>::zeros([n, hidden], &device);
        let mut c = Tensor::<2>::zeros([n, hidden], &device);
        let mut outs = Vec::with_capacity(steps);
        // A slice's gradient is as large as what it was cut from, so the
        // steps are cut from blocks of `BLOCK` rather than from the whole
        // sequence: backward then costs O(steps^2 / BLOCK), not O(steps^2).
        let mut block = z_in.clone();
        for t in 0..steps {
            if t % BLOCK == 0 {
                let end = (t + BLOCK).min(steps);
                block = z_in.clone().slice([0..n, t..end, 0..4 * hidden]);
            }
            let k = t % BLOCK;
            let z = block
                .clone()
                .slice([0..n, k..k + 1, 0..4 * hidden])
                .reshape([n, 4 * hidden])
                + self.recurrent.forward(h);
            let gate = |k: usize| z.clone().slice([0..n, k * hidden..(k + 1) * hidden]);
            let (i, fg, g, o) = (
                sigmoid(gate(0)),
                sigmoid(gate(1)),
                tanh(gate(2)),
                sigmoid(gate(3)),
            );
            c = fg * c + i * g;
            h = o * tanh(c.clone());
            outs.push(self.out.forward(h.clone()));
        }
        Tensor::cat(outs, 1)
    }

    pub fn export(&self, config: &RudderConfig, features: usize) -> Result<RudderParams> {
        Ok(RudderParams {
            config: config.clone(),
            features,
            input: linear_export(&self.input)?,
            recurrent: linear_export(&self.recurrent)?,
            out: linear_export(&self.out)?,
        })
    }
}

/// A batch of sequences padded to the longest: a mask of their real steps
/// `[n, steps]`, each one's last real step one-hot, and the returns `[n, 1]`.
#[derive(Debug)]
pub struct Padded {
    pub steps: usize,
    pub mask: Tensor<2>,
    pub last: Tensor<2>,
    pub returns: Tensor<2>,
}

impl Padded {
    /// `lens[j]` real steps of sequence `j`, returns `y`.
    pub fn new(lens: &[usize], y: Vec<f32>, device: &Device) -> Self {
        let n = lens.len();
        let steps = lens.iter().copied().max().unwrap_or(0).max(1);
        let (mut mask, mut last) = (vec![0.0; n * steps], vec![0.0; n * steps]);
        for (j, &len) in lens.iter().enumerate() {
            mask[j * steps..j * steps + len].fill(1.0);
            if len > 0 {
                last[j * steps + len - 1] = 1.0;
            }
        }
        let t2 = |v: Vec<f32>, w: usize| Tensor::from_data(TensorData::new(v, [n, w]), device);
        Self {
            steps,
            mask: t2(mask, steps),
            last: t2(last, steps),
            returns: t2(y, 1),
        }
    }

    /// RUDDER's losses on predictions `[n, steps]`: the squared error of the
    /// return after every real step (its auxiliary loss) plus, weighted as
    /// much again, after the last one (its main loss).
    pub fn loss(&self, predictions: Tensor<2>) -> Tensor<1> {
        let n = self.returns.dims()[0];
        let err = (predictions - self.returns.clone()).powi_scalar(2);
        let every = (err.clone() * self.mask.clone()).sum() / self.mask.clone().sum();
        let at_end = (err * self.last.clone()).sum() / (n as f32);
        every + at_end
    }
}

/// Every trajectory's step features, `[steps][features]` flat, with its return.
#[derive(Debug)]
pub struct RudderData {
    pub features: usize,
    pub sequences: Vec<Vec<f32>>,
    pub returns: Vec<f32>,
}

impl RudderData {
    /// The sequences `idx` as `[n, steps, f]` and their padding.
    fn batch(&self, idx: &[usize], device: &Device) -> (Tensor<3>, Padded) {
        let f = self.features;
        let lens: Vec<usize> = idx.iter().map(|&i| self.sequences[i].len() / f).collect();
        let y = idx.iter().map(|&i| self.returns[i]).collect();
        let pad = Padded::new(&lens, y, device);
        let (n, steps) = (idx.len(), pad.steps);
        let mut x = vec![0.0; n * steps * f];
        for (j, &i) in idx.iter().enumerate() {
            let seq = &self.sequences[i];
            x[j * steps * f..j * steps * f + seq.len()].copy_from_slice(seq);
        }
        (
            Tensor::from_data(TensorData::new(x, [n, steps, f]), device),
            pad,
        )
    }
}

/// The held-out figure of a trained LSTM: the last prediction's RMSE over
/// `(final prediction, return)` pairs and, as a scale, the returns' own
/// standard deviation.
pub fn holdout(pairs: &[(f32, f32)]) -> serde_json::Value {
    let k = pairs.len().max(1) as f64;
    let mean = pairs.iter().map(|&(_, y)| f64::from(y)).sum::<f64>() / k;
    let (mut se, mut var) = (0.0f64, 0.0f64);
    for &(p, y) in pairs {
        se += (f64::from(p) - f64::from(y)).powi(2);
        var += (f64::from(y) - mean).powi(2);
    }
    serde_json::json!({
        "trajectories": pairs.len(),
        "final_rmse": (se / k).sqrt(),
        "return_std": (var / k).sqrt(),
    })
}

/// Trains the LSTM on feature sequences (the reacher's) with [`Padded::loss`].
pub fn train_rudder(
    data: &RudderData,
    config: &RudderConfig,
    train: &crate::supervised::SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(RudderParams, crate::supervised::SupervisedReport)> {
    config.validate()?;
    train.validate()?;
    let n = data.sequences.len().min(train.samples);
    if n < 2 {
        return Err(Error::data(format!(
            "{n} trajectories are too few to train on"
        )));
    }
    let start = std::time::Instant::now();
    let device = Device::flex().autodiff();
    let init = RudderParams::init(
        config,
        data.features,
        seed::derive(seed, "reacher/rudder/init"),
    );
    let split = train.split(n);
    let loss = |m: &RudderNet, idx: &[usize]| {
        let (x, pad) = data.batch(idx, &device);
        pad.loss(m.forward(x))
    };
    let (net, final_loss, curve) = crate::supervised::fit(
        RudderNet::new(&init, &device),
        split,
        train,
        seed::derive(seed, "reacher/rudder/batches"),
        &loss,
        progress,
    );
    let params = net.export(config, data.features)?;
    let frozen = FrozenRudder::new(&params)?;
    let pairs: Vec<(f32, f32)> = (split..n)
        .map(|i| {
            let m = data.sequences[i]
                .chunks(data.features)
                .fold(frozen.start(), |m, step| frozen.step(&m, step));
            (m.prediction, data.returns[i])
        })
        .collect();
    Ok((
        params,
        crate::supervised::SupervisedReport {
            iterations: train.iterations,
            final_loss,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout: holdout(&pairs),
        },
    ))
}

/// The LSTM's memory after some steps, and its prediction then.
#[derive(Debug, Clone, PartialEq)]
pub struct Memory {
    /// `h` then `c`.
    state: Arc<[f32]>,
    pub prediction: f32,
}

/// The LSTM in plain loops, one step at a time.
#[derive(Debug, Clone)]
pub struct FrozenRudder {
    params: RudderParams,
}

fn sigmoid1(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl FrozenRudder {
    pub fn new(params: &RudderParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params: params.clone(),
        })
    }

    pub fn features(&self) -> usize {
        self.params.features
    }

    pub fn stride(&self) -> usize {
        self.params.config.stride
    }

    /// Before the first step: no memory, and a prediction of 0 (so the first
    /// step's redistributed reward is its whole prediction).
    pub fn start(&self) -> Memory {
        Memory {
            state: vec![0.0; 2 * self.params.config.hidden].into(),
            prediction: 0.0,
        }
    }

    pub fn step(&self, m: &Memory, x: &[f32]) -> Memory {
        let p = &self.params;
        let hd = p.config.hidden;
        let (h, c) = m.state.split_at(hd);
        let mut z = p.input.bias.clone();
        for (inputs, layer) in [(x, &p.input), (h, &p.recurrent)] {
            for (i, &v) in inputs.iter().enumerate() {
                if v != 0.0 {
                    let row = &layer.weight[i * 4 * hd..(i + 1) * 4 * hd];
                    for (a, w) in z.iter_mut().zip(row) {
                        *a += v * w;
                    }
                }
            }
        }
        for (a, b) in z.iter_mut().zip(&p.recurrent.bias) {
            *a += b;
        }
        let mut next = vec![0.0; 2 * hd];
        let mut y = p.out.bias[0];
        for k in 0..hd {
            let (i, f, g, o) = (
                sigmoid1(z[k]),
                sigmoid1(z[hd + k]),
                z[2 * hd + k].tanh(),
                sigmoid1(z[3 * hd + k]),
            );
            let cell = f * c[k] + i * g;
            let hk = o * cell.tanh();
            next[hd + k] = cell;
            next[k] = hk;
            y += hk * p.out.weight[k];
        }
        Memory {
            state: next.into(),
            prediction: y,
        }
    }
}

/// What a world feeds the LSTM for one step: `width()` numbers describing
/// `state` and the `action` taken there.
pub trait StepFeatures<S> {
    fn width(&self) -> usize;
    fn write(&mut self, state: &S, action: usize, out: &mut [f32]);
}

/// A state with RUDDER's memory of the steps that led to it, and how many
/// steps ago the LSTM last read one (it reads when `phase` is 0).
#[derive(Debug, Clone)]
pub struct Remembered<S> {
    pub state: S,
    pub memory: Memory,
    pub phase: usize,
}

/// One scored step, for the dynamics to reuse: the memory it came from (by
/// identity), the action, the state, and the memory after it.
type Stashed<S> = (usize, usize, S, Memory);

/// The planner scores a batch of (state, action) pairs and then steps the
/// same pairs; the dynamics takes the memories the scorer just computed.
type Stash<S> = Arc<Mutex<Vec<Stashed<S>>>>;

/// Scores a step by its redistributed reward (0 on steps the LSTM skips).
#[derive(Debug)]
pub struct RudderScorer<S, F> {
    pub features: F,
    net: Arc<FrozenRudder>,
    x: Vec<f32>,
    stash: Stash<S>,
}

impl<S, F: StepFeatures<S>> RudderScorer<S, F> {
    pub fn new(features: F, net: Arc<FrozenRudder>) -> Result<Self> {
        let len = features.width();
        if len != net.features() {
            return Err(Error::data(format!(
                "the RUDDER network reads {} features, this world gives {len}",
                net.features(),
            )));
        }
        Ok(Self {
            x: vec![0.0; len],
            features,
            net,
            stash: Arc::default(),
        })
    }

    /// The memory after taking `action` in `s`.
    pub fn after(&mut self, s: &Remembered<S>, action: usize) -> Memory {
        if s.phase != 0 {
            return s.memory.clone();
        }
        self.features.write(&s.state, action, &mut self.x);
        self.net.step(&s.memory, &self.x)
    }
}

fn memory_id(m: &Memory) -> usize {
    Arc::as_ptr(&m.state) as *const f32 as usize
}

impl<S: Clone, F: StepFeatures<S>> Scorer<Remembered<S>> for RudderScorer<S, F> {
    fn score(&mut self, states: &[Remembered<S>], actions: &[usize], out: &mut [f32]) {
        let mut steps = Vec::with_capacity(states.len());
        for ((s, &a), o) in states.iter().zip(actions).zip(out.iter_mut()) {
            let m = self.after(s, a);
            *o = m.prediction - s.memory.prediction;
            steps.push((memory_id(&s.memory), a, s.state.clone(), m));
        }
        if let Ok(mut stash) = self.stash.lock() {
            *stash = steps;
        }
    }
}

/// Any dynamics, carrying RUDDER's memory along the imagined steps.
#[derive(Debug)]
pub struct RudderDynamics<S, F, D> {
    pub inner: D,
    /// Steps the memory when the planning scorer's stash does not hold the step.
    pub scorer: RudderScorer<S, F>,
    stash: Stash<S>,
}

impl<S: Clone + PartialEq, F: StepFeatures<S>, D: Dynamics<S>> Dynamics<Remembered<S>>
    for RudderDynamics<S, F, D>
{
    fn predict(
        &mut self,
        states: &[Remembered<S>],
        actions: &[usize],
    ) -> Vec<(Remembered<S>, f32)> {
        let plain: Vec<S> = states.iter().map(|s| s.state.clone()).collect();
        let next = self.inner.predict(&plain, actions);
        let stash = self
            .stash
            .lock()
            .map(|mut s| std::mem::take(&mut *s))
            .unwrap_or_default();
        let stride = self.scorer.net.stride();
        states
            .iter()
            .zip(actions)
            .zip(next)
            .enumerate()
            .map(|(i, ((s, &a), (state, done)))| {
                let memory = match stash.get(i) {
                    Some((id, b, was, m))
                        if *id == memory_id(&s.memory) && *b == a && *was == s.state =>
                    {
                        m.clone()
                    }
                    _ => self.scorer.after(s, a),
                };
                let phase = (s.phase + 1) % stride;
                (
                    Remembered {
                        state,
                        memory,
                        phase,
                    },
                    done,
                )
            })
            .collect()
    }
}

/// RUDDER's MPC: it remembers the episode's real steps and plans from that
/// memory. Worlds wrap it in their policy (they know how to reach `S`).
pub struct RudderMpc<S, F, D> {
    pub config: PlannerConfig,
    pub scorer: RudderScorer<S, F>,
    pub dynamics: RudderDynamics<S, F, D>,
    /// The memory and phase after the real steps so far.
    now: (Memory, usize),
    start: Memory,
    /// The last decision and the state it planned from, for the explorer.
    pub decision: Option<(Remembered<S>, Plan)>,
}

impl<S, F, D> std::fmt::Debug for RudderMpc<S, F, D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RudderMpc")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl<S: Clone + PartialEq, F: StepFeatures<S>, D: Dynamics<S>> RudderMpc<S, F, D> {
    /// `features` twice: the planning scorer's, and the dynamics' for steps
    /// the scorer did not take.
    pub fn new(
        config: PlannerConfig,
        net: Arc<FrozenRudder>,
        features: [F; 2],
        dynamics: D,
    ) -> Result<Self> {
        let start = net.start();
        let [a, b] = features;
        let scorer = RudderScorer::new(a, net.clone())?;
        let stash = scorer.stash.clone();
        Ok(Self {
            config,
            dynamics: RudderDynamics {
                inner: dynamics,
                scorer: RudderScorer::new(b, net)?,
                stash,
            },
            scorer,
            now: (start.clone(), 0),
            start,
            decision: None,
        })
    }

    pub fn begin_episode(&mut self) {
        self.now = (self.start.clone(), 0);
        self.decision = None;
    }

    /// Plans from `state` (the episode's next real state), remembers the
    /// step it takes, and returns the decision.
    pub fn decide(&mut self, state: S, actions: usize, rng: &mut Rng) -> Plan {
        let here = Remembered {
            state,
            memory: self.now.0.clone(),
            phase: self.now.1,
        };
        let p = plan(
            &self.config,
            actions,
            &mut self.scorer,
            &mut self.dynamics,
            &here,
            rng,
        );
        let stride = self.scorer.net.stride();
        self.now = (
            self.scorer.after(&here, p.action),
            (here.phase + 1) % stride,
        );
        self.decision = Some((here, p.clone()));
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layer::to_vec;
    use rand::Rng as _;

    /// The plain LSTM planning uses is the trained one: burn's predictions
    /// after every step, on random weights and features.
    #[test]
    fn the_plain_lstm_matches_burns() {
        let params = RudderParams::init(&RudderConfig::default(), 37, 2);
        let frozen = FrozenRudder::new(&params).expect("valid");
        let device = Device::flex();
        let net = RudderNet::new(&params, &device);
        let mut rng = seed::rng(3);
        let (n, steps, f) = (2, 7, 37);
        let x: Vec<f32> = (0..n * steps * f)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let want = to_vec(net.forward(Tensor::from_data(
            TensorData::new(x.clone(), [n, steps, f]),
            &device,
        )))
        .expect("floats");
        for b in 0..n {
            let mut m = frozen.start();
            for t in 0..steps {
                let at = (b * steps + t) * f;
                m = frozen.step(&m, &x[at..at + f]);
                let w = want[b * steps + t];
                assert!(
                    (m.prediction - w).abs() < 1e-4,
                    "step {t}: {} vs {w}",
                    m.prediction
                );
            }
        }
        let mut bad = params.clone();
        bad.recurrent.bias.pop();
        assert!(
            bad.validate()
                .expect_err("short")
                .to_string()
                .contains("recurrent")
        );
    }

    /// A counter world: the state is a number, an action adds itself to it.
    #[derive(Debug)]
    struct Add;
    impl Dynamics<i32> for Add {
        fn predict(&mut self, states: &[i32], actions: &[usize]) -> Vec<(i32, f32)> {
            states
                .iter()
                .zip(actions)
                .map(|(&s, &a)| (s + a as i32, 0.0))
                .collect()
        }
    }
    #[derive(Debug)]
    struct OneHot;
    impl StepFeatures<i32> for OneHot {
        fn width(&self) -> usize {
            3
        }
        fn write(&mut self, _: &i32, action: usize, out: &mut [f32]) {
            out.fill(0.0);
            out[action] = 1.0;
        }
    }

    /// With stride 2 the LSTM reads every second step: in between, a step
    /// scores 0 and leaves the memory; the real memory follows the steps
    /// taken, and the planner's summed scores are the prediction's change.
    #[test]
    fn a_stride_skips_steps_in_planning_and_in_memory() {
        let config = RudderConfig {
            hidden: 8,
            stride: 2,
        };
        let net = Arc::new(FrozenRudder::new(&RudderParams::init(&config, 3, 4)).expect("valid"));
        let plan = PlannerConfig {
            horizon: 3,
            samples: 27,
            ..PlannerConfig::default()
        };
        let mut mpc = RudderMpc::new(plan, net.clone(), [OneHot, OneHot], Add).expect("mpc");
        let mut rng = seed::rng(0);
        let p = mpc.decide(0, 3, &mut rng);
        // Steps 0 and 2 of a plan are read: its value is f(a0, a2) - f().
        let (a0, a2) = (p.best[0], p.best[2]);
        let mut x = [0.0; 3];
        x[a0] = 1.0;
        let m0 = net.step(&net.start(), &x);
        x = [0.0; 3];
        x[a2] = 1.0;
        let m2 = net.step(&m0, &x);
        assert!(
            (p.best_value - m2.prediction).abs() < 1e-5,
            "{} vs {}",
            p.best_value,
            m2.prediction
        );
        // The real memory took the first action; the next step is skipped.
        assert_eq!(mpc.now.0, m0);
        assert_eq!(mpc.now.1, 1);
        let before = mpc.now.0.clone();
        mpc.decide(p.action as i32, 3, &mut rng);
        assert_eq!(mpc.now.0, before);
        assert_eq!(mpc.now.1, 0);
    }
}
