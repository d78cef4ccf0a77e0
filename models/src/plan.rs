//! One MPC planner for every world, generic over a [`Scorer`] and a [`Dynamics`].
//!
//! The planner knows nothing about networks or worlds: it samples action
//! sequences (all of them when `actions^horizon <= samples`, otherwise
//! `samples` random ones), unrolls each through the dynamics from the
//! current state, sums the discounted step scores, masking the steps after a
//! predicted end of episode (and, if configured, credits surviving the
//! horizon), and returns the first action of the best sequence.
//! A learned model, the world itself ([`EnvDynamics`]) or a baseline's scores
//! plug in through the two traits.

use crate::error::Result;
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed::Rng;
use sap_envs::{Env, EnvError};
use serde::{Deserialize, Serialize};

/// Scores of taking `actions[i]` in `states[i]`, written to `out[i]`.
pub trait Scorer<S> {
    fn score(&mut self, states: &[S], actions: &[usize], out: &mut [f32]);
}

/// Predicts the next state of each `(state, action)` pair and the probability
/// that the episode ended with that step.
pub trait Dynamics<S> {
    fn predict(&mut self, states: &[S], actions: &[usize]) -> Vec<(S, f32)>;
}

impl<S, D: Dynamics<S> + ?Sized> Dynamics<S> for Box<D> {
    fn predict(&mut self, states: &[S], actions: &[usize]) -> Vec<(S, f32)> {
        (**self).predict(states, actions)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Look-ahead in steps (gridworld appendix: 4; Mario: 10; reacher: 8).
    pub horizon: usize,
    /// Number of random action sequences (Mario appendix: 128); when every
    /// sequence fits in this budget, all of them are scored instead.
    pub samples: usize,
    /// Discount of later steps' scores (Mario appendix: 0.95).
    pub discount: f32,
    /// Score credited, discounted like a step after the horizon, to a sequence
    /// for the probability that it is still alive after its last step: the
    /// future the horizon does not see. The paper's MPC has none (0), so a plan
    /// that ends the episode loses only the scores it masks, and dying gains
    /// when those are negative.
    pub survival_value: f32,
    /// Probability that a sampled sequence repeats its previous action instead
    /// of drawing a new one (random shooting only). 0 draws every step
    /// uniformly, the paper's sampler; higher values hold actions for longer
    /// (mean hold `1 / (1 - repeat)` steps), which a tall jump needs.
    pub repeat: f32,
    /// How `discount` spreads over the horizon: `"step"`, step `t` weighs
    /// `discount^t` (the paper's text); `"horizon"`, the weights run from 1 to
    /// `discount` over the whole horizon, `discount^(t / (horizon - 1))` (the
    /// authors' code, `np.geomspace(1, gamma, plan_step)`).
    pub discount_over: DiscountOver,
}

/// See [`PlannerConfig::discount_over`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DiscountOver {
    #[default]
    Step,
    Horizon,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            horizon: 4,
            samples: 256,
            discount: 1.0,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: DiscountOver::Step,
        }
    }
}

pub const MAX_HORIZON: usize = 64;
pub const MAX_SAMPLES: usize = 65_536;

impl PlannerConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return Err(Invalid(format!(
                "horizon = {} is outside 1..={MAX_HORIZON}",
                self.horizon
            )));
        }
        if !(1..=MAX_SAMPLES).contains(&self.samples) {
            return Err(Invalid(format!(
                "samples = {} is outside 1..={MAX_SAMPLES}",
                self.samples
            )));
        }
        if !(self.discount.is_finite() && (0.0..=1.0).contains(&self.discount)) {
            return Err(Invalid(format!(
                "discount = {} is outside [0, 1]",
                self.discount
            )));
        }
        if !self.survival_value.is_finite() {
            return Err(Invalid(format!(
                "survival_value = {} is not finite",
                self.survival_value
            )));
        }
        if !(0.0..1.0).contains(&self.repeat) {
            return Err(Invalid(format!(
                "repeat = {} is outside [0, 1)",
                self.repeat
            )));
        }
        Ok(())
    }

    /// The weight of step `t`'s score, and after the last step that of the
    /// survival credit (`t = horizon`).
    pub fn weight(&self, t: usize) -> f32 {
        let exponent = match self.discount_over {
            DiscountOver::Step => t as f32,
            DiscountOver::Horizon => t as f32 / (self.horizon.max(2) - 1) as f32,
        };
        self.discount.powf(exponent)
    }

    /// `actions^horizon` when it fits the sample budget: then planning is exhaustive.
    pub fn exhaustive_count(&self, actions: usize) -> Option<usize> {
        let mut n = 1usize;
        for _ in 0..self.horizon {
            n = n.checked_mul(actions).filter(|&n| n <= self.samples)?;
        }
        Some(n)
    }
}

