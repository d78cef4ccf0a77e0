//! The straightforward references the fast paths are measured against, the
//! "before" of `sap bench`: burn's forward pass on every sub-region of every
//! rollout, every step, with no caching ([`BurnScorer`], [`BurnDynamics`],
//! which [`FrozenScorer`] and [`FrozenDynamics`] must agree with), and the
//! PyTorch reference's training step ([`ReferenceStep`]).

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::Rng as _;
use sap_envs::platformer::{Frames, REGION_DIM, RegionLayout, STACK, crop, cut_regions};
use sap_envs::seed;
use sap_models::aggregate::RowNet as _;
use sap_models::layer::Conv2dStack;
use sap_models::plan::{Dynamics, Scorer};
use sap_models::platformer::net::{
    DynamicsCnn, DynamicsCnnParams, HISTORY, ScoreCnn, ScoreCnnConfig, ScoreCnnParams,
};
use sap_models::platformer::net_grad::ScoreGrad;
use sap_models::platformer::net_train::ScoreNet;
use sap_models::platformer::planner::{Imagined, advance, crop_corner, freeze, history_inputs};

fn frozen(obs: &[f32], frames: Frames) -> Vec<f32> {
    let mut f = Vec::new();
    freeze(&mut f, obs, frames);
    f
}

#[derive(Debug)]
pub struct BurnScorer {
    pub net: ScoreCnn<Conv2dStack>,
    pub positions: usize,
    pub layout: RegionLayout,
    pub obs: Vec<f32>,
    device: Device,
}

impl BurnScorer {
    pub fn new(p: &ScoreCnnParams, obs: &[f32]) -> Self {
        let device = Device::flex();
        BurnScorer {
            net: ScoreCnn::new(p, &device),
            positions: p.config.positions,
            layout: p.config.layout,
            obs: frozen(obs, p.config.frames),
            device,
        }
    }
}

impl Scorer<Imagined> for BurnScorer {
    fn score(&mut self, states: &[Imagined], actions: &[usize], out: &mut [f32]) {
        let n = states.len();
        let mut views = vec![0.0; n * 8 * REGION_DIM];
        for (s, v) in states.iter().zip(views.chunks_mut(8 * REGION_DIM)) {
            let (x, y) = s.pixel();
            cut_regions(&self.obs, self.layout, x, y, v);
        }
        let t = Tensor::<2>::from_data(TensorData::new(views, [n * 8, REGION_DIM]), &self.device);
        let scores: Vec<f32> = self
            .net
            .forward(t)
            .into_data()
            .try_into_vec()
            .expect("an f32 tensor");
        let w = scores.len() / (n * 8).max(1);
        for (i, (&a, o)) in actions.iter().zip(out.iter_mut()).enumerate() {
            *o = (0..8)
                .map(|l| {
                    scores
                        .get((i * 8 + l) * w + a * self.positions + l)
                        .copied()
                        .unwrap_or(0.0)
                })
                .sum();
        }
    }
}

#[derive(Debug)]
pub struct BurnDynamics {
    pub net: DynamicsCnn<Conv2dStack>,
    pub actions: usize,
    pub horizon: usize,
    pub side: usize,
    pub obs: Vec<f32>,
    device: Device,
}

impl BurnDynamics {
    pub fn new(p: &DynamicsCnnParams, obs: &[f32]) -> Self {
        let device = Device::flex();
        BurnDynamics {
            net: DynamicsCnn::new(p, &device),
            actions: p.config.actions,
            horizon: p.config.horizon,
            side: p.config.side,
            obs: frozen(obs, p.config.frames),
            device,
        }
    }
}

