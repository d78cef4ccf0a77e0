//! A recorded episode of a Mario policy on either backend (the explorer's
//! rollouts): the shared recorder with the Mario agent, positions and
//! imagined paths in the level's picture.

use super::config::{Method, PlatformerExperiment};
use super::experiment::{Models, agent_for};
use super::policy::Agent;
use crate::error::Result;
use crate::rollout::{Decision, Explained, Rollout, record};
use sap_datasets::platformer::Sight;
use sap_envs::MarioWorld;

impl<E: MarioWorld + Sight> Explained<E> for Agent<E> {
    fn explain(&mut self, env: &E, state: &E::State, keep: usize) -> Option<Decision> {
        let in_picture = |path: Vec<([f32; 2], f32)>| {
            path.into_iter()
                .map(|([x, y], d)| (env.picture_point(state, x, y), d))
                .unzip()
        };
        match self {
            Agent::Mpc(mpc) => {
                let (_, plan) = mpc.last.clone()?;
                Some(Decision::from_plan(&plan, keep, |actions| {
                    in_picture(mpc.imagine(state, actions))
                }))
            }
            Agent::Rudder(r) => {
                let plan = r.last_plan()?.clone();
                Some(Decision::from_plan(&plan, keep, |actions| {
                    in_picture(r.imagine(actions))
                }))
            }
            Agent::Clone(_) | Agent::Explore(_) => None,
        }
    }
}

/// Runs `method` for one episode of `env` from `seed`
/// (as evaluation does), keeping up to `keep` candidates per decision;
/// positions in level pixels. Also returns the episode's states (for a
/// world that draws its picture from them). A `stop` that says so abandons
/// the episode with an error.
pub fn rollout<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    env: &mut E,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<(Rollout, Vec<E::State>)> {
    let mut agent = agent_for(&Method::parse(method)?, exp, env, models)?;
    let (steps, end, t) = record(env, &mut agent, (seed, keep), stop, &E::picture_position)?;
    let ending = match t.states.last() {
        _ if !t.terminated => "time limit",
        Some(s) if E::reached_flag(s) => "flag",
        _ => "died",
    };
    let r = Rollout {
        method: method.to_string(),
        level: env.level_name(),
        seed,
        steps,
        end,
        result: t.terminal_reward,
        metric: "distance".into(),
        terminated: t.terminated,
        ending: ending.into(),
        voxels: vec![],
    };
    Ok((r, t.states))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::platformer::Platformer;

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
        let (r, states) = rollout(&exp, &models, &mut env, "mbhp-perfect", (5, 3), &|| false)
            .expect("mbhp-perfect needs no networks");
        assert_eq!(states.len(), 13, "the start and a state after each step");
        assert_eq!(r.level, "train");
        assert_eq!(r.steps.len(), 12);
        assert!(!r.terminated, "12 steps end at the time limit");
        assert_eq!(r.ending, "time limit");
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
        assert_eq!(again.ok().map(|a| a.0), Some(r));
        assert!(rollout(&exp, &models, &mut env, "sap", (5, 3), &|| false).is_err());
        assert!(rollout(&exp, &models, &mut env, "nope", (5, 3), &|| false).is_err());
        // A stopped rollout is an error, not a short episode.
        let stopped = rollout(&exp, &models, &mut env, "mbhp-perfect", (5, 3), &|| true);
        assert!(stopped.is_err());
    }

    /// A rollout says how it ended: running into a pit is a death, reaching
    /// the exit the flag.
    #[test]
    fn a_rollout_says_whether_it_died_or_reached_the_flag() {
        let world = |name: &str, bottom: &str| {
            let sky = "-".repeat(bottom.len());
            let text = format!("{}\n{bottom}\n{bottom}\n", vec![sky; 12].join("\n"));
            let level =
                sap_envs::level::parse(&text, name, Some(sap_envs::level::Format::VglcProcessed))
                    .expect("a layout");
            let (exp, _) = setup(300);
            let env = exp.world(level).expect("world");
            (exp, env)
        };
        let models = Models::default();
        let ending = |(exp, mut env): (PlatformerExperiment, Platformer), method: &str| {
            rollout(&exp, &models, &mut env, method, (1, 1), &|| false)
                .expect("runs")
                .0
                .ending
        };
        let pit = format!("XXXXX{}", "-".repeat(35));
        assert_eq!(ending(world("pit", &pit), "explore"), "died");
        assert_eq!(
            ending(world("short", &"X".repeat(10)), "mbhp-perfect"),
            "flag"
        );
    }
}