/// One planning decision, with what the explorer shows about it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// The action to execute: the first of `best`.
    pub action: usize,
    pub best: Vec<usize>,
    pub best_value: f32,
    /// Every candidate sequence and its value.
    pub sequences: Vec<Vec<usize>>,
    pub values: Vec<f32>,
}

/// Plans from `start`. Ties between equally good sequences are broken by `rng`.
pub fn plan<S: Clone>(
    config: &PlannerConfig,
    actions: usize,
    scorer: &mut dyn Scorer<S>,
    dynamics: &mut dyn Dynamics<S>,
    start: &S,
    rng: &mut Rng,
) -> Plan {
    let h = config.horizon;
    let sequences: Vec<Vec<usize>> = match config.exhaustive_count(actions) {
        Some(n) => (0..n)
            .map(|mut code| {
                let mut seq = vec![0; h];
                for slot in seq.iter_mut().rev() {
                    *slot = code % actions;
                    code /= actions;
                }
                seq
            })
            .collect(),
        None => (0..config.samples)
            .map(|_| {
                let mut seq: Vec<usize> = Vec::with_capacity(h);
                for _ in 0..h {
                    let a = match seq.last() {
                        Some(&last)
                            if config.repeat > 0.0 && rng.random::<f32>() < config.repeat =>
                        {
                            last
                        }
                        _ => rng.random_range(0..actions),
                    };
                    seq.push(a);
                }
                seq
            })
            .collect(),
    };
    let n = sequences.len();
    let mut states = vec![start.clone(); n];
    let mut alive = vec![1.0f32; n];
    let mut values = vec![0.0f32; n];
    let mut step_scores = vec![0.0f32; n];
    let mut step_actions = vec![0usize; n];
    for t in 0..h {
        let weight = config.weight(t);
        for (a, seq) in step_actions.iter_mut().zip(&sequences) {
            *a = seq[t];
        }
        scorer.score(&states, &step_actions, &mut step_scores);
        for i in 0..n {
            values[i] += weight * alive[i] * step_scores[i];
        }
        // The last step's end is only needed to credit survival.
        if t + 1 < h || config.survival_value != 0.0 {
            for (i, (next, done)) in dynamics
                .predict(&states, &step_actions)
                .into_iter()
                .enumerate()
            {
                states[i] = next;
                alive[i] *= 1.0 - done.clamp(0.0, 1.0);
            }
        }
    }
    if config.survival_value != 0.0 {
        let weight = config.weight(h);
        for (v, a) in values.iter_mut().zip(&alive) {
            *v += weight * a * config.survival_value;
        }
    }
    let best_value = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let ties: Vec<usize> = (0..n).filter(|&i| values[i] == best_value).collect();
    let pick = if ties.len() > 1 {
        ties[rng.random_range(0..ties.len())]
    } else {
        ties.first().copied().unwrap_or(0)
    };
    Plan {
        action: sequences[pick][0],
        best: sequences[pick].clone(),
        best_value,
        sequences,
        values,
    }
}

/// The world itself as the dynamics ("perfect dynamics"): only `envs` advances a world.
#[derive(Debug, Clone)]
pub struct EnvDynamics<E> {
    /// One copy of the world per thread that steps a batch.
    worlds: Vec<E>,
}

