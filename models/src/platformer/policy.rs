//! The platformer's policies: MPC over a frozen frame with a learned or a
//! hand-written score (SAP, its no-spatial ablation, MBHP) and a learned or
//! a perfect dynamics model, and behaviour cloning. All plan through
//! [`crate::plan::plan`]; only the scorer and the dynamics differ. Generic
//! over the Mario backend ([`MarioWorld`]): our engine by default, or the NES.

use super::data::{ViewKind, WHOLE_DIM};
use crate::error::{Error, Result};
use crate::plan::{Dynamics, EnvDynamics, Plan, PlannerConfig, Scorer, TrueReward, plan};
use crate::platformer::net::{DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams, ScoreEnsemble};
use crate::platformer::net_infer::FastScorer;
use crate::platformer::planner::{FrozenDynamics, FrozenScorer, History, Imagined};
use rand::Rng as _;
use sap_datasets::Policy;
use sap_datasets::platformer::{Runner, Sight};
use sap_envs::MarioWorld;
use sap_envs::platformer::{Platformer, RegionLayout};
use sap_envs::seed::Rng;
use serde::{Deserialize, Serialize};

/// MBHP's human prior: +1 for any action that moves or jumps right, 0 for NOOP.
#[derive(Debug, Clone, Copy, Default)]
pub struct RightwardPrior;

impl<S> Scorer<S> for RightwardPrior {
    fn score(&mut self, _: &[S], actions: &[usize], out: &mut [f32]) {
        for (o, &a) in out.iter_mut().zip(actions) {
            *o = f32::from(u8::from(a != 0));
        }
    }
}

/// Where scores come from.
#[derive(Debug, Clone)]
pub enum ScoreSource {
    /// A learned scoring CNN (SAP or the no-spatial ablation).
    Learned(Box<ScoreCnnParams>),
    /// The mean score of several (`sap-ensemble`).
    Ensemble(Vec<ScoreCnnParams>),
    /// MBHP's prior.
    Prior,
    /// The engine's own reward (the distance a step gains); plans only with
    /// the engine's dynamics.
    TrueReward,
}

/// Where predicted positions come from.
#[derive(Debug, Clone)]
pub enum DynamicsSource {
    Learned(Box<DynamicsCnnParams>),
    /// The engine itself, without sticky actions (the planner's own actions
    /// are what it imagines): the paper's "GT dynamics".
    Perfect(PerfectFrames),
}

/// What a learned scorer sees when it plans with the engine's own dynamics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PerfectFrames {
    /// The decision's frozen frame, cut where the engine puts the agent: only
    /// the dynamics differ from the learned-dynamics planner.
    #[default]
    Frozen,
    /// The frame the engine renders at each imagined step, as the authors'
    /// `mpc/mario/mpc_perfect.py` scores it.
    Real,
}

/// Scores engine states on their own rendered frames ([`PerfectFrames::Real`]).
struct OnRealFrames<'a, E: MarioWorld> {
    env: &'a E,
    net: &'a mut FastScorer,
    config: &'a ScoreCnnConfig,
    view: Vec<f32>,
    out: Vec<f32>,
}

impl<E: MarioWorld> Scorer<E::State> for OnRealFrames<'_, E> {
    fn score(&mut self, states: &[E::State], actions: &[usize], out: &mut [f32]) {
        let c = self.config;
        let kind = if c.positions == 1 {
            ViewKind::Whole
        } else {
            ViewKind::Regions
        };
        let (rows, width) = (kind.rows_per_step(), kind.row_dim() * kind.rows_per_step());
        self.view.resize(states.len() * width, 0.0);
        for (s, v) in states.iter().zip(self.view.chunks_mut(width)) {
            let mut obs = self.env.observe(s).data;
            c.frames.apply(&mut obs);
            kind.cut(&obs, c.layout, self.env.obs_position(s), v);
        }
        self.net
            .forward(&self.view, states.len() * rows, &mut self.out);
        let k = c.outputs();
        for (i, (&a, o)) in actions.iter().zip(out.iter_mut()).enumerate() {
            *o = (0..rows)
                .map(|l| self.out[(i * rows + l) * k + a * c.positions + l])
                .sum();
        }
    }
}

