//! A recorded episode of a Mario policy on either backend (the explorer's
//! rollouts): the shared recorder with the Mario agent, positions and
//! imagined paths in the level's picture.

use super::agent::agent_for;
use super::config::{Method, PlatformerExperiment};
use super::models::Models;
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
                let mut d = Decision::from_plan(&plan, keep, |actions| {
                    in_picture(mpc.imagine(state, actions))
                });
                if !mpc.attribution.is_empty() {
                    d.attribution = mpc.attribution.clone();
                    d.regions = mpc.region_boxes(env, state);
                }
                Some(d)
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
/// (as evaluation does), keeping up to `keep` candidates per decision and,
/// with `attribute`, each decision's drop-one-region choices
/// ([`super::policy::PlatformerMpc::attribute`]); positions in level pixels. Also returns
/// the episode's states (for a world that draws its picture from them). A
/// `stop` that says so abandons the episode with an error.
pub fn rollout<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    env: &mut E,
    method: &str,
    (seed, keep, attribute): (u64, usize, bool),
    stop: &dyn Fn() -> bool,
) -> Result<(Rollout, Vec<E::State>)> {
    let mut agent = agent_for(&Method::parse(method)?, exp, env, models)?;
    if attribute {
        match &mut agent {
            Agent::Mpc(mpc) => mpc.attribute()?,
            _ => {
                return Err(crate::error::Error::unsupported(format!(
                    "`{method}` does not plan over sub-region scores: nothing to attribute"
                )));
            }
        }
    }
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
        let (r, states) = rollout(
            &exp,
            &models,
            &mut env,
            "mbhp-perfect",
            (5, 3, false),
            &|| false,
        )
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
        let again = rollout(
            &exp,
            &models,
            &mut env,
            "mbhp-perfect",
            (5, 3, false),
            &|| false,
        );
        assert_eq!(again.ok().map(|a| a.0), Some(r));
        assert!(rollout(&exp, &models, &mut env, "sap", (5, 3, false), &|| false).is_err());
        assert!(rollout(&exp, &models, &mut env, "nope", (5, 3, false), &|| false).is_err());
        // A stopped rollout is an error, not a short episode.
        let stopped = rollout(
            &exp,
            &models,
            &mut env,
            "mbhp-perfect",
            (5, 3, false),
            &|| true,
        );
        assert!(stopped.is_err());
    }

    /// Attribution replans each decision without one sub-region at a time
    /// and changes nothing else: with every score from region 3, only
    /// leaving region 3 out ever changes the action.
    #[test]
    fn attribution_finds_the_region_every_choice_rests_on() {
        let (exp, mut env) = setup(30);
        let models = crate::platformer::probe::tests::one_region_models(&exp, 3);
        let run = |env: &mut Platformer, attribute| {
            rollout(&exp, &models, env, "sap", (2, 2, attribute), &|| false).expect("sap runs")
        };
        let (with, _) = run(&mut env, true);
        let (without, _) = run(&mut env, false);
        let mut changed = 0;
        for (a, b) in with.steps.iter().zip(&without.steps) {
            let (da, db) = (
                a.decision.as_ref().expect("a"),
                b.decision.as_ref().expect("b"),
            );
            assert_eq!(
                da.candidates, db.candidates,
                "attribution changed a decision"
            );
            assert!(db.attribution.is_empty(), "only when asked");
            assert_eq!(da.attribution.len(), 8, "one choice per sub-region");
            assert_eq!(da.regions.len(), 8);
            let [x, y, w, h] = da.regions[0];
            assert!(
                w > 0.0 && h > 0.0 && x < a.x && y < a.y,
                "region 1 above left of the agent"
            );
            for (r, &act) in da.attribution.iter().enumerate() {
                if r != 3 {
                    assert_eq!(act, a.action, "region {r} scores nothing");
                }
            }
            changed += usize::from(da.attribution[3] != a.action);
        }
        assert_eq!(with.steps.len(), 30);
        assert!(changed > 0, "region 3 decided nothing");
        let mut no = |method| rollout(&exp, &models, &mut env, method, (2, 2, true), &|| false);
        assert!(no("mbhp").is_err() && no("explore").is_err());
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
            rollout(&exp, &models, &mut env, method, (1, 1, false), &|| false)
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