impl<E: Env> EnvDynamics<E> {
    pub fn new(env: E) -> Self {
        Self { worlds: vec![env] }
    }

    /// Steps each batch on all of `worlds` at once, each claiming the next
    /// pair: for worlds whose step costs far more than starting a thread
    /// (the NES emulator's ~1 ms). Each pair's result depends on it alone,
    /// so the answer is the same on any number of copies.
    pub fn on(worlds: Vec<E>) -> Self {
        assert!(!worlds.is_empty(), "at least one world");
        Self { worlds }
    }

    /// The world's true reward for each pair (the oracle's scores).
    fn rewards(&mut self, states: &[E::State], actions: &[usize], out: &mut [f32]) {
        let env = &mut self.worlds[0];
        for ((s, &a), o) in states.iter().zip(actions).zip(out.iter_mut()) {
            let done = env.status(s);
            *o = if done.0 || done.1 {
                0.0
            } else {
                env.set_state(s)
                    .and_then(|_| env.advance(a))
                    .map(|x| x.reward)
                    .unwrap_or(0.0)
            };
        }
    }
}

/// The pairs to step: the first of each set of equal `(state, action)`
/// pairs, and for every pair the place of its set's first in that list.
/// Sampled sequences share their first actions (a batch starts from one
/// state) and paths can meet; a pair's result depends on it alone, so
/// stepping each set once changes no answer, only the work (a quarter fewer
/// emulator steps at 128 sequences of 5 actions).
fn distinct_pairs<S: PartialEq>(states: &[S], actions: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut unique: Vec<usize> = Vec::with_capacity(states.len());
    let first = (0..states.len())
        .map(|i| {
            let same = unique
                .iter()
                .position(|&j| actions[j] == actions[i] && states[j] == states[i]);
            same.unwrap_or_else(|| {
                unique.push(i);
                unique.len() - 1
            })
        })
        .collect();
    (unique, first)
}

/// Steps a copy of the world from `state`; a finished state stays put, and
/// a state the world refuses cannot continue: it is treated as ended.
fn step_world<E: Env>(env: &mut E, state: &E::State, action: usize) -> (E::State, f32) {
    let (terminated, truncated) = env.status(state);
    if terminated || truncated {
        return (state.clone(), 1.0);
    }
    let next = env.set_state(state).and_then(|()| {
        let out = env.advance(action)?;
        let next = env.state().cloned().ok_or(EnvError::NotReset)?;
        Ok((next, if out.done() { 1.0 } else { 0.0 }))
    });
    next.unwrap_or_else(|_: EnvError| (state.clone(), 1.0))
}

