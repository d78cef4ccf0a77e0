//! The reacher's learned dynamics (appendix, "Architectures"): the 15^3
//! voxels around the hand through three 3x3x3 stride-2 convolutions (16, 32,
//! 64 channels) and FC 64; the action one-hot through FC 64; the last three
//! moves through FC 64; the three concatenated through FC 128 to the hand's
//! next move. Trained in burn; planning runs a plain forward that computes
//! the convolutions once per voxel the hand is imagined at, since the
//! voxels around a position do not depend on how the hand got there.

use crate::checkpoint::Checked;
use crate::error::{Error, Result};
use crate::layer::{
    ConvParams, LayerParams, channels_last_rows, check_conv_chain, check_linear, conv_chain,
    conv_out, linear_export, linear_init, linear_module,
};
use crate::plan::Dynamics;
use crate::supervised::{SupervisedConfig, SupervisedReport, fit};
use burn::nn::Linear;
use burn::nn::conv::Conv3d;
use burn::prelude::*;
use burn::tensor::activation::relu;
use sap_datasets::Trajectory;
use sap_envs::Invalid;
use sap_envs::reacher::{ACTION_NAMES, Reacher, ReacherState, signs};
use sap_envs::seed;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

const ACTIONS: usize = ACTION_NAMES.len();
/// The last three moves, three axes each.
const MOVES_LEN: usize = 9;
/// Taps of a 3x3x3 kernel.
const TAPS: usize = ConvParams::<3>::TAPS;

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VoxelDynamicsConfig {
    pub channels: [usize; 3],
    /// Width of each of the three encoders.
    pub encoder: usize,
    pub hidden: usize,
}

impl Default for VoxelDynamicsConfig {
    fn default() -> Self {
        Self {
            channels: [16, 32, 64],
            encoder: 64,
            hidden: 128,
        }
    }
}

impl VoxelDynamicsConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.channels.iter().any(|&c| !(1..=256).contains(&c))
            || !(1..=4096).contains(&self.encoder)
            || !(1..=4096).contains(&self.hidden)
        {
            return Err(Invalid(
                "channels, encoder and hidden must be in 1..=256, 1..=4096, 1..=4096".into(),
            ));
        }
        Ok(())
    }

    /// Values after the last convolution of a `side^3` cube.
    fn flat_len(&self, side: usize) -> usize {
        let o = conv_out(conv_out(conv_out(side)));
        self.channels[2] * o * o * o
    }
}

/// The dynamics network's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VoxelDynamicsParams {
    pub config: VoxelDynamicsConfig,
    /// Side of the input cube (the world's window).
    pub side: usize,
    pub convs: Vec<ConvParams<3>>,
    pub enc_view: LayerParams,
    pub enc_action: LayerParams,
    pub enc_moves: LayerParams,
    pub fc: LayerParams,
    /// The move on x, y, z in voxels.
    pub out: LayerParams,
}

impl VoxelDynamicsParams {
    pub fn init(config: &VoxelDynamicsConfig, side: usize, seed: u64) -> Self {
        let mut rng = seed::rng(seed);
        let convs = conv_chain(&mut rng, 1, &config.channels);
        let e = config.encoder;
        Self {
            convs,
            enc_view: linear_init(&mut rng, config.flat_len(side), e),
            enc_action: linear_init(&mut rng, ACTIONS, e),
            enc_moves: linear_init(&mut rng, MOVES_LEN, e),
            fc: linear_init(&mut rng, 3 * e, config.hidden),
            out: linear_init(&mut rng, config.hidden, 3),
            config: config.clone(),
            side,
        }
    }

    pub fn validate(&self) -> Result<()> {
        let c = &self.config;
        c.validate()?;
        if !(3..=63).contains(&self.side) {
            return Err(Error::data(format!(
                "side = {} is outside 3..=63",
                self.side
            )));
        }
        check_conv_chain(&self.convs, 1, &c.channels)?;
        let e = c.encoder;
        check_linear(&self.enc_view, c.flat_len(self.side), e, "enc_view")?;
        check_linear(&self.enc_action, ACTIONS, e, "enc_action")?;
        check_linear(&self.enc_moves, MOVES_LEN, e, "enc_moves")?;
        check_linear(&self.fc, 3 * e, c.hidden, "fc")?;
        check_linear(&self.out, c.hidden, 3, "out")
    }
}