impl Dynamics<Imagined> for BurnDynamics {
    fn predict(&mut self, states: &[Imagined], actions: &[usize]) -> Vec<(Imagined, f32)> {
        let n = states.len();
        let (na, ns, nh) = ((HISTORY + 1) * self.actions, 2 * HISTORY, self.horizon);
        let side = self.side;
        let len = STACK * side * side;
        let (mut crops, mut one_hot) = (vec![0.0; n * len], vec![0.0; n * na]);
        let (mut shifts, mut step) = (vec![0.0; n * ns], vec![0.0; n * nh]);
        for (i, (s, &a)) in states.iter().zip(actions).enumerate() {
            let (x, y) = crop_corner(side, s.pixel());
            crop(&self.obs, x, y, side, &mut crops[i * len..(i + 1) * len]);
            history_inputs(
                s,
                a,
                self.actions,
                self.horizon,
                &mut one_hot[i * na..(i + 1) * na],
                &mut shifts[i * ns..(i + 1) * ns],
                &mut step[i * nh..(i + 1) * nh],
            );
        }
        let d = &self.device;
        let t2 = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [n, w]), d);
        let crops = t2(crops, len);
        let (sh, done) = self
            .net
            .forward(crops, t2(one_hot, na), t2(shifts, ns), t2(step, nh));
        let sh: Vec<f32> = sh.into_data().try_into_vec().expect("an f32 tensor");
        let done: Vec<f32> = done.into_data().try_into_vec().expect("an f32 tensor");
        advance(states, actions, &sh, &done)
    }
}

/// The PyTorch reference's training step (`../shared/bench/torch_reference.py`):
/// the scoring CNN on a fixed batch of random sub-regions, squared error
/// against random targets, Adam at 1e-3. Only for comparing speeds.
pub struct ReferenceStep {
    trainer: ReferenceTrainer,
    /// The batch as first-layer patches, `[batch, patches]`, and the targets.
    x: Vec<f32>,
    y: Vec<f32>,
    batch: usize,
}

enum ReferenceTrainer {
    Burn(Box<(ScoreNet, burn::optim::ModuleOptimizer)>),
    Hand(Box<ScoreGrad>),
}

impl std::fmt::Debug for ReferenceStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceStep").finish_non_exhaustive()
    }
}

impl ReferenceStep {
    /// With burn's autodiff, or with the hand-written step when `by_hand`.
    pub fn new(batch: usize, seed_: u64, by_hand: bool) -> Self {
        let config = ScoreCnnConfig::default();
        let params = ScoreCnnParams::init(&config, seed_);
        let mut rng = seed::rng(seed_);
        let model = ScoreNet::new(&params, &Device::flex().autodiff());
        let mut x = Vec::new();
        let prep = model.prepare();
        for _ in 0..batch {
            let row: Vec<f32> = (0..config.input_len())
                .map(|_| rng.random_range(0.0..1.0))
                .collect();
            prep.apply(&row, &mut x);
        }
        let y: Vec<f32> = (0..batch * config.outputs())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let trainer = if by_hand {
            ReferenceTrainer::Hand(Box::new(ScoreGrad::new(&params)))
        } else {
            ReferenceTrainer::Burn(Box::new((model, AdamConfig::new().init())))
        };
        Self {
            trainer,
            x,
            y,
            batch,
        }
    }