impl<E: Env + Send> Dynamics<E::State> for EnvDynamics<E> {
    fn predict(&mut self, states: &[E::State], actions: &[usize]) -> Vec<(E::State, f32)> {
        if self.worlds.len() == 1 || states.len() < 2 {
            let env = &mut self.worlds[0];
            return states
                .iter()
                .zip(actions)
                .map(|(s, &a)| step_world(env, s, a))
                .collect();
        }
        let (unique, first) = distinct_pairs(states, actions);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let mut done: Vec<(usize, (E::State, f32))> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .worlds
                .iter_mut()
                .map(|env| {
                    let (next, unique) = (&next, &unique);
                    scope.spawn(move || {
                        let mut mine = vec![];
                        loop {
                            let u = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            let Some(&i) = unique.get(u) else {
                                return mine;
                            };
                            mine.push((u, step_world(env, &states[i], actions[i])));
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        done.sort_by_key(|(u, _)| *u);
        let results: Vec<(E::State, f32)> = done.into_iter().map(|(_, r)| r).collect();
        first.into_iter().map(|u| results[u].clone()).collect()
    }
}

/// The world's own hidden reward as a scorer: the oracle that sees the reward.
#[derive(Debug, Clone)]
pub struct TrueReward<E>(pub EnvDynamics<E>);

impl<E: Env> TrueReward<E> {
    pub fn new(env: E) -> Self {
        Self(EnvDynamics::new(env))
    }
}

impl<E: Env> Scorer<E::State> for TrueReward<E> {
    fn score(&mut self, states: &[E::State], actions: &[usize], out: &mut [f32]) {
        self.0.rewards(states, actions, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::seed;

    /// The world stepped on two threads predicts what one copy does, in order,
    /// with repeated pairs among the batch.
    #[test]
    fn engine_dynamics_on_two_threads_predict_what_one_does() {
        use crate::gridworld::config::GridworldExperiment;
        use sap_envs::gridworld::LayoutId;
        let exp = GridworldExperiment::default();
        let world = || exp.world(LayoutId::Train).expect("the training layout");
        let mut env = world();
        env.reset(3);
        let mut rng = seed::rng(1);
        let mut states = vec![];
        let mut actions = vec![];
        for _ in 0..300 {
            let a = rng.random_range(0..4);
            states.push(env.state().cloned().expect("a state"));
            actions.push(a);
            if env
                .step(a)
                .map(|s| s.terminated || s.truncated)
                .unwrap_or(true)
            {
                env.reset(rng.random());
            }
        }
        // A third of the pairs again, in reverse order: repeats the threads step once.
        for i in (0..300).rev().step_by(3) {
            states.push(states[i].clone());
            actions.push(actions[i]);
        }
        let one = EnvDynamics::new(world()).predict(&states, &actions);
        let two = EnvDynamics::on(vec![world(), world()]).predict(&states, &actions);
        assert_eq!(one.len(), 400);
        assert!(one == two, "two threads changed a prediction");
        assert!(one.iter().any(|(_, d)| *d == 1.0) && one.iter().any(|(_, d)| *d == 0.0));
    }

    /// Equal pairs are stepped once; a pair of an equal state with another
    /// action, or another state with an equal action, is its own.
    #[test]
    fn equal_pairs_are_stepped_once() {
        let states = [5, 7, 5, 5, 7, 9];
        let actions = [0, 1, 0, 1, 1, 0];
        let (unique, first) = distinct_pairs(&states, &actions);
        assert_eq!(unique, vec![0, 1, 3, 5]);
        assert_eq!(first, vec![0, 1, 0, 2, 1, 3]);
        for (i, &u) in first.iter().enumerate() {
            let j = unique[u];
            assert!(states[j] == states[i] && actions[j] == actions[i]);
        }
    }

    /// A point on a line: action 0 moves -1, 1 stays, 2 moves +1.
    struct Line;
    impl Dynamics<i32> for Line {
        fn predict(&mut self, states: &[i32], actions: &[usize]) -> Vec<(i32, f32)> {
            states
                .iter()
                .zip(actions)
                .map(|(&s, &a)| (s + a as i32 - 1, 0.0))
                .collect()
        }
    }

    /// Linear reward `w * position` of the state an action leads to.
    struct Linear(f32);
    impl Scorer<i32> for Linear {
        fn score(&mut self, states: &[i32], actions: &[usize], out: &mut [f32]) {
            for ((&s, &a), o) in states.iter().zip(actions).zip(out.iter_mut()) {
                *o = self.0 * (s + a as i32 - 1) as f32;
            }
        }
    }

    #[test]
    fn exhaustive_planning_finds_the_analytic_optimum() {
        let cfg = PlannerConfig {
            horizon: 3,
            samples: 27,
            discount: 1.0,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        let mut rng = seed::rng(0);
        let p = plan(&cfg, 3, &mut Linear(1.0), &mut Line, &0, &mut rng);
        assert_eq!(p.sequences.len(), 27);
        assert_eq!(p.best, vec![2, 2, 2]);
        // Positions 1, 2, 3: value 6.
        assert_eq!(p.best_value, 6.0);
        let p = plan(&cfg, 3, &mut Linear(-2.0), &mut Line, &5, &mut rng);
        assert_eq!(p.best, vec![0, 0, 0]);
        assert_eq!(p.best_value, -2.0 * (4.0 + 3.0 + 2.0));
    }

    #[test]
    fn discount_weights_later_steps() {
        let cfg = PlannerConfig {
            horizon: 2,
            samples: 9,
            discount: 0.5,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        let p = plan(&cfg, 3, &mut Linear(1.0), &mut Line, &0, &mut seed::rng(0));
        assert_eq!(p.best_value, 1.0 + 0.5 * 2.0);
    }

    #[test]
    fn random_shooting_with_enough_samples_finds_the_optimum() {
        // 3^8 = 6561 sequences > 4000 samples: random shooting.
        let cfg = PlannerConfig {
            horizon: 8,
            samples: 4000,
            discount: 1.0,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        assert_eq!(cfg.exhaustive_count(3), None);
        let p = plan(&cfg, 3, &mut Linear(1.0), &mut Line, &0, &mut seed::rng(1));
        assert_eq!(p.sequences.len(), 4000);
        // It returns the best of what it sampled, which is near the optimum 36 ...
        let best = p.values.iter().copied().fold(f32::MIN, f32::max);
        assert_eq!(p.best_value, best);
        assert!(best >= 30.0, "best sampled value {best}");
        // ... and it starts with the optimal action.
        assert_eq!(p.action, 2);
    }

    /// The same score for every pair.
    struct Constant(f32);
    impl Scorer<i32> for Constant {
        fn score(&mut self, _: &[i32], _: &[usize], out: &mut [f32]) {
            out.fill(self.0);
        }
    }

    /// Ends the episode when the point reaches 2.
    struct Wall;
    impl Dynamics<i32> for Wall {
        fn predict(&mut self, states: &[i32], actions: &[usize]) -> Vec<(i32, f32)> {
            states
                .iter()
                .zip(actions)
                .map(|(&s, &a)| {
                    let next = s + a as i32 - 1;
                    (next, if next >= 2 { 1.0 } else { 0.0 })
                })
                .collect()
        }
    }

    #[test]
    fn scores_after_a_predicted_end_are_masked() {
        // Reward 1 per step only while alive; running into the wall at 2 ends it.
        let cfg = PlannerConfig {
            horizon: 4,
            samples: 81,
            discount: 1.0,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        let p = plan(
            &cfg,
            3,
            &mut Constant(1.0),
            &mut Wall,
            &0,
            &mut seed::rng(0),
        );
        let value = |seq: &[usize]| {
            p.values[p
                .sequences
                .iter()
                .position(|s| s == seq)
                .expect("enumerated")]
        };
        assert_eq!(value(&[2, 2, 2, 2]), 2.0);
        assert_eq!(value(&[1, 1, 1, 1]), 4.0);
        assert_eq!(p.best_value, 4.0);
    }

    #[test]
    fn a_survival_value_keeps_negative_scores_from_making_death_pay() {
        // Every step costs 1; the wall at 2 ends the episode. Without a value
        // for surviving, the quickest death is the best plan.
        let mut cfg = PlannerConfig {
            horizon: 3,
            samples: 27,
            discount: 0.5,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        let run = |cfg: &PlannerConfig| {
            plan(
                cfg,
                3,
                &mut Constant(-1.0),
                &mut Wall,
                &1,
                &mut seed::rng(0),
            )
        };
        let p = run(&cfg);
        assert_eq!(p.best[0], 2, "dies at once: {:?}", p.best);
        assert_eq!(p.best_value, -1.0);
        // Surviving the three steps is worth 10 at the discount of a fourth
        // step (0.125): -1.75 + 1.25 beats dying at once (-1).
        cfg.survival_value = 10.0;
        let p = run(&cfg);
        assert_eq!(p.best_value, -1.75 + 1.25);
        let mut x = 1;
        for &a in &p.best {
            x += a as i32 - 1;
            assert!(x < 2, "reaches the wall: {:?}", p.best);
        }
        // A plan that dies on its last step is not credited.
        let last = p
            .sequences
            .iter()
            .position(|s| s == &[1, 1, 2])
            .expect("enumerated");
        assert_eq!(p.values[last], -1.75);
    }

    #[test]
    fn repeat_holds_sampled_actions_for_longer() {
        let cfg = |repeat| PlannerConfig {
            horizon: 10,
            samples: 2000,
            discount: 1.0,
            survival_value: 0.0,
            repeat,
            discount_over: Default::default(),
        };
        let changes = |repeat| {
            let p = plan(
                &cfg(repeat),
                5,
                &mut Constant(0.0),
                &mut Line,
                &0,
                &mut seed::rng(3),
            );
            let n: usize = p
                .sequences
                .iter()
                .map(|s| s.windows(2).filter(|w| w[0] != w[1]).count())
                .sum();
            n as f64 / (2000.0 * 9.0)
        };
        // A new uniform draw changes the action 4 times in 5; repeating with
        // probability 0.8 leaves 0.2 * 0.8 = 0.16.
        assert!((changes(0.0) - 0.8).abs() < 0.02, "{}", changes(0.0));
        assert!((changes(0.8) - 0.16).abs() < 0.02, "{}", changes(0.8));
    }

    #[test]
    fn ties_are_broken_by_the_seed() {
        let cfg = PlannerConfig {
            horizon: 1,
            samples: 3,
            discount: 1.0,
            survival_value: 0.0,
            repeat: 0.0,
            discount_over: Default::default(),
        };
        let first = |s| {
            plan(
                &cfg,
                3,
                &mut Constant(0.0),
                &mut Line,
                &0,
                &mut seed::rng(s),
            )
            .action
        };
        let firsts: std::collections::BTreeSet<usize> = (0..40).map(first).collect();
        assert_eq!(firsts.len(), 3);
        assert_eq!(first(5), first(5));
    }

    /// `"step"` weighs step `t` by `discount^t`; `"horizon"` spreads the
    /// discount over the horizon, from 1 at the first step to `discount` at
    /// the last (`np.geomspace(1, 0.95, 10)`).
    #[test]
    fn discount_over_the_horizon_runs_from_one_to_the_discount() {
        let cfg = |discount_over| PlannerConfig {
            horizon: 10,
            discount: 0.95,
            discount_over,
            ..PlannerConfig::default()
        };
        let step = cfg(DiscountOver::Step);
        let horizon = cfg(DiscountOver::Horizon);
        assert_eq!(step.weight(0), 1.0);
        assert!((step.weight(9) - 0.95f32.powi(9)).abs() < 1e-6);
        assert_eq!(horizon.weight(0), 1.0);
        assert!((horizon.weight(9) - 0.95).abs() < 1e-6);
        // geomspace: a constant ratio 0.95^(1/9) between neighbours.
        let ratio = 0.95f32.powf(1.0 / 9.0);
        for t in 1..10 {
            assert!((horizon.weight(t) / horizon.weight(t - 1) - ratio).abs() < 1e-6);
        }
        // And it reaches the plan: with scores 1 per step and no ends, the
        // best value is the sum of the weights.
        let p = plan(
            &horizon,
            2,
            &mut Constant(1.0),
            &mut Line,
            &0,
            &mut seed::rng(0),
        );
        let sum: f32 = (0..10).map(|t| horizon.weight(t)).sum();
        assert!(
            (p.best_value - sum).abs() < 1e-4,
            "{} vs {sum}",
            p.best_value
        );
    }

    #[test]
    fn config_bounds_are_checked() {
        let ok = PlannerConfig::default();
        let bad = [
            PlannerConfig {
                horizon: 0,
                ..ok.clone()
            },
            PlannerConfig {
                discount: 1.5,
                ..ok.clone()
            },
            PlannerConfig {
                survival_value: f32::NAN,
                ..ok.clone()
            },
            PlannerConfig {
                repeat: 1.0,
                discount_over: Default::default(),
                ..ok.clone()
            },
        ];
        for c in bad {
            assert!(c.validate().is_err(), "{c:?}");
        }
        assert!(ok.validate().is_ok());
        assert_eq!(PlannerConfig::default().exhaustive_count(4), Some(256));
    }
}