impl Checked for VoxelDynamicsParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

/// The network in burn, for training.
#[derive(Module, Debug)]
pub struct VoxelDynamicsNet {
    convs: Vec<Conv3d>,
    enc_view: Linear,
    enc_action: Linear,
    enc_moves: Linear,
    fc: Linear,
    out: Linear,
}

impl VoxelDynamicsNet {
    pub fn new(p: &VoxelDynamicsParams, device: &Device) -> Self {
        Self {
            convs: p.convs.iter().map(|c| c.module(device)).collect(),
            enc_view: linear_module(&p.enc_view, device),
            enc_action: linear_module(&p.enc_action, device),
            enc_moves: linear_module(&p.enc_moves, device),
            fc: linear_module(&p.fc, device),
            out: linear_module(&p.out, device),
        }
    }

    /// `cubes [n, 1, s, s, s]`, one-hot `actions [n, 8]`, `moves [n, 9]` -> moves `[n, 3]`.
    pub fn forward(&self, cubes: Tensor<5>, actions: Tensor<2>, moves: Tensor<2>) -> Tensor<2> {
        let mut x = cubes;
        for c in &self.convs {
            x = relu(c.forward(x));
        }
        let h = Tensor::cat(
            vec![
                relu(self.enc_view.forward(x.flatten(1, 4))),
                relu(self.enc_action.forward(actions)),
                relu(self.enc_moves.forward(moves)),
            ],
            1,
        );
        self.out.forward(relu(self.fc.forward(h)))
    }

    pub fn export(&self, config: &VoxelDynamicsConfig, side: usize) -> Result<VoxelDynamicsParams> {
        Ok(VoxelDynamicsParams {
            config: config.clone(),
            side,
            convs: self
                .convs
                .iter()
                .map(ConvParams::<3>::export)
                .collect::<Result<_, _>>()?,
            enc_view: linear_export(&self.enc_view)?,
            enc_action: linear_export(&self.enc_action)?,
            enc_moves: linear_export(&self.enc_moves)?,
            fc: linear_export(&self.fc)?,
            out: linear_export(&self.out)?,
        })
    }
}

/// One step of the data: where the hand was, its last moves, the action and
/// the move that followed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub hand: [i16; 3],
    pub moves: [[i8; 3]; 3],
    pub action: usize,
    pub moved: [i8; 3],
}

impl Transition {
    /// Whether the world stopped the hand on some axis.
    pub fn blocked(&self) -> bool {
        let s = signs(self.action);
        (0..3).any(|k| i32::from(self.moved[k]) != s[k])
    }
}

pub fn transitions(trajectories: &[Trajectory<ReacherState>]) -> Vec<Transition> {
    trajectories
        .iter()
        .flat_map(|t| {
            t.states
                .windows(2)
                .zip(&t.actions)
                .map(|(w, &a)| Transition {
                    hand: w[0].hand,
                    moves: w[0].moves,
                    action: a as usize,
                    moved: w[1].moves[0],
                })
        })
        .collect()
}

fn moves_input(moves: &[[i8; 3]; 3]) -> impl Iterator<Item = f32> + '_ {
    moves.iter().flatten().map(|&m| f32::from(m))
}

