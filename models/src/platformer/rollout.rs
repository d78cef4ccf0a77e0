//! A recorded episode of a platformer policy (the explorer's rollouts):
//! the shared recorder with the platformer's agent, positions and imagined paths.

use super::PlatformerExperiment;
use super::experiment::{Method, Models, agent_for};
use super::policy::Agent;
use crate::rollout::{Decision, Explained, Rollout, record};
use sap_envs::platformer::{Platformer, PlatformerState, SUB, TILE};

fn centre(state: &PlatformerState) -> [f32; 2] {
    let b = &state.world.body;
    [(b.x / SUB + TILE / 2) as f32, (b.y / SUB + TILE / 2) as f32]
}

impl Explained<Platformer> for Agent {
    fn explain(
        &mut self,
        env: &Platformer,
        state: &PlatformerState,
        keep: usize,
    ) -> Option<Decision> {
        let Agent::Mpc(mpc) = self else {
            return None;
        };
        let (_, plan) = mpc.last.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            mpc.imagine(state, actions)
                .into_iter()
                .map(|([x, y], d)| {
                    let (lx, ly) = env.level_point(state.world.camera, x, y);
                    ([lx, ly], d)
                })
                .unzip()
        }))
    }
}

/// Runs `method` for one episode of `env` from `seed` (as evaluation does),
/// keeping up to `keep` candidates per decision (the best first); positions
/// in level pixels. A `stop` that says so abandons the episode with an error.
pub fn rollout(
    exp: &PlatformerExperiment,
    models: &Models,
    env: &mut Platformer,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<Rollout, String> {
    let mut agent = agent_for(&Method::parse(method)?, exp, env, models)?;
    let (steps, end, t) = record(env, &mut agent, (seed, keep), stop, &|s| {
        (centre(s), s.world.camera)
    })?;
    Ok(Rollout {
        method: method.to_string(),
        level: env.layout().level.name.clone(),
        seed,
        steps,
        end,
        result: t.terminal_reward,
        metric: "distance".into(),
        terminated: t.terminated,
        voxels: vec![],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(max_steps: u32) -> (PlatformerExperiment, Platformer) {
        let mut exp = PlatformerExperiment::default();
        exp.plan.samples = 16;
        exp.plan.horizon = 4;
        exp.env.max_steps = max_steps;
        let level = sap_datasets::levels::shipped("train").expect("shipped level");
        let env = exp.world(level).expect("world");
        (exp, env)
    }

    #[test]
    fn a_rollout_records_each_decision_and_its_imagined_plans() {
        let (exp, mut env) = setup(12);
        let models = Models::default();
        let r = rollout(&exp, &models, &mut env, "mbhp-perfect", (5, 3), &|| false)
            .expect("mbhp-perfect needs no networks");
        assert_eq!(r.steps.len(), 12);
        assert!(!r.terminated, "12 steps end at the time limit");
        assert!(
            r.result > 0.0 && r.end[0] > r.steps[0].x,
            "MBHP moves right"
        );
        for s in &r.steps {
            let d = s.decision.as_ref().expect("MPC decides every step");
            assert_eq!(d.samples, 16);
            assert_eq!(d.candidates.len(), 3);
            let chosen = &d.candidates[0];
            assert_eq!(chosen.actions[0], s.action, "the chosen plan comes first");
            assert_eq!(chosen.path.len(), 4);
            assert!(d.value_min <= chosen.value && chosen.value <= d.value_max);
            // Perfect dynamics imagine the first step where the engine (without
            // sticky actions) takes the agent: near its start, in level pixels.
            assert!(
                (chosen.path[0][0] - s.x).abs() < 16.0,
                "{:?} vs {}",
                chosen.path[0],
                s.x
            );
        }
        // The same seed gives the same rollout; unknown methods and missing nets are errors.
        let again = rollout(&exp, &models, &mut env, "mbhp-perfect", (5, 3), &|| false);
        assert_eq!(again.as_ref().ok(), Some(&r));
        assert!(rollout(&exp, &models, &mut env, "sap", (5, 3), &|| false).is_err());
        assert!(rollout(&exp, &models, &mut env, "nope", (5, 3), &|| false).is_err());
        // A stopped rollout is an error, not a short episode.
        let stopped = rollout(&exp, &models, &mut env, "mbhp-perfect", (5, 3), &|| true);
        assert!(stopped.is_err());
    }
}
