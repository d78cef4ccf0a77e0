//! Policies that act in a world, and collection of exploration trajectories.
//!
//! The exploration policy is a *biased random walk*: each trajectory draws its
//! own preferred action distribution and a habit of repeating its last action,
//! so trajectories range from aimless jitter to long purposeful-looking runs,
//! and their terminal rewards vary widely, which SAP needs to attribute reward.

use crate::store::{Dataset, DatasetHeader, Trajectory};
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed::{self, Rng};
use sap_envs::{Env, EnvError};
use serde::{Deserialize, Serialize};

/// Something that picks actions in a world.
pub trait Policy<E: Env> {
    /// Called after each reset, before the first action of an episode.
    fn begin_episode(&mut self, _env: &E, _rng: &mut Rng) {}

    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize;

    /// Called before trajectory `i` of a collection, so a policy whose
    /// behaviour follows a schedule over trajectories collects the same data
    /// however the trajectories are shared among threads.
    fn set_episode(&mut self, _i: usize) {}
}

/// Uniformly random actions (the evaluation's `random` baseline).
#[derive(Debug, Clone, Default)]
pub struct UniformRandom;

impl<E: Env> Policy<E> for UniformRandom {
    fn act(&mut self, env: &E, _state: &E::State, rng: &mut Rng) -> usize {
        rng.random_range(0..env.spec().action_count())
    }
}

/// Knobs of the exploration data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExploreConfig {
    /// Number of trajectories to collect.
    pub trajectories: usize,
    /// Weight of the trajectory's own preferred-action distribution against
    /// the uniform one, in [0, 1]: 0 is a plain random walk.
    pub bias: f32,
    /// Probability of repeating the previous action, in [0, 1).
    pub repeat: f32,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        Self {
            trajectories: 2000,
            bias: 0.6,
            repeat: 0.3,
        }
    }
}

/// Upper bound on trajectories per collection (keeps files and memory bounded).
pub const MAX_TRAJECTORIES: usize = 1_000_000;

impl ExploreConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=MAX_TRAJECTORIES).contains(&self.trajectories) {
            return Err(Invalid(format!(
                "trajectories = {} is outside 1..={MAX_TRAJECTORIES}",
                self.trajectories
            )));
        }
        if !(0.0..=1.0).contains(&self.bias) {
            return Err(Invalid(format!("bias = {} is outside [0, 1]", self.bias)));
        }
        if !(0.0..1.0).contains(&self.repeat) {
            return Err(Invalid(format!(
                "repeat = {} is outside [0, 1)",
                self.repeat
            )));
        }
        Ok(())
    }
}

/// The biased random walk described in the module docs.
#[derive(Debug, Clone)]
pub struct BiasedRandomWalk {
    config: ExploreConfig,
    /// This episode's action distribution (cumulative).
    cumulative: Vec<f32>,
    last: Option<usize>,
}

impl BiasedRandomWalk {
    pub fn new(config: ExploreConfig) -> Self {
        Self {
            config,
            cumulative: vec![],
            last: None,
        }
    }
}

impl<E: Env> Policy<E> for BiasedRandomWalk {
    fn begin_episode(&mut self, env: &E, rng: &mut Rng) {
        let n = env.spec().action_count();
        // A random point on the simplex (normalised exponentials = Dirichlet(1)).
        let raw: Vec<f32> = (0..n).map(|_| -(1.0 - rng.random::<f32>()).ln()).collect();
        let total: f32 = raw.iter().sum::<f32>().max(f32::MIN_POSITIVE);
        let b = self.config.bias;
        let mut acc = 0.0;
        self.cumulative = raw
            .iter()
            .map(|w| {
                acc += b * w / total + (1.0 - b) / n as f32;
                acc
            })
            .collect();
        self.last = None;
    }

    fn act(&mut self, env: &E, _state: &E::State, rng: &mut Rng) -> usize {
        let n = env.spec().action_count();
        if let Some(last) = self.last
            && rng.random::<f32>() < self.config.repeat
        {
            return last;
        }
        let u = rng.random::<f32>() * self.cumulative.last().copied().unwrap_or(1.0);
        let a = self.cumulative.iter().position(|&c| u < c).unwrap_or(n - 1);
        self.last = Some(a);
        a
    }
}