/// The network's inputs `(cubes, actions, moves)` and targets for examples
/// `idx`, the cubes cut from `env` (so the data needs no voxels of its own).
fn batch(
    env: &Reacher,
    side: usize,
    data: &[Transition],
    idx: &[usize],
    device: &Device,
) -> (Tensor<5>, Tensor<2>, Tensor<2>, Tensor<2>) {
    let n = idx.len();
    let len = side.pow(3);
    let mut cubes = vec![0.0; n * len];
    let mut actions = vec![0.0; n * ACTIONS];
    let (mut moves, mut target) = (Vec::with_capacity(n * MOVES_LEN), Vec::with_capacity(n * 3));
    for (j, &i) in idx.iter().enumerate() {
        let t = &data[i];
        env.write_cube(t.hand.map(i32::from), &mut cubes[j * len..(j + 1) * len]);
        actions[j * ACTIONS + t.action] = 1.0;
        moves.extend(moves_input(&t.moves));
        target.extend(t.moved.map(f32::from));
    }
    let t2 = |v: Vec<f32>, w: usize| Tensor::from_data(TensorData::new(v, [n, w]), device);
    (
        Tensor::from_data(TensorData::new(cubes, [n, 1, side, side, side]), device),
        t2(actions, ACTIONS),
        t2(moves, MOVES_LEN),
        t2(target, 3),
    )
}

/// Trains the dynamics network on `data`'s transitions in `env` (the
/// training world). The held-out figures are the share of moves predicted
/// exactly (each axis rounded to whole voxels), over all held-out steps and
/// over those where an obstacle stopped the hand.
pub fn train_dynamics(
    env: &Reacher,
    data: &[Transition],
    net: &VoxelDynamicsConfig,
    config: &SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(VoxelDynamicsParams, SupervisedReport)> {
    config.validate()?;
    net.validate()?;
    let side = env.config().window.side();
    if env.cube_len() != side.pow(3) {
        return Err(Error::data("the world's window is not a cube"));
    }
    // An even spread of `samples` examples over the data, kept in order, so
    // the held-out share is whole trajectories at the end.
    let n = data.len().min(config.samples);
    if n < 2 {
        return Err(Error::data(format!(
            "{} transitions are too few to train on",
            data.len()
        )));
    }
    let picked: Vec<Transition> = (0..n).map(|i| data[i * data.len() / n]).collect();
    let start = std::time::Instant::now();
    let device = Device::flex().autodiff();
    let init = VoxelDynamicsParams::init(net, side, seed::derive(seed, "reacher/dynamics/init"));
    let train = config.split(n);
    let loss = |m: &VoxelDynamicsNet, idx: &[usize]| {
        let (c, a, mv, y) = batch(env, side, &picked, idx, &device);
        (m.forward(c, a, mv) - y).powi_scalar(2).sum_dim(1).mean()
    };
    let model = VoxelDynamicsNet::new(&init, &device);
    let (trained, final_loss, curve) = fit(
        model,
        train,
        config,
        seed::derive(seed, "reacher/dynamics/batches"),
        &loss,
        progress,
    );
    let params = trained.export(net, side)?;
    let frozen = FrozenVoxelDynamics::new(&params)?;
    let (mut right, mut blocked, mut blocked_right) = (0usize, 0usize, 0usize);
    let mut cube = vec![0.0; side.pow(3)];
    for t in &picked[train..] {
        env.write_cube(t.hand.map(i32::from), &mut cube);
        let moved = frozen.rounded(&frozen.embed(&cube), t.action, &t.moves, 1);
        let ok = moved == t.moved;
        right += usize::from(ok);
        if t.blocked() {
            blocked += 1;
            blocked_right += usize::from(ok);
        }
    }
    let held = n - train;
    let holdout = serde_json::json!({
        "examples": held,
        "move_accuracy": right as f64 / held.max(1) as f64,
        "blocked_share": blocked as f64 / held.max(1) as f64,
        "blocked_move_accuracy": blocked_right as f64 / blocked.max(1) as f64,
    });
    Ok((
        params,
        SupervisedReport {
            iterations: config.iterations,
            final_loss,
            seconds: start.elapsed().as_secs_f64(),
            curve,
            holdout,
        },
    ))
}

/// `out = b + x W` for a row-major `d_in x d_out` weight.
fn affine(layer: &LayerParams, x: &[f32], out: &mut [f32]) {
    out.copy_from_slice(&layer.bias);
    for (i, &v) in x.iter().enumerate() {
        if v != 0.0 {
            let row = &layer.weight[i * layer.d_output..(i + 1) * layer.d_output];
            for (o, w) in out.iter_mut().zip(row) {
                *o += v * w;
            }
        }
    }
}

fn relu_in_place(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = x.max(0.0));
}