    /// `steps` Adam steps, reading the last loss back (as the reference does each step).
    pub fn run(&mut self, steps: usize) -> f32 {
        let (n, y) = (self.batch, &self.y);
        let mut last = 0.0;
        match &mut self.trainer {
            ReferenceTrainer::Burn(burn) => {
                let (model, optim) = &mut **burn;
                let device = Device::flex().autodiff();
                let d = self.x.len() / n;
                let x = Tensor::<2>::from_data(TensorData::new(self.x.clone(), [n, d]), &device);
                let t =
                    Tensor::<2>::from_data(TensorData::new(y.clone(), [n, y.len() / n]), &device);
                for _ in 0..steps {
                    let loss = (model.forward_rows(x.clone()) - t.clone())
                        .powi_scalar(2)
                        .mean();
                    last = loss.clone().into_scalar::<f32>();
                    let grads = GradientsParams::from_grads(loss.backward(), &*model);
                    *model = optim.step(1e-3, model.clone(), grads);
                }
            }
            ReferenceTrainer::Hand(net) => {
                let inv = 1.0 / y.len() as f32;
                for _ in 0..steps {
                    last = net.step(&self.x, n, 1e-3, &mut |out| {
                        let diff: Vec<f32> = out.iter().zip(y).map(|(o, t)| o - t).collect();
                        let loss = diff.iter().map(|d| d * d).sum::<f32>() * inv;
                        (loss, diff.iter().map(|d| 2.0 * d * inv).collect())
                    });
                }
            }
        }
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::platformer::OBS;
    use sap_envs::platformer::{REGION_DIM, cut_view};
    use sap_models::plan::{Plan, plan};
    use sap_models::platformer::config::mario_plan_paper;
    use sap_models::platformer::net::{ScoreCnn, ScoreCnnConfig};
    use sap_models::platformer::planner::{FrozenDynamics, FrozenScorer, greedy_actions};

    fn frame(seed: u64) -> Vec<f32> {
        let mut rng = sap_envs::seed::rng(seed);
        (0..STACK * OBS * OBS)
            .map(|_| rng.random_range(0.0..1.0))
            .collect()
    }

    /// One decision of the fast planner and of the burn reference from the
    /// same start and seed.
    fn decisions(
        cfg: &sap_models::plan::PlannerConfig,
        fast: (&mut FrozenScorer, &mut FrozenDynamics),
        slow: (&mut BurnScorer, &mut BurnDynamics),
        start: Imagined,
        seed: u64,
    ) -> (Plan, Plan) {
        let rng = || sap_envs::seed::rng(seed);
        (
            plan(cfg, 5, fast.0, fast.1, &start, &mut rng()),
            plan(cfg, 5, slow.0, slow.1, &start, &mut rng()),
        )
    }

    #[test]
    fn frozen_scores_equal_burn_on_the_cut_view_at_the_edges_too() {
        let config = ScoreCnnConfig::default();
        let p = ScoreCnnParams::init(&config, 1);
        let obs = frame(2);
        let net = ScoreCnn::<Conv2dStack>::new(&p, &Device::flex());
        let mut frozen = FrozenScorer::new(&p);
        frozen.set_frame(&obs);
        for (x, y) in [(40, 40), (0, 0), (83, 5), (-30, 90), (200, -7)] {
            let mut view = vec![0.0; 8 * REGION_DIM];
            cut_view(&obs, x, y, &mut view);
            let t = Tensor::<2>::from_data(TensorData::new(view, [8, REGION_DIM]), &Device::flex());
            let out: Vec<f32> = net.forward(t).into_data().try_into_vec().expect("f32");
            let scores = frozen.region_scores(x, y, 5);
            for a in 0..5 {
                let want: f32 = (0..8).map(|l| out[l * 40 + a * 8 + l]).sum();
                let got: f32 = scores[a].iter().sum();
                assert!(
                    (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "({x},{y}) a{a}: {got} vs {want}"
                );
                let mut s = [0.0];
                let st = Imagined::new(x as f32, y as f32, [0; 3], [[0.0; 2]; 3]);
                frozen.score(&[st], &[a], &mut s);
                assert!((s[0] - got).abs() < 1e-5);
            }
        }
        // A whole decision agrees with the straightforward burn path.
        let dp = DynamicsCnnParams::init(&Default::default(), 4);
        let mut fd = FrozenDynamics::new(&dp);
        fd.set_frame(&obs);
        let mut bs = BurnScorer::new(&p, &obs);
        let mut bd = BurnDynamics::new(&dp, &obs);
        let start = Imagined::new(40.0, 60.0, [1, 1, 3], [[1.0, 0.0]; 3]);
        let cfg = mario_plan_paper();
        let (fast, slow) = decisions(&cfg, (&mut frozen, &mut fd), (&mut bs, &mut bd), start, 9);
        assert_eq!(fast.action, slow.action);
        assert_eq!(fast.sequences, slow.sequences);
        for (f, s) in fast.values.iter().zip(&slow.values) {
            assert!((f - s).abs() <= 1e-4 * s.abs().max(1.0), "{f} vs {s}");
        }

        let map = frozen.score_map(5);
        assert_eq!(map.len(), OBS * OBS * 5);
        // A short or missing frame reads as zeros instead of failing.
        let mut blank = FrozenScorer::new(&p);
        assert_eq!(blank.score_map(5).len(), OBS * OBS * 5);
        blank.set_frame(&obs[..10]);
        assert_eq!(blank.region_scores(3, 3, 5).len(), 5);
        let best = greedy_actions(&map, 5);
        assert_eq!(best.len(), OBS * OBS);
        let s = &map[(40 * OBS + 40) * 5..][..5];
        let top = s.iter().cloned().fold(f32::MIN, f32::max);
        assert_eq!(s[usize::from(best[40 * OBS + 40])], top);
    }

    #[test]
    fn the_authors_view_scores_the_newest_frame_on_the_canvas() {
        let config = ScoreCnnConfig {
            frames: Frames::Newest,
            layout: RegionLayout::Canvas,
            ..Default::default()
        };
        let p = ScoreCnnParams::init(&config, 3);
        let obs = frame(4);
        let mut frozen = FrozenScorer::new(&p);
        frozen.set_frame(&obs);
        let map = frozen.score_map(5);
        let mut burn = BurnScorer::new(&p, &obs);
        for (x, y) in [(40, 40), (2, 80), (83, 0)] {
            let scores = frozen.region_scores(x, y, 5);
            let st = Imagined::new(x as f32, y as f32, [0; 3], [[0.0; 2]; 3]);
            for a in 0..5 {
                let mut want = [0.0];
                burn.score(&[st], &[a], &mut want);
                let got: f32 = scores[a].iter().sum();
                assert!((got - want[0]).abs() <= 1e-4 * want[0].abs().max(1.0));
                let cell = map[(y as usize * OBS + x as usize) * 5 + a];
                assert!((cell - got).abs() <= 1e-4 * got.abs().max(1.0));
            }
        }
        // Older frames do not matter to either network; the newest does.
        // (Fresh scorers: the score map's grid path rounds differently.)
        let scores = |o: &[f32]| {
            let mut s = FrozenScorer::new(&p);
            s.set_frame(o);
            s.region_scores(40, 40, 5)
        };
        let mut older = obs.clone();
        older[..OBS * OBS].iter_mut().for_each(|v| *v = 1.0 - *v);
        assert_eq!(scores(&older), scores(&obs));
        let mut newest = obs.clone();
        newest[3 * OBS * OBS..]
            .iter_mut()
            .for_each(|v| *v = 1.0 - *v);
        assert_ne!(scores(&newest), scores(&obs));
        let dp = DynamicsCnnParams::init(
            &sap_models::platformer::net::DynamicsCnnConfig {
                frames: Frames::Newest,
                ..Default::default()
            },
            4,
        );
        let st = Imagined::new(40.0, 60.0, [1, 1, 3], [[1.0, 0.0]; 3]);
        let predict = |o: &[f32]| {
            let mut d = FrozenDynamics::new(&dp);
            d.set_frame(o);
            d.predict(&[st], &[2])
        };
        assert_eq!(predict(&older), predict(&obs));
        assert_ne!(predict(&newest), predict(&obs));
    }

    /// The shipped (trained) networks spread a decision's rollouts over a
    /// few hundred positions, so its batches are split between two threads
    /// and the dynamics' hidden layer is split by input: the whole decision
    /// must still agree with the straightforward burn path, at a real frame.
    #[test]
    fn a_decision_with_the_shipped_networks_equals_burn() {
        use sap_envs::Env;
        use sap_envs::platformer::Platformer;
        use sap_models::platformer::models::{Models, Net};
        let source = sap_models::weights::WeightSource::Shipped("platformer");
        let models =
            Models::load(&source, sap_models::platformer::ENV).expect("the shipped weights load");
        let sap = models.score(Net::Sap).expect("sap").clone();
        let dynamics = models.dynamics().expect("dynamics").clone();
        let level = sap_datasets::levels::shipped(sap_datasets::levels::TRAIN).expect("level");
        let mut env = Platformer::new(level, Default::default()).expect("env");
        let (mut obs, _) = env.reset(0);
        for _ in 0..30 {
            obs = env.step(1).expect("step").observation;
        }
        let state = env.state().cloned().expect("state");
        let (x, y) = env.obs_position(&state.world);
        let start = Imagined::new(x as f32, y as f32, [1; 3], [[0.0; 2]; 3]);
        let (mut fs, mut fd) = (
            FrozenScorer::new(&sap.params),
            FrozenDynamics::new(&dynamics.params),
        );
        fs.set_frame(&obs.data);
        fd.set_frame(&obs.data);
        let mut bs = BurnScorer::new(&sap.params, &obs.data);
        let mut bd = BurnDynamics::new(&dynamics.params, &obs.data);
        let cfg = mario_plan_paper();
        let (fast, slow) = decisions(&cfg, (&mut fs, &mut fd), (&mut bs, &mut bd), start, 2);
        assert_eq!(fast.action, slow.action);
        let scale = slow.values.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        for (f, s) in fast.values.iter().zip(&slow.values) {
            assert!((f - s).abs() <= 1e-4 * scale, "{f} vs {s}");
        }
        // The rollouts did spread out (else this test would not split anything).
        let mut seen: Vec<(i32, i32)> = Vec::new();
        let mut states = vec![start; 128];
        for t in 0..9 {
            let acts: Vec<usize> = fast.sequences.iter().map(|q| q[t]).collect();
            states = fd
                .predict(&states, &acts)
                .into_iter()
                .map(|p| p.0)
                .collect();
            seen.extend(states.iter().map(Imagined::pixel));
        }
        seen.sort_unstable();
        seen.dedup();
        assert!(seen.len() > 64, "only {} positions", seen.len());
    }

    /// The planner cuts the dynamics crop at the side the network was trained
    /// on: at sides other than the appendix's 30 its predictions and plans
    /// still equal burn's on crops cut at that side.
    #[test]
    fn dynamics_of_any_crop_side_plan_on_their_own_crops() {
        let obs = frame(5);
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 1);
        for side in [21, 36] {
            let config = sap_models::platformer::net::DynamicsCnnConfig {
                side,
                ..Default::default()
            };
            config.validate().expect("a valid side");
            let dp = DynamicsCnnParams::init(&config, 4);
            let mut fast = FrozenDynamics::new(&dp);
            fast.set_frame(&obs);
            let mut slow = BurnDynamics::new(&dp, &obs);
            let states: Vec<Imagined> = [(40.0, 60.0), (2.0, 3.0), (83.0, 80.0), (-9.0, 50.0)]
                .iter()
                .map(|&(x, y)| Imagined::new(x, y, [1, 0, 3], [[1.0, -2.0]; 3]))
                .collect();
            let actions = [0, 2, 4, 1];
            let (f, s) = (
                fast.predict(&states, &actions),
                slow.predict(&states, &actions),
            );
            for ((fs, fd), (ss, sd)) in f.iter().zip(&s) {
                assert!(
                    (fs.x - ss.x).abs() < 1e-3 && (fs.y - ss.y).abs() < 1e-3,
                    "side {side}"
                );
                assert!((fd - sd).abs() < 1e-4, "side {side}: done {fd} vs {sd}");
            }
            let cfg = sap_models::plan::PlannerConfig {
                horizon: 6,
                samples: 32,
                ..Default::default()
            };
            let start = states[0];
            let (mut fs, mut bs) = (FrozenScorer::new(&p), BurnScorer::new(&p, &obs));
            fs.set_frame(&obs);
            let (a, b) = decisions(&cfg, (&mut fs, &mut fast), (&mut bs, &mut slow), start, 3);
            assert_eq!(
                (a.action, &a.sequences),
                (b.action, &b.sequences),
                "side {side}"
            );
        }
    }
}
