//! RUDDER (Arjona-Medina et al.), the paper's third baseline: an LSTM of 64
//! units reads one feature vector per step and predicts the trajectory's
//! final return after every step; the reward it redistributes to step `t`
//! is the change of that prediction, `f(tau_1..t) - f(tau_1..t-1)`. MPC then
//! maximises the sum of those over a plan, which is the prediction after the
//! plan minus the one before it, with the same planner as every method.
//!
//! A step's features are what the hand sees and does: the share of solid
//! voxels in each of its 26 sub-regions, the action one-hot and the last move.

use crate::error::{Error, Result};
use crate::eval::MpcPolicy;
use crate::layer::LayerParams;
use crate::layer::{check_linear, linear_export, linear_init, linear_module};
use crate::plan::{Dynamics, Plan, PlannerConfig, Scorer};
use crate::rollout::{Decision, Explained, imagine};
use crate::supervised::{SupervisedConfig, SupervisedReport, fit};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};
use sap_datasets::{Policy, Trajectory};
use sap_envs::Invalid;
use sap_envs::reacher::{ACTION_NAMES, Reacher, ReacherState};
use sap_envs::seed::{self, Rng};
use sap_envs::{ContingentView, Env};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

const ACTIONS: usize = ACTION_NAMES.len();

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RudderConfig {
    /// LSTM units (the issue: 64).
    pub hidden: usize,
}

impl Default for RudderConfig {
    fn default() -> Self {
        Self { hidden: 64 }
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
        Ok(())
    }
}

/// Values per step of [`write_features`] in `env`.
pub fn feature_len(env: &Reacher) -> usize {
    env.view_shape().regions + ACTIONS + 3
}