/// The network for planning, in plain loops: [`Self::embed`] once per
/// position, [`Self::rounded`] per imagined step.
#[derive(Debug, Clone)]
pub struct FrozenVoxelDynamics {
    params: VoxelDynamicsParams,
    /// Per convolution, the weights as `[c_in][tap][c_out]` (so the
    /// innermost loop runs over contiguous output channels).
    conv_weights: Vec<Vec<f32>>,
    /// `enc_view`'s rows reordered for the channels-last conv output.
    view_weights: Vec<f32>,
    /// Each action's encoding (the one-hot picks one row).
    action_codes: Vec<Vec<f32>>,
}

impl FrozenVoxelDynamics {
    pub fn new(params: &VoxelDynamicsParams) -> Result<Self> {
        params.validate()?;
        let conv_weights = params.convs.iter().map(ConvParams::channel_major).collect();
        let o = conv_out(conv_out(conv_out(params.side)));
        let (cells, ch, e) = (o * o * o, params.config.channels[2], params.config.encoder);
        let view_weights = channels_last_rows(&params.enc_view.weight, ch, cells, e, false);
        let action_codes = (0..ACTIONS)
            .map(|a| {
                let w = &params.enc_action.weight[a * e..(a + 1) * e];
                w.iter()
                    .zip(&params.enc_action.bias)
                    .map(|(w, b)| (w + b).max(0.0))
                    .collect()
            })
            .collect();
        Ok(Self {
            params: params.clone(),
            conv_weights,
            view_weights,
            action_codes,
        })
    }

    pub fn side(&self) -> usize {
        self.params.side
    }

    /// The view's encoding (after `enc_view` and its ReLU) of one cube
    /// (`side^3` values, `[z][y][x]`).
    pub fn embed(&self, cube: &[f32]) -> Vec<f32> {
        let mut side = self.params.side;
        let mut x = cube.to_vec();
        for (c, w) in self.params.convs.iter().zip(&self.conv_weights) {
            x = conv3_channels_last(c, w, &x, side);
            side = conv_out(side);
        }
        let e = self.params.config.encoder;
        let mut out = self.params.enc_view.bias.clone();
        for (i, &v) in x.iter().enumerate() {
            if v != 0.0 {
                for (o, w) in out.iter_mut().zip(&self.view_weights[i * e..(i + 1) * e]) {
                    *o += v * w;
                }
            }
        }
        relu_in_place(&mut out);
        out
    }

    /// The predicted move (voxels per axis, unrounded).
    pub fn predict(&self, embedding: &[f32], action: usize, moves: &[[i8; 3]; 3]) -> [f32; 3] {
        let p = &self.params;
        let e = p.config.encoder;
        let mut x = vec![0.0; 3 * e];
        x[..e].copy_from_slice(embedding);
        x[e..2 * e].copy_from_slice(&self.action_codes[action]);
        let m: Vec<f32> = moves_input(moves).collect();
        affine(&p.enc_moves, &m, &mut x[2 * e..]);
        relu_in_place(&mut x[2 * e..]);
        let mut h = vec![0.0; p.config.hidden];
        affine(&p.fc, &x, &mut h);
        relu_in_place(&mut h);
        let mut y = [0.0; 3];
        affine(&p.out, &h, &mut y);
        y
    }

    /// The move rounded to whole voxels, at most `step` per axis: the world
    /// moves in whole voxels, so planning does too.
    pub fn rounded(
        &self,
        embedding: &[f32],
        action: usize,
        moves: &[[i8; 3]; 3],
        step: i32,
    ) -> [i8; 3] {
        self.predict(embedding, action, moves)
            .map(|v| (v.round() as i32).clamp(-step, step) as i8)
    }
}