/// Scores a real engine state as the imagined agent at the same place over
/// the frozen frame, so a frozen-frame scorer can plan with perfect dynamics.
struct OnFrozenFrame<'a, E: MarioWorld> {
    inner: &'a mut dyn Scorer<Imagined>,
    anchor: &'a E::State,
    origin: Imagined,
    buf: Vec<Imagined>,
}

impl<E: MarioWorld> Scorer<E::State> for OnFrozenFrame<'_, E> {
    fn score(&mut self, states: &[E::State], actions: &[usize], out: &mut [f32]) {
        self.buf.clear();
        for s in states {
            let d = E::frame_shift(self.anchor, s);
            let mut im = self.origin;
            im.x += d[0];
            im.y += d[1];
            self.buf.push(im);
        }
        self.inner.score(&self.buf, actions, out);
    }
}

/// The dynamics a [`PlatformerMpc`] plans with.
enum Model<E> {
    Learned(Box<FrozenDynamics>),
    Engine(Box<EnvDynamics<E>>),
}

/// MPC on the platformer: each step freezes the observation, plans
/// `config.samples` random sequences over it and executes the first action.
pub struct PlatformerMpc<E: MarioWorld = Platformer> {
    pub config: PlannerConfig,
    scorer: Option<FrozenScorer>,
    /// The scorer again, for scoring rendered frames ([`PerfectFrames::Real`]).
    real: Option<(FastScorer, ScoreCnnConfig)>,
    /// The engine's reward, for the oracle.
    oracle: Option<TrueReward<E>>,
    model: Model<E>,
    history: History<E>,
    /// The last decision and the imagined start it planned from, for callers that show plans.
    pub last: Option<(Imagined, Plan)>,
    /// With [`Self::attribute`] on, the action each decision would have
    /// taken with each sub-region's score left out, the last decision's.
    pub attribution: Vec<usize>,
    attribute: bool,
}