/// One step's features: the solid share of each sub-region around the
/// hand, the action one-hot and the last move.
pub fn write_features(env: &Reacher, state: &ReacherState, action: usize, out: &mut [f32]) {
    let regions = env.view_shape().regions;
    env.write_region_shares(state.hand.map(i32::from), &mut out[..regions]);
    let rest = &mut out[regions..];
    rest[..ACTIONS].fill(0.0);
    rest[action] = 1.0;
    for k in 0..3 {
        rest[ACTIONS + k] = f32::from(state.moves[0][k]);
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
}

impl crate::checkpoint::Checked for RudderParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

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
        for t in 0..steps {
            let z = z_in
                .clone()
                .slice([0..n, t..t + 1, 0..4 * hidden])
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

/// Every trajectory's step features, `[steps][features]` flat, with its return.
#[derive(Debug)]
pub struct RudderData {
    pub features: usize,
    pub sequences: Vec<Vec<f32>>,
    pub returns: Vec<f32>,
}

impl RudderData {
    pub fn new(env: &Reacher, trajectories: &[Trajectory<ReacherState>]) -> Self {
        let width = feature_len(env);
        let sequences = trajectories
            .iter()
            .map(|t| {
                let mut seq = vec![0.0; t.len() * width];
                for (k, (s, &a)) in t.states.iter().zip(&t.actions).enumerate() {
                    write_features(env, s, usize::from(a), &mut seq[k * width..(k + 1) * width]);
                }
                seq
            })
            .collect();
        Self {
            features: width,
            sequences,
            returns: trajectories.iter().map(|t| t.terminal_reward).collect(),
        }
    }

    /// The sequences `idx` padded to the longest (`[n, steps, f]`), a mask of
    /// their real steps, each one's last real step one-hot, and the returns.
    fn batch(
        &self,
        idx: &[usize],
        device: &Device,
    ) -> (Tensor<3>, Tensor<2>, Tensor<2>, Tensor<2>) {
        let f = self.features;
        let steps = idx
            .iter()
            .map(|&i| self.sequences[i].len() / f)
            .max()
            .unwrap_or(0)
            .max(1);
        let n = idx.len();
        let (mut x, mut mask, mut last) = (
            vec![0.0; n * steps * f],
            vec![0.0; n * steps],
            vec![0.0; n * steps],
        );
        for (j, &i) in idx.iter().enumerate() {
            let seq = &self.sequences[i];
            let len = seq.len() / f;
            x[j * steps * f..j * steps * f + seq.len()].copy_from_slice(seq);
            mask[j * steps..j * steps + len].fill(1.0);
            if len > 0 {
                last[j * steps + len - 1] = 1.0;
            }
        }
        let y: Vec<f32> = idx.iter().map(|&i| self.returns[i]).collect();
        let t2 = |v: Vec<f32>, w: usize| Tensor::from_data(TensorData::new(v, [n, w]), device);
        (
            Tensor::from_data(TensorData::new(x, [n, steps, f]), device),
            t2(mask, steps),
            t2(last, steps),
            t2(y, 1),
        )
    }
}

/// Trains the LSTM to predict each trajectory's return after every step
/// (RUDDER's auxiliary loss) and, weighted as much again, after its last
/// step (its main loss). The held-out figure is the last prediction's RMSE
/// and, as a scale, the returns' own standard deviation.
pub fn train_rudder(
    data: &RudderData,
    config: &RudderConfig,
    train: &SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(RudderParams, SupervisedReport)> {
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
        let (x, mask, last, y) = data.batch(idx, &device);
        let err = (m.forward(x) - y).powi_scalar(2);
        let every = (err.clone() * mask.clone()).sum() / mask.sum();
        let at_end = (err * last).sum() / (idx.len() as f32);
        every + at_end
    };
    let (net, final_loss, curve) = fit(
        RudderNet::new(&init, &device),
        split,
        train,
        seed::derive(seed, "reacher/rudder/batches"),
        &loss,
        progress,
    );
    let params = net.export(config, data.features)?;
    let frozen = FrozenRudder::new(&params)?;
    let (mut se, mut var) = (0.0f64, 0.0f64);
    let held: Vec<usize> = (split..n).collect();
    let mean = held
        .iter()
        .map(|&i| f64::from(data.returns[i]))
        .sum::<f64>()
        / held.len().max(1) as f64;
    for &i in &held {
        let mut m = frozen.start();
        for step in data.sequences[i].chunks(data.features) {
            m = frozen.step(&m, step);
        }
        let y = f64::from(data.returns[i]);
        se += (f64::from(m.prediction) - y).powi(2);
        var += (y - mean).powi(2);
    }
    let k = held.len().max(1) as f64;
    let holdout = serde_json::json!({
        "trajectories": held.len(),
        "final_rmse": (se / k).sqrt(),
        "return_std": (var / k).sqrt(),
    });
    Ok((
        params,
        SupervisedReport {
            iterations: train.iterations,
            final_loss,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout,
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

/// A reacher state with RUDDER's memory of the steps that led to it.
#[derive(Debug, Clone)]
pub struct Remembered {
    pub state: ReacherState,
    pub memory: Memory,
}

/// Which LSTM step a memory came from: the memory before it (by identity),
/// the hand and the action.
type StepKey = (usize, [i16; 3], usize);

/// The steps the scorer just took, for the dynamics to reuse: the planner
/// scores a batch of (state, action) pairs and then steps the same pairs.
type Stash = Arc<std::sync::Mutex<Vec<(StepKey, Memory)>>>;

/// Scores a step by its redistributed reward.
#[derive(Debug)]
pub struct RudderScorer {
    env: Reacher,
    net: Arc<FrozenRudder>,
    x: Vec<f32>,
    stash: Stash,
}

fn key(s: &Remembered, action: usize) -> StepKey {
    (
        Arc::as_ptr(&s.memory.state) as *const f32 as usize,
        s.state.hand,
        action,
    )
}

impl RudderScorer {
    pub fn new(env: Reacher, net: Arc<FrozenRudder>) -> Result<Self> {
        let len = feature_len(&env);
        if len != net.features() {
            return Err(Error::data(format!(
                "the RUDDER network reads {} features, this world gives {len}",
                net.features(),
            )));
        }
        Ok(Self {
            x: vec![0.0; len],
            env,
            net,
            stash: Stash::default(),
        })
    }

    fn after(&mut self, s: &Remembered, action: usize) -> Memory {
        write_features(&self.env, &s.state, action, &mut self.x);
        self.net.step(&s.memory, &self.x)
    }
}

impl Scorer<Remembered> for RudderScorer {
    fn score(&mut self, states: &[Remembered], actions: &[usize], out: &mut [f32]) {
        let steps: Vec<(StepKey, Memory)> = states
            .iter()
            .zip(actions)
            .map(|(s, &a)| (key(s, a), self.after(s, a)))
            .collect();
        for (((_, m), s), o) in steps.iter().zip(states).zip(out.iter_mut()) {
            *o = m.prediction - s.memory.prediction;
        }
        if let Ok(mut stash) = self.stash.lock() {
            *stash = steps;
        }
    }
}

/// Any reacher dynamics, carrying RUDDER's memory along the imagined steps.
pub struct RudderDynamics {
    inner: Box<dyn Dynamics<ReacherState>>,
    /// Steps the memory when the planning scorer's stash does not hold the step.
    scorer: RudderScorer,
    stash: Stash,
}

impl std::fmt::Debug for RudderDynamics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RudderDynamics").finish_non_exhaustive()
    }
}

impl Dynamics<Remembered> for RudderDynamics {
    fn predict(&mut self, states: &[Remembered], actions: &[usize]) -> Vec<(Remembered, f32)> {
        let plain: Vec<ReacherState> = states.iter().map(|s| s.state.clone()).collect();
        let next = self.inner.predict(&plain, actions);
        let stash = self
            .stash
            .lock()
            .map(|mut s| std::mem::take(&mut *s))
            .unwrap_or_default();
        states
            .iter()
            .zip(actions)
            .zip(next)
            .enumerate()
            .map(|(i, ((s, &a), (state, done)))| {
                let memory = match stash.get(i) {
                    Some((k, m)) if *k == key(s, a) => m.clone(),
                    _ => self.scorer.after(s, a),
                };
                (Remembered { state, memory }, done)
            })
            .collect()
    }
}

/// RUDDER's MPC as a policy: it remembers the episode's real steps and plans
/// from that memory.
#[derive(Debug)]
pub struct RudderPolicy {
    mpc: MpcPolicy<Remembered>,
    memory: Memory,
    last: Option<(ReacherState, usize)>,
    /// The last decision and the state it planned from, for the explorer.
    decision: Option<(Remembered, Plan)>,
    /// Feeds the real steps to the memory.
    scorer: RudderScorer,
    start: Memory,
}

impl RudderPolicy {
    pub fn new(
        plan: PlannerConfig,
        env: &Reacher,
        net: Arc<FrozenRudder>,
        dynamics: Box<dyn Dynamics<ReacherState>>,
    ) -> Result<Self> {
        let start = net.start();
        let scorer = RudderScorer::new(env.clone(), net.clone())?;
        let stash = scorer.stash.clone();
        Ok(Self {
            mpc: MpcPolicy::new(
                plan,
                Box::new(scorer),
                Box::new(RudderDynamics {
                    inner: dynamics,
                    scorer: RudderScorer::new(env.clone(), net.clone())?,
                    stash,
                }),
            ),
            scorer: RudderScorer::new(env.clone(), net)?,
            memory: start.clone(),
            start,
            last: None,
            decision: None,
        })
    }
}

impl Policy<Reacher> for RudderPolicy {
    fn begin_episode(&mut self, _env: &Reacher, _rng: &mut Rng) {
        self.memory = self.start.clone();
        self.last = None;
        self.decision = None;
    }

    fn act(&mut self, env: &Reacher, state: &ReacherState, rng: &mut Rng) -> usize {
        if let Some((s, a)) = self.last.take() {
            let before = Remembered {
                state: s,
                memory: self.memory.clone(),
            };
            self.memory = self.scorer.after(&before, a);
        }
        let here = Remembered {
            state: state.clone(),
            memory: self.memory.clone(),
        };
        let p = crate::plan::plan(
            &self.mpc.config,
            env.spec().action_count(),
            self.mpc.scorer.as_mut(),
            self.mpc.dynamics.as_mut(),
            &here,
            rng,
        );
        self.last = Some((state.clone(), p.action));
        let action = p.action;
        self.decision = Some((here, p));
        action
    }
}

impl Explained<Reacher> for RudderPolicy {
    /// The imagined paths come from the planner's own dynamics, as it planned.
    fn explain(&mut self, env: &Reacher, _state: &ReacherState, keep: usize) -> Option<Decision> {
        let (here, plan) = self.decision.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            imagine(self.mpc.dynamics.as_mut(), &here, actions, |s| {
                env.side_point(s.state.hand.map(i32::from))
            })
        }))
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

    /// Trained on a little exploration data, the LSTM's last prediction
    /// explains much of the held-out returns' spread, and the MPC on its
    /// redistributed rewards makes progress towards the goal.
    #[test]
    fn rudder_learns_to_predict_returns() {
        use crate::reacher::{ReacherExperiment, TRAIN_LEVEL, collect_data};
        let mut exp = ReacherExperiment::default();
        exp.explore.trajectories = 200;
        exp.explore_steps = 80;
        let data = collect_data(&exp, 5, &mut |_| {}).expect("collects");
        let env = exp.world(TRAIN_LEVEL).expect("A");
        let seqs = RudderData::new(&env, &data.trajectories);
        let train = SupervisedConfig {
            iterations: 150,
            batch: 16,
            holdout: 0.2,
            ..ReacherExperiment::default().rudder_train
        };
        let (params, report) =
            train_rudder(&seqs, &RudderConfig::default(), &train, 5, &mut |_, _| {})
                .expect("trains");
        let h = &report.holdout;
        eprintln!("rudder: {h}");
        let (rmse, std) = (
            h["final_rmse"].as_f64().expect("rmse"),
            h["return_std"].as_f64().expect("std"),
        );
        assert!(rmse < 0.8 * std, "{h}");
        // 60 steps of its MPC (perfect dynamics) from the start move the hand forward.
        let net = Arc::new(FrozenRudder::new(&params).expect("valid"));
        let mut world = env.clone();
        let plan = PlannerConfig {
            samples: 64,
            ..exp.plan.clone()
        };
        let dynamics = Box::new(crate::plan::EnvDynamics::new(world.without_goal()));
        let mut policy = RudderPolicy::new(plan, &world, net, dynamics).expect("policy");
        let mut rng = seed::rng(1);
        world.reset(2);
        policy.begin_episode(&world, &mut rng);
        let y0 = world.state().expect("reset").hand[1];
        for _ in 0..60 {
            let s = world.state().expect("in episode").clone();
            let a = policy.act(&world, &s, &mut rng);
            world.advance(a).expect("steps");
        }
        let y = world.state().expect("stepped").hand[1];
        assert!(y > y0 + 10, "from y {y0} to {y}");
    }
}