/// A 3x3x3, stride-2, padding-1 convolution with ReLU on a channels-last
/// `side^3 x c_in` map; `w` is `[c_in][tap][c_out]`. Zero inputs are
/// skipped: the first layer's voxels are mostly empty space.
fn conv3_channels_last(c: &ConvParams<3>, w: &[f32], x: &[f32], side: usize) -> Vec<f32> {
    let o = conv_out(side);
    let (ci, co) = (c.c_in, c.c_out);
    let mut out = Vec::with_capacity(o * o * o * co);
    for _ in 0..o * o * o {
        out.extend_from_slice(&c.bias);
    }
    for oz in 0..o {
        for oy in 0..o {
            for ox in 0..o {
                let at = ((oz * o + oy) * o + ox) * co;
                let acc = &mut out[at..at + co];
                for k in 0..TAPS {
                    let (kz, ky, kx) = (k / 9, k / 3 % 3, k % 3);
                    let (z, y, xx) = (
                        (2 * oz + kz).wrapping_sub(1),
                        (2 * oy + ky).wrapping_sub(1),
                        (2 * ox + kx).wrapping_sub(1),
                    );
                    if z >= side || y >= side || xx >= side {
                        continue;
                    }
                    let src = ((z * side + y) * side + xx) * ci;
                    for i in 0..ci {
                        let v = x[src + i];
                        if v != 0.0 {
                            let row = &w[(i * TAPS + k) * co..(i * TAPS + k + 1) * co];
                            for (a, wv) in acc.iter_mut().zip(row) {
                                *a += v * wv;
                            }
                        }
                    }
                }
            }
        }
    }
    relu_in_place(&mut out);
    out
}

/// The learned model as the planner's dynamics. It knows the layout's
/// voxels (they are the observation) but not how the hand moves among them.
#[derive(Debug, Clone)]
pub struct LearnedDynamics {
    world: Reacher,
    net: Arc<FrozenVoxelDynamics>,
    /// View encodings by hand voxel (bounded: cleared when full).
    cache: HashMap<[i16; 3], Arc<[f32]>>,
    cube: Vec<f32>,
}

/// Encodings kept before the cache starts over (each is `encoder` floats).
const CACHE_LIMIT: usize = 200_000;

impl LearnedDynamics {
    pub fn new(world: Reacher, net: Arc<FrozenVoxelDynamics>) -> Result<Self> {
        if world.config().window.side() != net.side() {
            return Err(Error::data(format!(
                "the dynamics network reads {}^3 voxels, the world's window is {}^3",
                net.side(),
                world.config().window.side()
            )));
        }
        Ok(Self {
            cube: vec![0.0; world.cube_len()],
            world,
            net,
            cache: HashMap::new(),
        })
    }

    fn embedding(&mut self, hand: [i16; 3]) -> Arc<[f32]> {
        if let Some(e) = self.cache.get(&hand) {
            return e.clone();
        }
        if self.cache.len() >= CACHE_LIMIT {
            self.cache.clear();
        }
        self.world.write_cube(hand.map(i32::from), &mut self.cube);
        let e: Arc<[f32]> = self.net.embed(&self.cube).into();
        self.cache.insert(hand, e.clone());
        e
    }
}