impl<E: MarioWorld> std::fmt::Debug for PlatformerMpc<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlatformerMpc")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl<E: MarioWorld> PlatformerMpc<E> {
    /// `world` is the level's world (its sticky-free copy is the perfect dynamics).
    pub fn new(
        config: PlannerConfig,
        scores: &ScoreSource,
        dynamics: &DynamicsSource,
        world: &E,
    ) -> Result<Self> {
        config.validate()?;
        let learned: Option<&[ScoreCnnParams]> = match scores {
            ScoreSource::Learned(p) => {
                p.validate()?;
                Some(std::slice::from_ref(p))
            }
            ScoreSource::Ensemble(members) => {
                ScoreEnsemble {
                    members: members.clone(),
                }
                .validate()?;
                Some(members)
            }
            ScoreSource::Prior | ScoreSource::TrueReward => None,
        };
        let oracle = match (scores, dynamics) {
            (ScoreSource::TrueReward, DynamicsSource::Perfect(_)) => {
                Some(TrueReward::new(world.without_sticky()))
            }
            (ScoreSource::TrueReward, DynamicsSource::Learned(_)) => {
                return Err(Error::unsupported(
                    "the oracle's reward is the engine's: it plans with the engine's dynamics",
                ));
            }
            _ => None,
        };
        let scorer = learned.map(FrozenScorer::mean_of);
        let real = match (learned, dynamics) {
            (Some([p]), DynamicsSource::Perfect(PerfectFrames::Real)) => {
                Some((FastScorer::new(p), p.config.clone()))
            }
            (Some(_), DynamicsSource::Perfect(PerfectFrames::Real)) => {
                return Err(Error::unsupported(
                    "an ensemble scores the frozen frame only (`[eval] perfect_frames = \"frozen\"`)",
                ));
            }
            _ => None,
        };
        let model = match dynamics {
            DynamicsSource::Learned(p) => {
                p.validate()?;
                Model::Learned(Box::new(FrozenDynamics::new(p)))
            }
            DynamicsSource::Perfect(frames) => {
                // Scoring the frozen frame needs only where the engine puts
                // the agent, not the pictures it would draw.
                let copy = || match frames {
                    PerfectFrames::Frozen => world.without_sticky().without_pictures(),
                    PerfectFrames::Real => world.without_sticky(),
                };
                let worlds = (0..E::PLAN_THREADS.max(1)).map(|_| copy()).collect();
                Model::Engine(Box::new(EnvDynamics::on(worlds)))
            }
        };
        Ok(Self {
            config,
            scorer,
            real,
            oracle,
            model,
            history: History::default(),
            last: None,
            attribution: vec![],
            attribute: false,
        })
    }

    /// Plans from `state` (which must follow the previous call's state, or
    /// start an episode) and returns the decision.
    pub fn decide(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> Plan {
        let start = self.history.start(env, state);
        let before = self.attribute.then(|| rng.clone());
        let p = self.plan_from(env, state, start, rng);
        if let Some(before) = before {
            self.attribution = (0..)
                .map_while(|r| self.decide_without(env, state, r, &mut before.clone()))
                .map(|p| p.action)
                .collect();
        }
        p
    }

    /// The scorer's sub-regions around the agent at `state`, as rectangles
    /// `[x, y, width, height]` in the world's picture: where
    /// [`Self::attribution`]'s regions are drawn. Empty without sub-regions.
    pub fn region_boxes(&self, env: &E, state: &E::State) -> Vec<[f32; 4]> {
        let Some(s) = self.scorer.as_ref().filter(|s| s.positions() > 1) else {
            return vec![];
        };
        let (x, y) = env.obs_position(state);
        let side = s.side() as f32;
        s.layout()
            .corners(x, y)
            .iter()
            .map(|&(cx, cy)| {
                let [x0, y0] = env.picture_point(state, cx as f32, cy as f32);
                let [x1, y1] = env.picture_point(state, cx as f32 + side, cy as f32 + side);
                [x0, y0, x1 - x0, y1 - y0]
            })
            .collect()
    }

    /// Makes every decision also decide once per sub-region with that
    /// region's score left out, on the same sampled sequences, and keep the
    /// actions in [`Self::attribution`]: which regions the choice rests on.
    /// Refused without a learned sub-region scorer (MBHP's prior, the
    /// no-spatial scorer's single view, the oracle).
    pub fn attribute(&mut self) -> Result<()> {
        if self.scorer.as_ref().is_none_or(|s| s.positions() < 2) || self.real.is_some() {
            return Err(Error::unsupported(
                "attribution leaves out one sub-region's score at a time: it needs a planner \
                 with a learned sub-region scorer on the frozen frame (`sap`, `sap-perfect`, \
                 `sap-ensemble`)",
            ));
        }
        self.attribute = true;
        Ok(())
    }

    /// Brings the dynamics' history up to `state` without planning: a state
    /// of the same episode after the last one seen, or an episode's start.
    pub fn follow(&mut self, env: &E, state: &E::State) {
        self.history.start(env, state);
    }

    /// The last decision (made at `state`) again, with the learned scorer's
    /// sub-region `region` left out of every imagined step's score: whether
    /// the plan rests on that region. `None` when there was no decision or
    /// no learned sub-region scorer; the last decision stays the last.
    pub fn decide_without(
        &mut self,
        env: &E,
        state: &E::State,
        region: usize,
        rng: &mut Rng,
    ) -> Option<Plan> {
        let last = self.last.clone()?;
        let scorer = self.scorer.as_mut().filter(|s| region < s.positions())?;
        scorer.drop_region(Some(region));
        let p = self.plan_from(env, state, last.0, rng);
        if let Some(s) = self.scorer.as_mut() {
            s.drop_region(None);
        }
        self.last = Some(last);
        Some(p)
    }

    fn plan_from(&mut self, env: &E, state: &E::State, start: Imagined, rng: &mut Rng) -> Plan {
        let obs = env.observe(state);
        let actions = env.spec().action_count();
        let mut prior = RightwardPrior;
        let scorer: &mut dyn Scorer<Imagined> = match &mut self.scorer {
            Some(s) => {
                s.set_frame(&obs.data);
                s
            }
            None => &mut prior,
        };
        let p = match &mut self.model {
            Model::Learned(d) => {
                d.set_frame(&obs.data);
                plan(&self.config, actions, scorer, d.as_mut(), &start, rng)
            }
            Model::Engine(engine) => {
                let engine: &mut dyn Dynamics<E::State> = engine.as_mut();
                if let Some(oracle) = &mut self.oracle {
                    plan(&self.config, actions, oracle, engine, state, rng)
                } else if let Some((net, config)) = &mut self.real {
                    let mut on = OnRealFrames {
                        env,
                        net,
                        config,
                        view: vec![],
                        out: vec![],
                    };
                    plan(&self.config, actions, &mut on, engine, state, rng)
                } else {
                    let mut on = OnFrozenFrame::<E> {
                        inner: scorer,
                        anchor: state,
                        origin: start,
                        buf: vec![],
                    };
                    plan(&self.config, actions, &mut on, engine, state, rng)
                }
            }
        };
        self.last = Some((start, p.clone()));
        p
    }
}

