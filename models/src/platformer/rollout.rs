//! One recorded episode of a platformer policy, with what each MPC decision
//! considered: the explorer's rollouts (states, chosen plans, candidates).

use super::PlatformerExperiment;
use super::experiment::{Method, Models, agent_for};
use super::policy::Agent;
use sap_datasets::Policy;
use sap_datasets::explore::run_episode;
use sap_envs::platformer::{Platformer, PlatformerState, SUB, TILE};
use sap_envs::seed::Rng;
use serde::Serialize;

/// A candidate action sequence of one decision and where the model imagined
/// it would take the agent (level pixels), step by step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    pub actions: Vec<usize>,
    pub value: f32,
    pub path: Vec<[f32; 2]>,
    /// Predicted probability that the episode has ended, per step of `path`.
    pub done: Vec<f32>,
}

/// What one MPC decision weighed: its best candidates (the chosen plan
/// first) and a summary of all of them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Decision {
    pub candidates: Vec<Candidate>,
    pub samples: usize,
    pub value_min: f32,
    pub value_mean: f32,
    pub value_max: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutStep {
    /// The agent's centre before the step, level pixels.
    pub x: f32,
    pub y: f32,
    /// The camera's left edge, level pixels.
    pub camera: i32,
    pub action: usize,
    /// For planning methods, the decision behind `action`.
    pub decision: Option<Decision>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rollout {
    pub method: String,
    pub level: String,
    pub seed: u64,
    pub steps: Vec<RolloutStep>,
    /// The agent's final position (the last state, after the last step).
    pub end: [f32; 2],
    /// How far right the agent got, in pixels: the world's distance.
    pub distance: f32,
    /// Whether the episode ended in the level (death or flag) rather than at the time limit.
    pub terminated: bool,
}

fn centre(state: &PlatformerState) -> [f32; 2] {
    let b = &state.world.body;
    [(b.x / SUB + TILE / 2) as f32, (b.y / SUB + TILE / 2) as f32]
}

/// Runs `method` for one episode of `env` from `seed` (as evaluation does),
/// keeping up to `keep` candidates per decision (the best first). `stop` is
/// asked before every step; when it says so, the episode is abandoned with an
/// error (a server's deadline).
pub fn rollout(
    exp: &PlatformerExperiment,
    models: &Models,
    env: &mut Platformer,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<Rollout, String> {
    let agent = agent_for(&Method::parse(method)?, exp, env, models)?;
    let mut recorder = Recorder {
        agent,
        keep,
        decisions: Vec::new(),
        stop,
        stopped: false,
    };
    let t = run_episode(env, &mut recorder, seed).map_err(|e| e.to_string())?;
    if recorder.stopped {
        return Err("the rollout was stopped before its end".into());
    }
    let steps = t
        .states
        .iter()
        .zip(&t.actions)
        .zip(recorder.decisions)
        .map(|((s, &a), decision)| {
            let [x, y] = centre(s);
            RolloutStep {
                x,
                y,
                camera: s.world.camera,
                action: usize::from(a),
                decision,
            }
        })
        .collect();
    Ok(Rollout {
        method: method.to_string(),
        level: env.layout().level.name.clone(),
        seed,
        steps,
        end: t.states.last().map(centre).unwrap_or_default(),
        distance: t.terminal_reward,
        terminated: t.terminated,
    })
}

/// Runs the agent and records each decision as it is made. Once `stop`
/// says so, it stops deciding and repeats NOOP (the episode then runs out).
struct Recorder<'a> {
    agent: Agent,
    keep: usize,
    decisions: Vec<Option<Decision>>,
    stop: &'a dyn Fn() -> bool,
    stopped: bool,
}

impl Policy<Platformer> for Recorder<'_> {
    fn begin_episode(&mut self, env: &Platformer, rng: &mut Rng) {
        self.agent.begin_episode(env, rng);
    }

    fn act(&mut self, env: &Platformer, state: &PlatformerState, rng: &mut Rng) -> usize {
        self.stopped = self.stopped || (self.stop)();
        if self.stopped {
            self.decisions.push(None);
            return 0;
        }
        let action = self.agent.act(env, state, rng);
        let decision = match &mut self.agent {
            Agent::Mpc(mpc) => mpc.last.clone().map(|(_, plan)| {
                let mut order: Vec<usize> = (0..plan.values.len()).collect();
                order.sort_by(|&a, &b| plan.values[b].total_cmp(&plan.values[a]));
                // The chosen plan first, then the best of the others.
                let chosen = plan.sequences.iter().position(|s| *s == plan.best);
                let picks = chosen
                    .into_iter()
                    .chain(order.into_iter().filter(|&i| Some(i) != chosen))
                    .take(self.keep);
                let candidates = picks
                    .map(|i| {
                        let actions = plan.sequences[i].clone();
                        let (path, done) = mpc
                            .imagine(state, &actions)
                            .into_iter()
                            .map(|([x, y], d)| {
                                let (lx, ly) = env.level_point(state.world.camera, x, y);
                                ([lx, ly], d)
                            })
                            .unzip();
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
                }
            }),
            _ => None,
        };
        self.decisions.push(decision);
        action
    }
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
            r.distance > 0.0 && r.end[0] > r.steps[0].x,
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
