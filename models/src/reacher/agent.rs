//! The policy a method names, and MBHP's prior.

use super::config::{Method, Planner, ReacherExperiment};
use super::dynamics::LearnedDynamics;
use super::models::Models;
use super::rudder::RudderPolicy;
use crate::error::{Error, Result};
use crate::eval::MpcPolicy;
use crate::plan::{Dynamics, EnvDynamics, Scorer};
use crate::rollout::Explained;
use crate::scorer::ViewScorer;
use sap_datasets::{BiasedRandomWalk, UniformRandom};
use sap_envs::reacher::{Reacher, ReacherState, signs};

/// MBHP's prior: each step scores the y component of its action (+-0.5).
#[derive(Debug, Clone, Copy)]
pub struct TowardsGoal;

impl Scorer<ReacherState> for TowardsGoal {
    fn score(&mut self, _states: &[ReacherState], actions: &[usize], out: &mut [f32]) {
        for (o, &a) in out.iter_mut().zip(actions) {
            *o = 0.5 * signs(a)[1] as f32;
        }
    }
}

/// The agent of `method` in `env`.
pub fn agent_for(
    method: Method,
    exp: &ReacherExperiment,
    env: &Reacher,
    nets: &Models,
) -> Result<Box<dyn Explained<Reacher>>> {
    nets.check(method)?;
    // Planning never stops at the goal plane: plans that cross it early
    // would be cut short and lose the scores of their later steps.
    let world = env.without_goal();
    let dynamics = |perfect: bool| -> Result<Box<dyn Dynamics<ReacherState>>> {
        Ok(match (perfect, &nets.dynamics) {
            (true, _) => Box::new(EnvDynamics::new(world.clone())),
            (false, Some(net)) => Box::new(LearnedDynamics::new(world.clone(), net.clone())?),
            (false, None) => return Err(Error::MissingNetwork("dynamics".into())),
        })
    };
    let mpc = |scorer: Box<dyn Scorer<ReacherState>>,
               perfect: bool|
     -> Result<Box<dyn Explained<Reacher>>> {
        Ok(Box::new(MpcPolicy::new(
            exp.plan.clone(),
            scorer,
            dynamics(perfect)?,
        )))
    };
    let sap = || -> Result<Box<dyn Scorer<ReacherState>>> {
        let net = nets
            .sap
            .as_ref()
            .ok_or_else(|| Error::MissingNetwork("sap".into()))?;
        Ok(Box::new(ViewScorer::new(env.clone(), net.clone())?))
    };
    let rudder = |perfect: bool| -> Result<Box<dyn Explained<Reacher>>> {
        let net = nets
            .rudder
            .clone()
            .ok_or_else(|| Error::MissingNetwork("rudder".into()))?;
        Ok(Box::new(RudderPolicy::new(
            exp.plan.clone(),
            env,
            net,
            dynamics(perfect)?,
        )?))
    };
    match method {
        Method::Plan {
            by: Planner::Sap,
            perfect,
        } => mpc(sap()?, perfect),
        Method::Plan {
            by: Planner::Mbhp,
            perfect,
        } => mpc(Box::new(TowardsGoal), perfect),
        Method::Plan {
            by: Planner::Rudder,
            perfect,
        } => rudder(perfect),
        Method::Random => Ok(Box::new(UniformRandom)),
        Method::Explore => Ok(Box::new(BiasedRandomWalk::new(exp.explore.clone()))),
    }
}