impl<E: MarioWorld> PlatformerMpc<E> {
    /// Where the model imagines the agent (observation pixels of the last
    /// decision's frozen frame) after each of `actions` from the last
    /// decision's start, with the predicted probability that the episode
    /// ended by then: what the explorer draws as a plan. `state` is the
    /// state that decision was made in. Empty before the first decision.
    pub fn imagine(&mut self, state: &E::State, actions: &[usize]) -> Vec<([f32; 2], f32)> {
        let Some((origin, _)) = self.last else {
            return vec![];
        };
        let mut path = Vec::with_capacity(actions.len());
        match &mut self.model {
            Model::Learned(d) => {
                let mut s = origin;
                for &a in actions {
                    let Some((next, done)) = d.predict(&[s], &[a]).pop() else {
                        break;
                    };
                    s = next;
                    path.push(([s.x, s.y], done));
                }
            }
            Model::Engine(engine) => {
                let mut s = state.clone();
                for &a in actions {
                    let Some((next, done)) = engine.predict(&[s], &[a]).pop() else {
                        break;
                    };
                    let d = E::frame_shift(state, &next);
                    path.push(([origin.x + d[0], origin.y + d[1]], done));
                    s = next;
                }
            }
        }
        path
    }
}

impl<E: MarioWorld> Policy<E> for PlatformerMpc<E> {
    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        self.decide(env, state, rng).action
    }
}

/// Any of the platformer's policies, as evaluation and the explorer build
/// them from a method name (see [`super::agent::agent_for`]).
#[derive(Debug)]
pub enum Agent<E: MarioWorld = Platformer> {
    Mpc(Box<PlatformerMpc<E>>),
    Rudder(Box<super::rudder::RudderPolicy<E>>),
    Clone(Box<ClonePolicy>),
    Explore(Runner),
}

impl<E: MarioWorld + Sight> Policy<E> for Agent<E> {
    fn begin_episode(&mut self, env: &E, rng: &mut Rng) {
        match self {
            Agent::Mpc(p) => p.begin_episode(env, rng),
            Agent::Rudder(p) => p.begin_episode(),
            Agent::Clone(p) => p.begin_episode(env, rng),
            Agent::Explore(p) => p.begin_episode(env, rng),
        }
    }

    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        match self {
            Agent::Mpc(p) => p.act(env, state, rng),
            Agent::Rudder(p) => p.decide(env, state, rng).action,
            Agent::Clone(p) => p.act(env, state, rng),
            Agent::Explore(p) => p.act(env, state, rng),
        }
    }

    fn set_episode(&mut self, i: usize) {
        if let Agent::Explore(p) = self {
            Policy::<E>::set_episode(p, i);
        }
    }
}

/// Behaviour cloning: actions sampled from the cloned net's softmax (the
/// paper: argmax gets stuck at the first pipe of 1-1). The net reads the
/// agent-centred view (`bc`, `bc-privileged`) or DARLA's latent of it.
#[derive(Debug, Clone)]
pub struct ClonePolicy {
    net: Cloned,
    view: Vec<f32>,
    out: Vec<f32>,
}

#[derive(Debug, Clone)]
enum Cloned {
    View(Box<FastScorer>),
    Darla(Box<super::darla::FrozenDarla>),
}

