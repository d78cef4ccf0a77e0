//! One recorded episode of a policy, with what each MPC decision considered:
//! the explorer's rollouts in every world (states, chosen plans, candidates).
//! A world says where its agent is and what its planner imagined; the
//! recording itself is shared.

use crate::error::{Error, Result};
use crate::plan::{Dynamics, Plan};
use sap_datasets::Policy;
use sap_datasets::explore::run_episode_rewarded;
use sap_envs::Env;
use sap_envs::seed::Rng;
use serde::Serialize;

/// A candidate action sequence of one decision and where the model imagined
/// it would take the agent (picture pixels), step by step.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Candidate {
    pub actions: Vec<usize>,
    pub value: f32,
    pub path: Vec<[f32; 2]>,
    /// Predicted probability that the episode has ended, per step of `path`.
    pub done: Vec<f32>,
}

/// What one MPC decision weighed: its best candidates (the chosen plan
/// first) and a summary of all of them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Decision {
    pub candidates: Vec<Candidate>,
    pub samples: usize,
    pub value_min: f32,
    pub value_mean: f32,
    pub value_max: f32,
    /// Per sub-region of the scorer, the action the planner takes with that
    /// region's score left out (same sequences): where it differs from the
    /// chosen one, the choice rested on that region. Empty unless asked for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attribution: Vec<usize>,
    /// With `attribution`, each sub-region's rectangle `[x, y, width,
    /// height]` in the picture, in the same order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<[f32; 4]>,
}

impl Decision {
    /// Keeps `keep` of a plan's sequences, the chosen one first, then the
    /// best of the others; `imagine` gives a sequence's path and done probabilities.
    pub fn from_plan(
        plan: &Plan,
        keep: usize,
        mut imagine: impl FnMut(&[usize]) -> (Vec<[f32; 2]>, Vec<f32>),
    ) -> Self {
        let mut order: Vec<usize> = (0..plan.values.len()).collect();
        order.sort_by(|&a, &b| plan.values[b].total_cmp(&plan.values[a]));
        let chosen = plan.sequences.iter().position(|s| *s == plan.best);
        let candidates = chosen
            .into_iter()
            .chain(order.into_iter().filter(|&i| Some(i) != chosen))
            .take(keep)
            .map(|i| {
                let actions = plan.sequences[i].clone();
                let (path, done) = imagine(&actions);
                Candidate {
                    actions,
                    value: plan.values[i],
                    path,
                    done,
                }
            })
            .collect();
        let n = plan.values.len().max(1) as f32;
        Decision {
            candidates,
            samples: plan.values.len(),
            value_min: plan.values.iter().copied().fold(f32::INFINITY, f32::min),
            value_mean: plan.values.iter().sum::<f32>() / n,
            value_max: plan
                .values
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max),
            attribution: vec![],
            regions: vec![],
        }
    }
}

/// Where `dynamics` imagines `actions` take the agent from `start`: per
/// step, its position (`locate`, picture pixels) and the done probability.
pub fn imagine<S: Clone>(
    dynamics: &mut dyn Dynamics<S>,
    start: &S,
    actions: &[usize],
    locate: impl Fn(&S) -> [f32; 2],
) -> (Vec<[f32; 2]>, Vec<f32>) {
    let mut s = start.clone();
    actions
        .iter()
        .map(|&a| {
            let (next, done) = dynamics.predict(&[s.clone()], &[a]).remove(0);
            s = next;
            (locate(&s), done)
        })
        .unzip()
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RolloutStep {
    /// The agent's centre before the step, picture pixels.
    pub x: f32,
    pub y: f32,
    /// The camera's left edge, picture pixels (0 in worlds without one).
    pub camera: i32,
    pub action: usize,
    /// What the world paid for this step, in the rollout's `metric` (pixels
    /// gained, a hidden reward, metres): the running sum is the metric so far.
    pub reward: f32,
    /// For planning methods, the decision behind `action`.
    pub decision: Option<Decision>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Rollout {
    pub method: String,
    pub level: String,
    pub seed: u64,
    pub steps: Vec<RolloutStep>,
    /// The agent's final position (the last state, after the last step).
    pub end: [f32; 2],
    /// What the episode earned, in the world's metric (`metric`).
    pub result: f32,
    /// `distance` (pixels) in the platformer, `return` in the gridworld.
    pub metric: String,
    /// Whether the episode ended in the level (death or flag) rather than at the time limit.
    pub terminated: bool,
    /// How it ended, in the world's words: `time limit`, `flag` or `died`
    /// (the Mario worlds), `reached the goal` (the reacher).
    pub ending: String,
    /// In voxel worlds (the reacher), the agent's voxel in every state,
    /// the last one after the last step: for a 3D view.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub voxels: Vec<[i32; 3]>,
}

/// A policy whose decisions can be shown: after `act`, the decision it just made.
pub trait Explained<E: Env>: Policy<E> {
    fn explain(&mut self, env: &E, state: &E::State, keep: usize) -> Option<Decision>;
}

/// Where a world draws its agent: its centre and the camera, picture pixels.
pub type Locate<'a, S> = &'a dyn Fn(&S) -> ([f32; 2], i32);

/// A recorded episode: its steps, the agent's final position and the trajectory.
pub type Recorded<S> = (Vec<RolloutStep>, [f32; 2], sap_datasets::Trajectory<S>);

/// Runs `agent` for one episode of `env` from `seed` (as evaluation does),
/// keeping up to `keep` candidates per decision. `stop` is asked before
/// every step; when it says so, the episode is abandoned with an error (a
/// server's deadline).
pub fn record<E: Env>(
    env: &mut E,
    agent: &mut dyn Explained<E>,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
    locate: Locate<'_, E::State>,
) -> Result<Recorded<E::State>> {
    let mut recorder = Recorder {
        agent,
        keep,
        decisions: Vec::new(),
        stop,
        stopped: false,
    };
    let (t, rewards) = run_episode_rewarded(env, &mut recorder, seed, &|s: &E::State| s.clone())?;
    if recorder.stopped {
        return Err(Error::Stopped);
    }
    let steps = t
        .states
        .iter()
        .zip(&t.actions)
        .zip(recorder.decisions)
        .zip(rewards)
        .map(|(((s, &a), decision), reward)| {
            let ([x, y], camera) = locate(s);
            RolloutStep {
                x,
                y,
                camera,
                action: usize::from(a),
                reward,
                decision,
            }
        })
        .collect();
    let end = t.states.last().map(|s| locate(s).0).unwrap_or_default();
    Ok((steps, end, t))
}

/// Runs the agent and records each decision as it is made. Once `stop`
/// says so, it stops deciding and repeats action 0 (the episode then runs out).
struct Recorder<'a, E: Env> {
    agent: &'a mut dyn Explained<E>,
    keep: usize,
    decisions: Vec<Option<Decision>>,
    stop: &'a dyn Fn() -> bool,
    stopped: bool,
}

impl<E: Env> Policy<E> for Recorder<'_, E> {
    fn begin_episode(&mut self, env: &E, rng: &mut Rng) {
        self.agent.begin_episode(env, rng);
    }

    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        self.stopped = self.stopped || (self.stop)();
        if self.stopped {
            self.decisions.push(None);
            return 0;
        }
        let action = self.agent.act(env, state, rng);
        let decision = self.agent.explain(env, state, self.keep);
        self.decisions.push(decision);
        action
    }
}
