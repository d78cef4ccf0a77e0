//! RUDDER on the reacher (the generic LSTM and its MPC are [`crate::rudder`]).
//! A step's features are what the hand sees and does: the share of solid
//! voxels in each of its 26 sub-regions, the action one-hot and the last move.

use crate::error::Result;
use crate::plan::{Dynamics, PlannerConfig};
use crate::rollout::{Decision, Explained, imagine};
pub use crate::rudder::{FrozenRudder, RudderConfig, RudderData, RudderParams, train_rudder};
use crate::rudder::{RudderMpc, StepFeatures};
use sap_datasets::{Policy, Trajectory};
use sap_envs::reacher::{ACTION_NAMES, Reacher, ReacherState};
use sap_envs::seed::Rng;
use sap_envs::{ContingentView, Env};
use std::sync::Arc;

const ACTIONS: usize = ACTION_NAMES.len();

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

/// Every trajectory's step features, with its return.
pub fn sequences(env: &Reacher, trajectories: &[Trajectory<ReacherState>]) -> RudderData {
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
    RudderData {
        features: width,
        sequences,
        returns: trajectories.iter().map(|t| t.terminal_reward).collect(),
    }
}

/// The reacher's step features for the LSTM.
#[derive(Debug, Clone)]
pub struct ReacherFeatures(pub Reacher);

impl StepFeatures<ReacherState> for ReacherFeatures {
    fn width(&self) -> usize {
        feature_len(&self.0)
    }

    fn write(&mut self, state: &ReacherState, action: usize, out: &mut [f32]) {
        write_features(&self.0, state, action, out);
    }
}

type Mpc = RudderMpc<ReacherState, ReacherFeatures, Box<dyn Dynamics<ReacherState>>>;

/// RUDDER's MPC on the reacher.
#[derive(Debug)]
pub struct RudderPolicy {
    mpc: Mpc,
}

impl RudderPolicy {
    pub fn new(
        plan: PlannerConfig,
        env: &Reacher,
        net: Arc<FrozenRudder>,
        dynamics: Box<dyn Dynamics<ReacherState>>,
    ) -> Result<Self> {
        let f = ReacherFeatures(env.clone());
        Ok(Self {
            mpc: RudderMpc::new(plan, net, [f.clone(), f], dynamics)?,
        })
    }
}

impl Policy<Reacher> for RudderPolicy {
    fn begin_episode(&mut self, _env: &Reacher, _rng: &mut Rng) {
        self.mpc.begin_episode();
    }

    fn act(&mut self, env: &Reacher, state: &ReacherState, rng: &mut Rng) -> usize {
        self.mpc
            .decide(state.clone(), env.spec().action_count(), rng)
            .action
    }
}

impl Explained<Reacher> for RudderPolicy {
    /// The imagined paths come from the planner's own dynamics, as it planned.
    fn explain(&mut self, env: &Reacher, _state: &ReacherState, keep: usize) -> Option<Decision> {
        let (here, plan) = self.mpc.decision.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            imagine(&mut self.mpc.dynamics, &here, actions, |s| {
                env.side_point(s.state.hand.map(i32::from))
            })
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervised::SupervisedConfig;
    use sap_envs::seed;

    /// Trained on a little exploration data, the LSTM's last prediction
    /// explains much of the held-out returns' spread, and the MPC on its
    /// redistributed rewards makes progress towards the goal.
    #[test]
    fn rudder_learns_to_predict_returns() {
        use crate::reacher::TRAIN_LEVEL;
        use crate::reacher::collect::collect_data;
        use crate::reacher::config::ReacherExperiment;
        let mut exp = ReacherExperiment::default();
        exp.explore.trajectories = 200;
        exp.explore_steps = 80;
        let data = collect_data(&exp, 5, &mut |_| {}).expect("collects");
        let env = exp.world(TRAIN_LEVEL).expect("A");
        let seqs = sequences(&env, &data.trajectories);
        let train = SupervisedConfig {
            iterations: 150,
            batch: 16,
            holdout: 0.2,
            ..ReacherExperiment::default().rudder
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