/// Runs one episode of `policy` from `env.reset(seed)`, recording states and
/// actions. Returns the trajectory; its terminal reward is the sum of the
/// world's per-step rewards (how each world defines its terminal reward).
pub fn run_episode<E: Env, P: Policy<E> + ?Sized>(
    env: &mut E,
    policy: &mut P,
    seed: u64,
) -> Result<Trajectory<E::State>, EnvError> {
    run_episode_kept(env, policy, seed, &|s: &E::State| s.clone())
}

/// [`run_episode`] keeping `keep(state)` of each state: a world whose states
/// are large stores a compact record instead.
pub fn run_episode_kept<E: Env, P: Policy<E> + ?Sized, T>(
    env: &mut E,
    policy: &mut P,
    seed: u64,
    keep: &dyn Fn(&E::State) -> T,
) -> Result<Trajectory<T>, EnvError> {
    run_episode_rewarded(env, policy, seed, keep).map(|(t, _)| t)
}

/// [`run_episode_kept`] with each step's reward too (their sum is the
/// trajectory's terminal reward): what a recorded rollout plots step by step.
pub fn run_episode_rewarded<E: Env, P: Policy<E> + ?Sized, T>(
    env: &mut E,
    policy: &mut P,
    seed: u64,
    keep: &dyn Fn(&E::State) -> T,
) -> Result<(Trajectory<T>, Vec<f32>), EnvError> {
    let mut rng = seed::rng(seed::derive(seed, "policy"));
    env.reset(seed);
    policy.begin_episode(env, &mut rng);
    let mut states = vec![keep(env.state().ok_or(EnvError::NotReset)?)];
    let mut actions = Vec::new();
    let mut rewards = Vec::new();
    let mut total = 0.0;
    loop {
        let state = env.state().ok_or(EnvError::NotReset)?;
        let action = policy.act(env, state, &mut rng);
        let out = env.advance(action)?;
        total += out.reward;
        rewards.push(out.reward);
        actions.push(u16::try_from(action).map_err(|_| EnvError::InvalidAction {
            action,
            count: u16::MAX.into(),
        })?);
        states.push(keep(env.state().ok_or(EnvError::NotReset)?));
        if out.done() {
            let t = Trajectory {
                states,
                actions,
                terminal_reward: total,
                terminated: out.terminated,
            };
            return Ok((t, rewards));
        }
    }
}

/// Collects `n` trajectories, episode `i` seeded by `seed::nth(seed, i)`.
/// `progress` is told after each trajectory (for a progress bar).
pub fn collect<E: Env, P: Policy<E>>(
    env: &mut E,
    policy: &mut P,
    n: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Vec<Trajectory<E::State>>, EnvError> {
    (0..n)
        .map(|i| {
            policy.set_episode(i);
            let t = run_episode(env, policy, seed::nth(seed, i as u64));
            progress(i + 1);
            t
        })
        .collect()
}

/// Why a parallel collection failed.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Env(#[from] EnvError),
    /// `make` could not build a world or its policy.
    #[error("cannot build a world to collect in: {0}")]
    Setup(String),
    /// A worker thread ended without its trajectories (it panicked).
    #[error("a collection worker stopped early")]
    WorkerLost,
}

