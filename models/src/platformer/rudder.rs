//! RUDDER on Mario, as the appendix builds it: every second step of a
//! trajectory, a small CNN (channels 1, 3, 8, 16, 32, kernels 3, then 64
//! units) reads the newest frame's crop around the agent, and its features
//! with the action one-hot feed the generic LSTM ([`crate::rudder`]), trained
//! end to end to predict the distance the trajectory reaches. Planning runs
//! the same MPC over the frozen frame as SAP, the CNN re-cut at each
//! predicted position.

use super::data::{RudderBatch, RudderSequences, crop_newest};
pub use super::net::{RudderCnnConfig, RudderCnnParams};
use super::net_infer::FastRudderCnn;
use super::planner::{FrozenDynamics, History, Imagined, crop_corner};
use crate::error::{Error, Result};
use crate::im2col::GemmStack;
use crate::layer::{ConvStack, linear_export, linear_module};
use crate::plan::{Dynamics, Plan, PlannerConfig};
use crate::rudder::{FrozenRudder, Padded, RudderMpc, RudderNet, StepFeatures, holdout};
use crate::supervised::{SupervisedConfig, SupervisedReport, fit};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use sap_envs::MarioWorld;
use sap_envs::seed::{self, Rng};
use std::collections::HashMap;
use std::sync::Arc;

/// The whole network for training:
/// `(crops [n * steps, side * side], actions [n, steps, 5]) -> [n, steps]`.
#[derive(Module, Debug)]
pub struct RudderCnnNet {
    convs: GemmStack,
    fc: Linear,
    lstm: RudderNet,
}

impl RudderCnnNet {
    pub fn new(p: &RudderCnnParams, device: &Device) -> Self {
        Self {
            convs: GemmStack::new(
                &p.convs.iter().collect::<Vec<_>>(),
                1,
                p.config.side,
                device,
            ),
            fc: linear_module(&p.fc, device),
            lstm: RudderNet::new(&p.lstm, device),
        }
    }

    /// Crops `[n, side * side]` to the CNN's features `[n, features]`.
    pub fn features(&self, crops: Tensor<2>) -> Tensor<2> {
        relu(self.fc.forward(self.convs.flat(crops)))
    }

    /// `b`'s real crops through the CNN, placed in their padded slots, with
    /// the action one-hots through the LSTM.
    pub fn forward(&self, b: RudderBatch) -> Tensor<2> {
        let [n, steps, _] = b.actions.dims();
        let f = self.features(b.crops);
        let [_, width] = f.dims();
        let zero = Tensor::zeros([1, width], &f.device());
        let f: Tensor<3> = Tensor::cat(vec![f, zero], 0)
            .select(0, b.slots)
            .reshape([n, steps, width]);
        self.lstm.forward(Tensor::cat(vec![f, b.actions], 2))
    }

    pub fn export(&self, config: &RudderCnnConfig) -> Result<RudderCnnParams> {
        let p = RudderCnnParams {
            config: config.clone(),
            convs: self.convs.export()?,
            fc: linear_export(&self.fc)?,
            lstm: self.lstm.export(&config.lstm, config.step_len())?,
        };
        p.validate()?;
        Ok(p)
    }
}

