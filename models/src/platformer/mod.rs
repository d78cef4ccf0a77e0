//! SAP on the Mario-like world (our engine) and the real game (the NES),
//! trained and evaluated by the same code:
//!
//! - [`config`]: the experiment's sections and their defaults, and the
//!   method names parsed.
//! - [`collect`]: exploration data on either backend.
//! - [`net`]: the appendix's scoring and dynamics CNNs (burn modules and the
//!   plain weights checkpoints store); [`net_train`] the same layers as
//!   im2col modules for training, [`net_grad`] the scoring CNN's hand-written
//!   training step, [`net_infer`] both networks without a tensor library for
//!   planning.
//! - [`data`]: the networks' training data (labels, views, crops);
//!   [`train`]: their trainers.
//! - [`planner`]: MPC over a frozen frame; [`policy`]: the planning and
//!   cloning agents; [`rudder`] and [`darla`]: those two baselines' networks;
//!   [`ppo`]: PPO with RND for any world, [`rl`]: on Mario (the RL-curiosity
//!   baseline and its epsilon-greedy exploration policy).
//! - [`experiment`]: training and evaluation end to end, with checkpoints;
//!   [`rollout`] and [`visual`]: what the explorer shows.

pub mod collect;
pub mod config;
pub mod darla;
pub mod data;
pub mod experiment;
pub mod net;
pub mod net_grad;
pub mod net_infer;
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
pub mod world;

pub const ENV: &str = "platformer";
/// The real game's name (`sap_envs::nes`), trained and evaluated by the same code.
pub const NES_ENV: &str = "nes";