impl ClonePolicy {
    pub fn new(params: &ScoreCnnParams) -> Result<Self> {
        params.validate()?;
        if params.config.input_len() != WHOLE_DIM || params.config.positions != 1 {
            return Err(Error::data(
                "behaviour cloning needs the whole-view network",
            ));
        }
        Ok(Self::on(Cloned::View(Box::new(FastScorer::new(params)))))
    }

    /// Cloning on DARLA's frozen latent.
    pub fn darla(params: &super::darla::DarlaParams) -> Result<Self> {
        let net = super::darla::FrozenDarla::new(params)?;
        Ok(Self::on(Cloned::Darla(Box::new(net))))
    }

    fn on(net: Cloned) -> Self {
        Self {
            net,
            view: vec![0.0; WHOLE_DIM],
            out: vec![],
        }
    }

    /// The action probabilities at `state`.
    pub fn probabilities<E: MarioWorld>(&mut self, env: &E, state: &E::State) -> Vec<f32> {
        let obs = env.observe(state);
        let (whole, at) = (RegionLayout::Window, env.obs_position(state));
        ViewKind::Whole.cut(&obs.data, whole, at, &mut self.view);
        match &mut self.net {
            // PPO's network has its two values after the logits.
            Cloned::View(net) => {
                net.forward(&self.view, 1, &mut self.out);
                self.out.truncate(env.spec().action_count());
            }
            // Already probabilities (our own network's f32 output, so an
            // error cannot happen; an empty answer would act NOOP).
            Cloned::Darla(net) => return net.probabilities(&self.view).unwrap_or_default(),
        }
        let m = self.out.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = self.out.iter().map(|z| (z - m).exp()).collect();
        let sum: f32 = e.iter().sum();
        e.into_iter().map(|v| v / sum).collect()
    }
}

impl<E: MarioWorld> Policy<E> for ClonePolicy {
    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        let p = self.probabilities(env, state);
        let mut u: f32 = rng.random_range(0.0..1.0);
        for (a, &q) in p.iter().enumerate() {
            if u < q {
                return a;
            }
            u -= q;
        }
        p.len().max(1) - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::Env;
    use sap_envs::platformer::Frames;

    #[test]
    fn real_frames_score_each_engine_state_on_its_own_render() {
        let level = sap_datasets::levels::shipped(sap_datasets::levels::TRAIN).expect("level");
        let mut env = Platformer::new(level, Default::default()).expect("env");
        env.reset(0);
        let mut states = vec![];
        for _ in 0..24 {
            env.step(2).expect("step");
            states.push(env.state().cloned().expect("state"));
        }
        let config = ScoreCnnConfig {
            frames: Frames::Newest,
            layout: RegionLayout::Canvas,
            ..Default::default()
        };
        let p = ScoreCnnParams::init(&config, 3);
        let mut net = FastScorer::new(&p);
        let mut on = OnRealFrames {
            env: &env,
            net: &mut net,
            config: &p.config,
            view: vec![],
            out: vec![],
        };
        let (picked, actions) = ([&states[4], &states[23]], [1, 4]);
        let mut got = [0.0; 2];
        on.score(&picked.map(Clone::clone), &actions, &mut got);
        for ((s, a), got) in picked.iter().zip(actions).zip(got) {
            let mut frozen = FrozenScorer::new(&p);
            frozen.set_frame(&env.observe(s).data);
            let (x, y) = MarioWorld::obs_position(&env, *s);
            let want: f32 = frozen.region_scores(x, y, 5)[a].iter().sum();
            assert!(
                (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                "{got} vs {want}"
            );
        }
        // On the first state's frozen frame the later state scores otherwise.
        let mut frozen = FrozenScorer::new(&p);
        frozen.set_frame(&env.observe(&states[4]).data);
        let (x, y) = MarioWorld::obs_position(&env, &states[4]);
        let d = <Platformer as MarioWorld>::frame_shift(&states[4], &states[23]);
        let far = (x + d[0].round() as i32, y + d[1].round() as i32);
        let frozen_score: f32 = frozen.region_scores(far.0, far.1, 5)[4].iter().sum();
        assert_ne!(frozen_score, got[1]);
    }
}
