//! A reusable check that a world honours the [`Env`] contract, run by every
//! world's tests (after Gymnasium's `env_checker`).
//!
//! It checks: misuse is an error, not a panic (step before reset, invalid
//! action, step after the end); observations have the declared shape; the same
//! seed gives the same trajectory (observations, rewards, flags, states); a
//! state restored with `set_state` continues exactly as the original; renders
//! have a stable size.

use crate::seed;
use crate::{Env, EnvError};
use rand::Rng as _;

/// Longest episode the check follows before giving up on reaching the end.
pub const MAX_CHECK_STEPS: usize = 100_000;

#[derive(Debug, thiserror::Error)]
#[error("conformance: {0}")]
pub struct ConformanceError(pub String);

fn fail<T>(msg: impl Into<String>) -> Result<T, ConformanceError> {
    Err(ConformanceError(msg.into()))
}

/// One recorded episode: everything that must repeat under the same seed.
#[derive(Debug, PartialEq)]
struct Record<S> {
    observations: Vec<Vec<f32>>,
    rewards: Vec<f32>,
    flags: Vec<(bool, bool)>,
    states: Vec<S>,
}

fn run_episode<E: Env>(env: &mut E, seed: u64) -> Result<Record<E::State>, ConformanceError> {
    let spec = env.spec().clone();
    let n_actions = spec.action_count();
    if n_actions == 0 {
        return fail("the world declares no actions");
    }
    let (obs, _info) = env.reset(seed);
    if obs.shape != spec.observation_shape
        || obs.data.len() != spec.observation_shape.iter().product::<usize>()
    {
        return fail(format!(
            "reset observation has shape {:?}, declared {:?}",
            obs.shape, spec.observation_shape
        ));
    }
    let mut rng = seed::rng(seed::derive(seed, "conformance/actions"));
    let mut rec = Record {
        observations: vec![obs.data],
        rewards: vec![],
        flags: vec![],
        states: vec![],
    };
    rec.states.push(
        env.state()
            .cloned()
            .ok_or_else(|| ConformanceError("no state after reset".into()))?,
    );
    for _ in 0..MAX_CHECK_STEPS {
        let step = env
            .step(rng.random_range(0..n_actions))
            .map_err(|e| ConformanceError(format!("step failed: {e}")))?;
        if step.observation.shape != spec.observation_shape {
            return fail(format!(
                "step observation has shape {:?}, declared {:?}",
                step.observation.shape, spec.observation_shape
            ));
        }
        let state = env
            .state()
            .cloned()
            .ok_or_else(|| ConformanceError("no state after step".into()))?;
        if env.status(&state) != (step.terminated, step.truncated) {
            return fail("status(state) disagrees with the step's terminated/truncated flags");
        }
        rec.observations.push(step.observation.data);
        rec.rewards.push(step.reward);
        rec.flags.push((step.terminated, step.truncated));
        rec.states.push(state);
        if step.terminated || step.truncated {
            return Ok(rec);
        }
    }
    fail(format!(
        "episode did not end within {MAX_CHECK_STEPS} random steps"
    ))
}

/// Runs the check on fresh worlds from `make`, one episode per seed.
pub fn check<E: Env>(make: impl Fn() -> E, seeds: &[u64]) -> Result<(), ConformanceError> {
    let mut env = make();
    let n_actions = env.spec().action_count();
    if env.step(0) != Err(EnvError::NotReset) {
        return fail("step before reset must be Err(NotReset)");
    }
    if env.render().is_some() {
        return fail("render before reset must be None");
    }
    let mut size = None;
    for &seed in seeds {
        let first = run_episode(&mut env, seed)?;
        // After the end, stepping is an error and changes nothing.
        let end = env.state().cloned();
        if env.step(0) != Err(EnvError::EpisodeOver) {
            return fail("step after the end must be Err(EpisodeOver)");
        }
        if env.state().cloned() != end {
            return fail("a refused step changed the state");
        }
        // Same seed, fresh world: same trajectory.
        let mut other = make();
        if run_episode(&mut other, seed)? != first {
            return fail(format!("seed {seed} gave two different trajectories"));
        }
        // Restoring a mid-episode state continues exactly as the original did.
        let mid = first.states.len() / 2;
        let mut rng = seed::rng(seed::derive(seed, "conformance/actions"));
        let actions: Vec<usize> = (0..first.rewards.len())
            .map(|_| rng.random_range(0..n_actions))
            .collect();
        env.reset(seed);
        env.set_state(&first.states[mid])
            .map_err(|e| ConformanceError(format!("set_state refused its own state: {e}")))?;
        for (t, &a) in actions.iter().enumerate().skip(mid) {
            let out = env
                .advance(a)
                .map_err(|e| ConformanceError(format!("advance after set_state: {e}")))?;
            if out.reward != first.rewards[t] || env.state() != Some(&first.states[t + 1]) {
                return fail(format!("restored state diverged at step {t}"));
            }
        }
        if env.observe(&first.states[mid]).data != first.observations[mid] {
            return fail("observe(state) differs from the observation the episode returned");
        }
        // Invalid actions are errors.
        env.reset(seed);
        if !matches!(env.step(n_actions), Err(EnvError::InvalidAction { .. })) {
            return fail("an out-of-range action must be Err(InvalidAction)");
        }
        let img = env
            .render()
            .ok_or_else(|| ConformanceError("render after reset returned None".into()))?;
        if img.width() == 0
            || img.height() == 0
            || *size.get_or_insert(img.dimensions()) != img.dimensions()
        {
            return fail("renders must be non-empty and of one size");
        }
    }
    Ok(())
}
