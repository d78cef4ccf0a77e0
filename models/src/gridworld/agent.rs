//! The policy a method names.

use super::config::{GridworldExperiment, Method};
use super::models::Models;
use crate::error::{Error, Result};
use crate::eval::MpcPolicy;
use crate::plan::{EnvDynamics, TrueReward};
use crate::rollout::{Decision, Explained, imagine};
use crate::scorer::{ScoringNet, ViewScorer};
use sap_datasets::{BiasedRandomWalk, Policy, UniformRandom};
use sap_envs::gridworld::{GridState, Gridworld};
use sap_envs::seed;

/// A gridworld policy: MPC (whose decisions the explorer shows) or another one.
pub enum GridAgent {
    Mpc(Box<MpcPolicy<GridState>>),
    Other(Box<dyn Policy<Gridworld>>),
}

impl std::fmt::Debug for GridAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GridAgent::Mpc(p) => p.fmt(f),
            GridAgent::Other(_) => f.write_str("GridAgent::Other"),
        }
    }
}

impl Policy<Gridworld> for GridAgent {
    fn begin_episode(&mut self, env: &Gridworld, rng: &mut seed::Rng) {
        match self {
            GridAgent::Mpc(p) => Policy::<Gridworld>::begin_episode(p.as_mut(), env, rng),
            GridAgent::Other(p) => p.begin_episode(env, rng),
        }
    }

    fn act(&mut self, env: &Gridworld, state: &GridState, rng: &mut seed::Rng) -> usize {
        match self {
            GridAgent::Mpc(p) => p.act(env, state, rng),
            GridAgent::Other(p) => p.act(env, state, rng),
        }
    }
}

impl Explained<Gridworld> for GridAgent {
    /// The imagined paths come from the planner's own dynamics, as it planned.
    fn explain(&mut self, env: &Gridworld, state: &GridState, keep: usize) -> Option<Decision> {
        let GridAgent::Mpc(mpc) = self else {
            return None;
        };
        let plan = mpc.last.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            imagine(mpc.dynamics.as_mut(), state, actions, |s| {
                env.cell_centre(s.row.into(), s.col.into())
            })
        }))
    }
}

/// The agent of `method` in `env`.
pub fn agent_for(
    method: Method,
    exp: &GridworldExperiment,
    env: &Gridworld,
    models: &Models,
) -> Result<GridAgent> {
    let mpc = |scorer: Box<dyn crate::plan::Scorer<GridState>>| {
        GridAgent::Mpc(Box::new(MpcPolicy::new(
            exp.plan.clone(),
            scorer,
            Box::new(EnvDynamics::new(env.clone())),
        )))
    };
    let learned = |net: &Option<ScoringNet>| -> Result<GridAgent> {
        let net = net
            .clone()
            .ok_or_else(|| Error::MissingNetwork(method.name().into()))?;
        Ok(mpc(Box::new(ViewScorer::new(env.clone(), net)?)))
    };
    match method {
        Method::Sap => learned(&models.sap),
        Method::SapNospatial => learned(&models.sap_nospatial),
        Method::Oracle => Ok(mpc(Box::new(TrueReward::new(env.clone())))),
        Method::Random => Ok(GridAgent::Other(Box::new(UniformRandom))),
        Method::Explore => Ok(GridAgent::Other(Box::new(BiasedRandomWalk::new(
            exp.explore.clone(),
        )))),
    }
}