impl Dynamics<ReacherState> for LearnedDynamics {
    fn predict(&mut self, states: &[ReacherState], actions: &[usize]) -> Vec<(ReacherState, f32)> {
        let step = self.world.config().step_voxels as i32;
        let last = self.world.config().side as i32 - 1;
        states
            .iter()
            .zip(actions)
            .map(|(s, &a)| {
                let e = self.embedding(s.hand);
                let moved = self.net.rounded(&e, a, &s.moves, step);
                let hand: [i16; 3] = std::array::from_fn(|k| {
                    (i32::from(s.hand[k]) + i32::from(moved[k])).clamp(0, last) as i16
                });
                let next = ReacherState {
                    hand,
                    start: s.start,
                    moves: [moved, s.moves[0], s.moves[1]],
                    step: s.step + 1,
                };
                (next, 0.0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layer::to_vec;
    use crate::reacher::TRAIN_LEVEL;
    use crate::reacher::collect::collect_data;
    use crate::reacher::config::ReacherExperiment;
    use rand::Rng as _;
    use sap_envs::Env as _;

    /// The plain forward planning uses is the trained network: the same
    /// outputs as burn's on random weights, cubes and histories.
    #[test]
    fn the_plain_forward_matches_burns() {
        let config = VoxelDynamicsConfig::default();
        let params = VoxelDynamicsParams::init(&config, 15, 5);
        let frozen = FrozenVoxelDynamics::new(&params).expect("valid");
        let device = Device::flex();
        let burn_net = VoxelDynamicsNet::new(&params, &device);
        let mut rng = seed::rng(8);
        let env = ReacherExperiment::default().world("C").expect("C");
        let data: Vec<Transition> = (0..6)
            .map(|i| Transition {
                hand: [100, 20 + 9 * i, 38 + 2 * i],
                moves: std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1..=1))),
                action: rng.random_range(0..ACTIONS),
                moved: [0; 3],
            })
            .collect();
        let idx: Vec<usize> = (0..data.len()).collect();
        let (c, a, m, _) = batch(&env, 15, &data, &idx, &device);
        let want = to_vec(burn_net.forward(c, a, m)).expect("floats");
        let mut cube = vec![0.0; 15 * 15 * 15];
        for (i, t) in data.iter().enumerate() {
            env.write_cube(t.hand.map(i32::from), &mut cube);
            let got = frozen.predict(&frozen.embed(&cube), t.action, &t.moves);
            for k in 0..3 {
                assert!(
                    (got[k] - want[i * 3 + k]).abs() < 1e-4,
                    "{got:?} vs {:?}",
                    &want[i * 3..i * 3 + 3]
                );
            }
        }
        assert!(params.validate().is_ok());
        let mut bad = params.clone();
        bad.convs[1].bias.pop();
        assert!(
            bad.validate()
                .expect_err("short")
                .to_string()
                .contains("conv 1")
        );
    }

    /// Trained on exploration in A, the network predicts held-out moves,
    /// the obstacles' stops included, and as the planner's dynamics it
    /// walks where the world walks in the unseen C.
    #[test]
    fn a_trained_model_predicts_the_worlds_moves() {
        let mut exp = ReacherExperiment::default();
        exp.explore.trajectories = 300;
        let data = collect_data(&exp, 4, &mut |_| {}).expect("collects");
        let env = exp.world(TRAIN_LEVEL).expect("A");
        let all = transitions(&data.trajectories);
        let config = SupervisedConfig {
            iterations: 500,
            ..ReacherExperiment::default().dynamics
        };
        let t = std::time::Instant::now();
        let (params, report) = train_dynamics(
            &env,
            &all,
            &VoxelDynamicsConfig::default(),
            &config,
            4,
            &mut |_, _| {},
        )
        .expect("trains");
        eprintln!("dynamics: {} in {:?}", report.holdout, t.elapsed());
        let h = &report.holdout;
        assert!(h["move_accuracy"].as_f64().expect("number") > 0.95, "{h}");
        assert!(h["blocked_share"].as_f64().expect("number") > 0.05, "{h}");
        // In C, along random walks: the model's next voxel against the world's.
        let mut world = exp.world("C").expect("C");
        let net = Arc::new(FrozenVoxelDynamics::new(&params).expect("valid"));
        let mut model = LearnedDynamics::new(world.without_goal(), net).expect("fits");
        let (mut same, mut stopped, mut n) = (0, 0, 0);
        let mut rng = seed::rng(6);
        for episode in 0..20 {
            world.reset(episode);
            for _ in 0..100 {
                let s = world.state().expect("reset").clone();
                let a = rng.random_range(0..ACTIONS);
                let out = world.advance(a).expect("in episode");
                let next = world.state().expect("stepped").clone();
                let predicted = model.predict(&[s], &[a]).remove(0).0;
                same += usize::from(predicted.hand == next.hand);
                stopped += usize::from(next.moves[0] != signs(a).map(|v| v as i8));
                n += 1;
                if out.done() {
                    break;
                }
            }
        }
        eprintln!("C: {same} of {n} next voxels right ({stopped} stopped by something)");
        assert!(same as f64 > 0.95 * n as f64, "{same} of {n}");
        assert!(stopped > 0, "the walks meet the table or a block");
    }
}
