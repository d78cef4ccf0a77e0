//! Recorded episodes and score maps for the explorer.

use super::agent::agent_for;
use super::config::{GridworldExperiment, Method};
use super::models::Models;
use crate::error::Result;
use crate::rollout::{Rollout, record};
use crate::scorer::ScoringNet;
use sap_envs::ContingentView;
use sap_envs::gridworld::{GridState, Gridworld};

/// One recorded episode of `method` in `env` from `seed`, keeping `keep`
/// candidates per decision; positions are cell centres in the picture's
/// pixels. Also returns the episode's states (the start and one per step).
pub fn rollout(
    exp: &GridworldExperiment,
    models: &Models,
    env: &mut Gridworld,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<(Rollout, Vec<GridState>)> {
    let mut agent = agent_for(Method::parse(method)?, exp, env, models)?;
    let picture = env.clone();
    let (steps, end, t) = record(env, &mut agent, (seed, keep), stop, &|s| {
        (picture.cell_centre(s.row.into(), s.col.into()), 0)
    })?;
    let r = Rollout {
        method: method.to_string(),
        level: env.layout().name(),
        seed,
        steps,
        end,
        result: t.terminal_reward,
        metric: "return".into(),
        terminated: t.terminated,
        ending: if t.terminated {
            "episode over"
        } else {
            "time limit"
        }
        .into(),
        voxels: vec![],
    };
    Ok((r, t.states))
}

/// `base` (what is collected by then) with the agent at `(row, col)`.
pub(crate) fn placed(base: &GridState, row: u16, col: u16) -> GridState {
    GridState {
        row,
        col,
        ..base.clone()
    }
}

/// One-step scores with the agent at every cell of the grid, the objects
/// collected in `base` gone (none at an episode's start): `[row][col][action]`.
pub fn score_grid(net: &ScoringNet, env: &Gridworld, base: &GridState) -> Vec<f32> {
    let n = env.config().size;
    let views: Vec<f32> = (0..n * n)
        .flat_map(|i| env.view(&placed(base, (i / n) as u16, (i % n) as u16)))
        .collect();
    net.step_scores(&views)
}

/// Per action, each sub-region's score with the agent at `(row, col)` of
/// `base`: `[action][region]` (regions in the world's window order).
pub fn cell_region_scores(
    net: &ScoringNet,
    env: &Gridworld,
    base: &GridState,
    (row, col): (u16, u16),
) -> Vec<Vec<f32>> {
    net.by_action(&env.view(&placed(base, row, col)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use sap_envs::gridworld::LayoutId;

    #[test]
    fn a_rollout_records_each_decision_and_its_imagined_paths() {
        let exp = GridworldExperiment::default();
        let mut env = exp.world(LayoutId::Test(2)).expect("valid");
        let models = Models::default();
        let (r, states) =
            rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| false).expect("oracle");
        assert_eq!((r.steps.len(), r.metric.as_str()), (20, "return"));
        assert_eq!(states.len(), 21, "the start and a state after each step");
        assert_eq!(states[20].collected, r.result);
        assert!(!r.terminated, "gridworld episodes end by the time limit");
        for (i, s) in r.steps.iter().enumerate() {
            let d = s.decision.as_ref().expect("MPC decides every step");
            assert_eq!(
                (d.samples, d.candidates.len()),
                (256, 3),
                "4^4 = 256, exhaustive"
            );
            let chosen = &d.candidates[0];
            assert_eq!(chosen.actions[0], s.action, "the chosen plan comes first");
            assert_eq!(chosen.value, d.value_max, "the oracle picks a best plan");
            assert_eq!((chosen.path.len(), chosen.done.len()), (4, 4));
            // The dynamics are the world itself: the first imagined cell is where the agent goes.
            let next = r.steps.get(i + 1).map_or(r.end, |n| [n.x, n.y]);
            assert_eq!(chosen.path[0], next);
        }
        assert!(
            r.result > 0.0,
            "the oracle collects positive rewards: {}",
            r.result
        );
        let again = rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| false);
        assert_eq!(
            again.as_ref().ok().map(|a| &a.0),
            Some(&r),
            "the same seed, the same rollout"
        );
        let (random, _) =
            rollout(&exp, &models, &mut env, "random", (7, 3), &|| false).expect("random");
        assert!(random.steps.iter().all(|s| s.decision.is_none()));
        assert!(
            rollout(&exp, &models, &mut env, "sap", (7, 3), &|| false).is_err(),
            "no net"
        );
        assert!(matches!(
            rollout(&exp, &models, &mut env, "nope", (7, 3), &|| false),
            Err(Error::Method { .. })
        ));
        assert!(
            matches!(
                rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| true),
                Err(Error::Stopped)
            ),
            "stopped"
        );
    }
}