/// Trains the CNN and LSTM end to end with RUDDER's losses ([`Padded::loss`])
/// on returns divided by their mean (the scale is folded back into the
/// output layer, so predictions are distances). The held-out figure is the
/// last prediction's RMSE against the returns' spread.
pub fn train_rudder(
    data: &RudderSequences,
    config: &RudderCnnConfig,
    train: &SupervisedConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(RudderCnnParams, SupervisedReport)> {
    config.validate()?;
    train.validate()?;
    let n = data.len();
    if n < 2 || data.crop_len != config.crop_len() {
        return Err(Error::data(format!(
            "{n} sequences of {}-pixel crops do not fit the network ({} pixels)",
            data.crop_len,
            config.crop_len()
        )));
    }
    let start = std::time::Instant::now();
    let split = train.split(n);
    let scale =
        (data.returns[..split].iter().map(|r| r.abs()).sum::<f32>() / split as f32).max(1e-3);
    let device = Device::flex().autodiff();
    let init = RudderCnnParams::init(config, seed::derive(seed, "rudder/init"));
    // Bucketing: a batch is `batch` training sequences of neighbouring
    // lengths from a random place in the length order (its first drawn index),
    // as the LSTM runs as many steps as the batch's longest sequence.
    let mut by_length: Vec<usize> = (0..split).collect();
    by_length.sort_by_key(|&i| (data.starts[i + 1] - data.starts[i], i));
    let width = train.batch.min(split);
    let loss = |m: &RudderCnnNet, idx: &[usize]| {
        let from = idx[0].min(split - width);
        let idx = &by_length[from..from + width];
        let b = data.batch(idx, &device);
        let y = idx.iter().map(|&i| data.returns[i] / scale).collect();
        let pad = Padded::new(&b.lens, y, &device);
        pad.loss(m.forward(b))
    };
    let (net, final_loss, curve) = fit(
        RudderCnnNet::new(&init, &device),
        split,
        train,
        seed::derive(seed, "rudder/batches"),
        &loss,
        progress,
    );
    let mut params = net.export(config)?;
    params.lstm = params.lstm.scaled(scale);
    let frozen = FrozenRudderCnn::new(&params)?;
    let pairs: Vec<(f32, f32)> = (split..n)
        .map(|i| (frozen.replay(data, i), data.returns[i]))
        .collect();
    Ok((
        params,
        SupervisedReport {
            iterations: train.iterations,
            final_loss: final_loss * scale * scale,
            seconds: start.elapsed().as_secs_f64(),
            curve: curve
                .into_iter()
                .map(|(i, l)| (i, l * scale * scale))
                .collect(),
            holdout: holdout(&pairs),
        },
    ))
}

/// The trained network for planning: the CNN without a tensor library and
/// the plain LSTM.
#[derive(Debug, Clone)]
pub struct FrozenRudderCnn {
    cnn: Arc<FastRudderCnn>,
    lstm: Arc<FrozenRudder>,
    config: RudderCnnConfig,
}

impl FrozenRudderCnn {
    pub fn new(p: &RudderCnnParams) -> Result<Self> {
        p.validate()?;
        Ok(Self {
            cnn: Arc::new(FastRudderCnn::new(p)),
            lstm: Arc::new(FrozenRudder::new(&p.lstm)?),
            config: p.config.clone(),
        })
    }

    /// The final prediction over sequence `i` of `data`.
    fn replay(&self, data: &RudderSequences, i: usize) -> f32 {
        let (crops, actions) = data.sequence(i);
        let mut f = vec![0.0; self.config.features];
        let mut x = vec![0.0; self.config.step_len()];
        let mut m = self.lstm.start();
        for (crop, &a) in crops.chunks(data.crop_len).zip(actions) {
            let pixels: Vec<f32> = crop.iter().map(|&b| f32::from(b) / 255.0).collect();
            self.cnn.forward(&pixels, 1, &mut f);
            self.write(&f, usize::from(a), &mut x);
            m = self.lstm.step(&m, &x);
        }
        m.prediction
    }

    fn write(&self, features: &[f32], action: usize, out: &mut [f32]) {
        let k = self.config.features;
        out[..k].copy_from_slice(features);
        out[k..].fill(0.0);
        out[k + action] = 1.0;
    }
}

/// The LSTM's step features of imagined agents over one frozen frame: the
/// CNN on the crop at each position, computed once per decision and position.
#[derive(Debug, Clone)]
pub struct FrameFeatures {
    net: FrozenRudderCnn,
    frame: Vec<f32>,
    cache: HashMap<(i32, i32), Vec<f32>>,
    crop: Vec<f32>,
}

impl FrameFeatures {
    pub fn new(net: FrozenRudderCnn) -> Self {
        Self {
            crop: vec![0.0; net.config.crop_len()],
            net,
            frame: vec![],
            cache: HashMap::new(),
        }
    }

    pub fn set_frame(&mut self, obs: &[f32]) {
        self.frame.clear();
        self.frame.extend_from_slice(obs);
        self.cache.clear();
    }
}

impl StepFeatures<Imagined> for FrameFeatures {
    fn width(&self) -> usize {
        self.net.config.step_len()
    }

    fn write(&mut self, state: &Imagined, action: usize, out: &mut [f32]) {
        let at = state.pixel();
        let (net, frame, crop) = (&self.net, &self.frame, &mut self.crop);
        let f = self.cache.entry(at).or_insert_with(|| {
            let side = net.config.side;
            crop_newest(frame, crop_corner(side, at), side, crop);
            let mut f = vec![];
            net.cnn.forward(crop, 1, &mut f);
            f
        });
        net.write(f, action, out);
    }
}

/// RUDDER's MPC on Mario with the learned dynamics over the frozen frame.
#[derive(Debug)]
pub struct RudderPolicy<E: MarioWorld> {
    mpc: RudderMpc<Imagined, FrameFeatures, FrozenDynamics>,
    history: History<E>,
}

impl<E: MarioWorld> RudderPolicy<E> {
    pub fn new(
        config: PlannerConfig,
        net: &RudderCnnParams,
        dynamics: &super::net::DynamicsCnnParams,
    ) -> Result<Self> {
        config.validate()?;
        dynamics.validate()?;
        let frozen = FrozenRudderCnn::new(net)?;
        let f = FrameFeatures::new(frozen.clone());
        Ok(Self {
            mpc: RudderMpc::new(
                config,
                frozen.lstm.clone(),
                [f.clone(), f],
                FrozenDynamics::new(dynamics),
            )?,
            history: Default::default(),
        })
    }

    pub fn begin_episode(&mut self) {
        self.mpc.begin_episode();
        self.history = Default::default();
    }

    /// Plans from `state` (which must follow the previous call's state, or
    /// start an episode).
    pub fn decide(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> Plan {
        let start = self.history.start(env, state);
        let obs = env.observe(state);
        self.mpc.scorer.features.set_frame(&obs.data);
        self.mpc.dynamics.scorer.features.set_frame(&obs.data);
        self.mpc.dynamics.inner.set_frame(&obs.data);
        self.mpc.decide(start, env.spec().action_count(), rng)
    }
}

impl<E: MarioWorld> RudderPolicy<E> {
    /// The last decision's plan.
    pub fn last_plan(&self) -> Option<&Plan> {
        self.mpc.decision.as_ref().map(|(_, p)| p)
    }

    /// Where the dynamics imagines the agent (frame pixels of the last
    /// decision's frozen frame) after each of `actions`, with the predicted
    /// probability that the episode ended by then.
    pub fn imagine(&mut self, actions: &[usize]) -> Vec<([f32; 2], f32)> {
        let Some((here, _)) = &self.mpc.decision else {
            return vec![];
        };
        let mut s = here.state;
        let mut path = Vec::with_capacity(actions.len());
        for &a in actions {
            let Some((next, done)) = self.mpc.dynamics.inner.predict(&[s], &[a]).pop() else {
                break;
            };
            s = next;
            path.push(([s.x, s.y], done));
        }
        path
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layer::to_vec;
    use crate::platformer::net::RUDDER_ACTIONS as ACTIONS;
    use rand::Rng as _;

    /// The planning path (plain CNN and LSTM, one step at a time) predicts
    /// what the trained burn network predicts after every step.
    #[test]
    fn the_plain_network_matches_burns() {
        let config = RudderCnnConfig::default();
        let p = RudderCnnParams::init(&config, 5);
        let device = Device::flex();
        let net = RudderCnnNet::new(&p, &device);
        let mut rng = seed::rng(1);
        let steps = 4;
        let crops: Vec<f32> = (0..steps * config.crop_len())
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        let acts: Vec<usize> = (0..steps).map(|_| rng.random_range(0..ACTIONS)).collect();
        let bytes: Vec<u8> = crops.iter().map(|&v| (v * 255.0).round() as u8).collect();
        let crops: Vec<f32> = bytes.iter().map(|&b| f32::from(b) / 255.0).collect();
        let data = RudderSequences {
            crop_len: config.crop_len(),
            crops: bytes,
            actions: acts.iter().map(|&a| a as u8).collect(),
            starts: vec![0, 1, steps],
            returns: vec![1.0, 2.0],
        };
        // Sequence 1 (3 steps) beside sequence 0 (1 step, padded).
        let want = to_vec(net.forward(data.batch(&[1, 0], &device))).expect("floats");
        // Rows [sequence 1's 3 steps | sequence 0's step, 2 padded]: in step order.
        let want = [want[3], want[0], want[1], want[2]];
        let frozen = FrozenRudderCnn::new(&p).expect("valid");
        let (mut f, mut x) = (vec![], vec![0.0; config.step_len()]);
        let mut m = frozen.lstm.start();
        for t in 0..steps {
            if t == 1 {
                m = frozen.lstm.start();
            }
            frozen.cnn.forward(
                &crops[t * config.crop_len()..][..config.crop_len()],
                1,
                &mut f,
            );
            frozen.write(&f, acts[t], &mut x);
            m = frozen.lstm.step(&m, &x);
            assert!(
                (m.prediction - want[t]).abs() < 1e-4,
                "step {t}: {} vs {}",
                m.prediction,
                want[t]
            );
        }
        let mut bad = p.clone();
        bad.fc.bias.pop();
        assert!(bad.validate().is_err());
    }

    /// Trained on a little exploration data, the network's last prediction
    /// explains much of the held-out distances' spread; and the planner's
    /// features of the real agent (its frame frozen, the agent where the
    /// observation draws it) are the training sequence's, so replaying an
    /// episode through the planner's path predicts what training saw.
    #[test]
    fn rudder_learns_distances_and_plans_on_its_training_features() {
        use crate::platformer::collect::collect_data;
        use crate::platformer::collect::dataset_world;
        use crate::platformer::config::PlatformerExperiment;
        use crate::platformer::data::{applied_action, rudder_data};
        let mut exp = PlatformerExperiment::default();
        exp.explore.trajectories = 80;
        exp.env.max_steps = 160;
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = collect_data(&exp, level, 3, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("world");
        let config = RudderCnnConfig::default();
        let d = rudder_data(&env, &data.trajectories, &config, 1000);
        assert_eq!(d.len(), 80);
        for (i, t) in data.trajectories.iter().enumerate() {
            assert_eq!(
                d.starts[i + 1] - d.starts[i],
                t.len().div_ceil(2),
                "every 2nd step"
            );
        }
        let train = SupervisedConfig {
            iterations: 400,
            batch: 16,
            lr: 2e-3,
            holdout: 0.25,
            ..exp.rudder.clone()
        };
        let (p, report) = train_rudder(&d, &config, &train, 1, &mut |_, _| {}).expect("trains");
        let h = &report.holdout;
        eprintln!("mario rudder: {h}");
        let (rmse, std) = (
            h["final_rmse"].as_f64().expect("rmse"),
            h["return_std"].as_f64().expect("std"),
        );
        assert!(rmse < 0.8 * std, "{h}");
        // The planner's path over the real episode 0: every 2nd step, the
        // frame frozen at that step, the imagined agent at the real one.
        let frozen = FrozenRudderCnn::new(&p).expect("valid");
        let mut features = FrameFeatures::new(frozen.clone());
        let t = &data.trajectories[0];
        let mut m = frozen.lstm.start();
        let mut x = vec![0.0; config.step_len()];
        for j in (0..t.len()).step_by(2) {
            let s = &t.states[j];
            features.set_frame(&sap_envs::Env::observe(&env, s).data);
            let (px, py) = MarioWorld::obs_position(&env, s);
            let at = Imagined::new(px as f32, py as f32, [0; 3], [[0.0; 2]; 3]);
            features.write(&at, applied_action(&env, t, j), &mut x);
            m = frozen.lstm.step(&m, &x);
        }
        let replayed = frozen.replay(&d, 0);
        assert!(
            (m.prediction - replayed).abs() <= 1e-3 * replayed.abs().max(1.0),
            "{} vs {replayed}",
            m.prediction
        );
    }
}
