//! PPO with RND on Mario (`sap rl`): the policy reads what behaviour cloning
//! reads, the 36x36 window of the four stacked frames around the agent, and
//! RND judges the window's newest frame. Trained with the final sparse
//! reward it is the paper's "RL curiosity" baseline (`ppo-rnd`); trained on
//! curiosity alone and stopped early, then acting epsilon-greedily, it is
//! the paper's exploration policy (`sap collect --policy rnd`).

use super::ENV;
use super::config::PlatformerExperiment;
use super::data::{ViewKind, WHOLE, WHOLE_DIM};
use super::models::Net;
use super::net::ScoreCnnParams;
use super::policy::ClonePolicy;
use super::ppo::{PpoLog, RlView, train_ppo};
use crate::checkpoint::NetCheckpoint;
use crate::error::Result;
use rand::Rng as _;
use sap_datasets::Policy;
use sap_datasets::platformer::RunnerConfig;
use sap_envs::level::Level;
use sap_envs::platformer::{Platformer, RegionLayout, STACK};
use sap_envs::seed::{self, Rng};
use sap_envs::{Env, MarioWorld};

/// Behaviour cloning's view as the policy's image, its newest frame as RND's.
#[derive(Debug, Default)]
pub struct MarioView;

impl<E: MarioWorld> RlView<E> for MarioView {
    fn shape(&self) -> (usize, usize) {
        (STACK, WHOLE)
    }

    fn write(&mut self, env: &E, state: &E::State, policy: &mut [f32], novelty: &mut [f32]) {
        let obs = env.observe(state);
        let at = env.obs_position(state);
        ViewKind::Whole.cut(&obs.data, RegionLayout::Window, at, policy);
        novelty.copy_from_slice(&policy[WHOLE_DIM - WHOLE * WHOLE..]);
    }
}

/// Trains `[ppo]` in `level`'s world (sticky actions and the time limit of
/// `[env]`); the checkpoint's report holds the learning curve.
pub fn train_rl(
    exp: &PlatformerExperiment,
    level: &Level,
    seed: u64,
    progress: &mut dyn FnMut(&PpoLog),
) -> Result<NetCheckpoint<ScoreCnnParams>> {
    exp.validate()?;
    let make = || exp.world(level.clone());
    let (params, report) = train_ppo(
        &make,
        &mut MarioView,
        &exp.ppo,
        seed::derive(seed, Net::PpoRnd.name()),
        progress,
    )?;
    Ok(NetCheckpoint::new(
        Net::PpoRnd.name(),
        ENV,
        &level.name,
        seed,
        &exp.ppo,
        report,
        params,
    ))
}

/// The trained policy acting epsilon-greedily: its most likely action, or
/// with probability epsilon a uniformly random one, epsilon following the
/// exploration schedule of `[explore]` over the trajectories.
#[derive(Debug, Clone)]
pub struct EpsilonGreedy {
    net: ClonePolicy,
    schedule: RunnerConfig,
    episode: usize,
    epsilon: f32,
}

impl EpsilonGreedy {
    pub fn new(params: &ScoreCnnParams, schedule: RunnerConfig) -> Result<Self> {
        Ok(Self {
            net: ClonePolicy::new(params)?,
            schedule,
            episode: 0,
            epsilon: 0.0,
        })
    }
}

impl Policy<Platformer> for EpsilonGreedy {
    fn begin_episode(&mut self, _env: &Platformer, _rng: &mut Rng) {
        self.epsilon = self.schedule.epsilon(self.episode);
        self.episode += 1;
    }

    fn set_episode(&mut self, i: usize) {
        self.episode = i;
    }

    fn act(
        &mut self,
        env: &Platformer,
        state: &<Platformer as Env>::State,
        rng: &mut Rng,
    ) -> usize {
        let n = env.spec().action_count();
        if rng.random::<f32>() < self.epsilon {
            return rng.random_range(0..n);
        }
        let p = self.net.probabilities(env, state);
        super::planner::greedy_actions(&p, n)
            .first()
            .map_or(0, |&a| usize::from(a))
    }
}