/// [`collect`] on `threads` copies of a world and its policy (`make` builds
/// each pair), keeping `keep(state)` of each state: the same trajectories in
/// the same order as one copy would collect, for worlds slow to step.
pub fn collect_parallel<E: Env, P: Policy<E>, T: Send>(
    make: &(dyn Fn() -> Result<(E, P), CollectError> + Sync),
    n: usize,
    seed: u64,
    threads: usize,
    keep: &(dyn Fn(&E::State) -> T + Sync),
    progress: &mut dyn FnMut(usize),
) -> Result<Vec<Trajectory<T>>, CollectError> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel();
    let mut done: Vec<Option<Trajectory<T>>> = (0..n).map(|_| None).collect();
    std::thread::scope(|scope| -> Result<(), CollectError> {
        for _ in 0..threads.clamp(1, n.max(1)) {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || {
                let (mut env, mut policy) = match make() {
                    Ok(pair) => pair,
                    Err(e) => return tx.send(Err(e)).unwrap_or(()),
                };
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if i >= n {
                        break;
                    }
                    policy.set_episode(i);
                    let t =
                        run_episode_kept(&mut env, &mut policy, seed::nth(seed, i as u64), keep)
                            .map_err(CollectError::from);
                    let failed = t.is_err();
                    if tx.send(t.map(|t| (i, t))).is_err() || failed {
                        // Stop the others early too.
                        next.store(n, std::sync::atomic::Ordering::SeqCst);
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut count = 0;
        for r in rx {
            let (i, t) = r?;
            done[i] = Some(t);
            count += 1;
            progress(count);
        }
        Ok(())
    })?;
    done.into_iter()
        .map(|t| t.ok_or(CollectError::WorkerLost))
        .collect()
}

/// Collects `n` trajectories, seeded from `header.seed` (under the tag
/// `explore`), into a dataset described by `header`.
pub fn collect_dataset<E: Env, P: Policy<E>>(
    env: &mut E,
    policy: &mut P,
    n: usize,
    header: DatasetHeader,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<E::State>, EnvError> {
    let seed = seed::derive(header.seed, "explore");
    let trajectories = collect(env, policy, n, seed, progress)?;
    Ok(Dataset {
        header,
        trajectories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::gridworld::{GridState, Gridworld, GridworldConfig, LayoutId};

    fn world() -> Gridworld {
        Gridworld::new(&GridworldConfig::default(), LayoutId::Train).expect("valid")
    }

    #[test]
    fn collection_is_seeded_and_varied() {
        let mut env = world();
        let mut p = BiasedRandomWalk::new(ExploreConfig::default());
        let a = collect(&mut env, &mut p, 50, 7, &mut |_| {}).expect("collects");
        let b = collect(&mut env, &mut p, 50, 7, &mut |_| {}).expect("collects");
        assert_eq!(a, b);
        let c = collect(&mut env, &mut p, 50, 8, &mut |_| {}).expect("collects");
        assert_ne!(a, c);
        // Terminal rewards spread out: exploration data of very different quality.
        let r: Vec<f32> = a.iter().map(|t| t.terminal_reward).collect();
        let (lo, hi) = r
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        assert!(hi - lo > 3.0, "rewards span only {lo}..{hi}");
        for t in &a {
            assert_eq!(t.states.len(), t.actions.len() + 1);
            assert_eq!(t.actions.len(), 20);
            assert!((t.states[20].collected - t.terminal_reward).abs() < 1e-5);
        }
    }

    #[test]
    fn parallel_collection_gives_the_sequential_trajectories() {
        let mut p = BiasedRandomWalk::new(ExploreConfig::default());
        let one = collect(&mut world(), &mut p, 9, 4, &mut |_| {}).expect("collects");
        let make = || Ok((world(), BiasedRandomWalk::new(ExploreConfig::default())));
        let mut told = vec![];
        let kept = collect_parallel(&make, 9, 4, 3, &|s: &GridState| s.collected, &mut |n| {
            told.push(n)
        })
        .expect("collects");
        assert_eq!(told, (1..=9).collect::<Vec<_>>());
        for (a, b) in one.iter().zip(&kept) {
            assert_eq!(a.actions, b.actions);
            let kept_states: Vec<f32> = a.states.iter().map(|s| s.collected).collect();
            assert_eq!(kept_states, b.states);
        }
        let broken =
            || Err::<(Gridworld, BiasedRandomWalk), _>(CollectError::Setup("no world".into()));
        let e = collect_parallel(&broken, 3, 4, 2, &|s: &GridState| s.collected, &mut |_| {});
        assert!(matches!(e.expect_err("fails"), CollectError::Setup(m) if m == "no world"));
    }

    #[test]
    fn bias_makes_trajectories_prefer_an_action() {
        let mut env = world();
        let mut p = BiasedRandomWalk::new(ExploreConfig {
            bias: 1.0,
            repeat: 0.0,
            ..Default::default()
        });
        let ts = collect(&mut env, &mut p, 200, 1, &mut |_| {}).expect("collects");
        // The most frequent action of a trajectory, on average, is well above 1/4.
        let mean_top: f32 = ts
            .iter()
            .map(|t| {
                let mut c = [0usize; 4];
                t.actions.iter().for_each(|&a| c[a as usize] += 1);
                *c.iter().max().unwrap_or(&0) as f32 / t.actions.len() as f32
            })
            .sum::<f32>()
            / ts.len() as f32;
        assert!(mean_top > 0.45, "mean top-action share {mean_top}");
    }

    #[test]
    fn config_validation_names_the_field() {
        let bad = ExploreConfig {
            repeat: 1.0,
            ..Default::default()
        };
        assert!(bad.validate().expect_err("repeat 1").0.contains("repeat"));
        assert!(ExploreConfig::default().validate().is_ok());
    }
}
