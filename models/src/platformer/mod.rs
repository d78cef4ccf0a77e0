//! SAP on the Mario-like world (our engine) and the real game (the NES),
//! trained and evaluated by the same code. Every world folder has the same
//! files for the same roles (docs/architecture.md):
//!
//! - [`config`]: the experiment's sections and their defaults, and the
//!   method names parsed into [`config::Method`].
//! - [`collect`]: exploration data on either backend, and the worlds the
//!   pipeline builds (the real game's stage, a dataset's world).
//! - [`models`]: the networks of a models folder keyed by [`models::Net`].
//! - [`train`]: every network of a dataset trained, a job per network.
//! - [`agent`]: the policy a method names, from the networks it needs.
//! - [`eval`]: every method on every level, whole or in shards.
//! - [`rollout`]: recorded episodes for the explorer.
//!
//! Then this world's own: [`net`] (the appendix's scoring and dynamics CNNs:
//! burn modules and the plain weights checkpoints store), [`net_train`] (the
//! same layers as im2col modules for training), [`net_grad`] (the scoring
//! CNN's hand-written training step), [`net_infer`] (both networks without a
//! tensor library, for planning), [`fit`] (the fits those train), [`data`]
//! (labels, views, crops), [`planner`] (MPC over a frozen frame), [`policy`]
//! (the planning and cloning agents), [`rudder`] and [`darla`] (those
//! baselines' networks), [`ppo`] and [`rl`] (PPO with RND, the RL-curiosity
//! baseline and its epsilon-greedy exploration policy), [`probe`] (the score
//! probes) and [`visual`] (what the explorer draws).

pub mod agent;
pub mod collect;
pub mod config;
pub mod darla;
pub mod data;
pub mod eval;
pub mod fit;
pub mod models;
pub mod net;
pub mod net_grad;
pub mod net_infer;
#[cfg(test)]
mod net_paths;
pub mod net_train;
pub mod planner;
pub mod policy;
pub mod ppo;
pub mod probe;
pub mod rl;
pub mod rollout;
pub mod rudder;
pub mod train;
pub mod visual;

pub const ENV: &str = crate::World::Platformer.name();
/// The real game's name (`sap_envs::nes`), trained and evaluated by the same code.
pub const NES_ENV: &str = crate::World::Nes.name();
