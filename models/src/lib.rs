//! SAP's learning and planning: the scoring networks and their trainer, the
//! MPC planner, baselines, evaluation reports and checkpoints.
//!
//! Imports flow one way, from generic leaves to SAP to the worlds:
//!
//! - Leaves, used by every world: [`layer`] (layer parameters as plain
//!   arrays and their seeded initialisation), [`mlp`], [`im2col`] (a
//!   convolution as a gather and one matrix product), [`rows`] (the
//!   deduplicated input rows networks run on), [`parallel`] (the helper
//!   thread that shares a batch), [`supervised`] (the Adam loop of the
//!   dynamics models, behaviour cloning and RUDDER), [`rudder`] (RUDDER's
//!   LSTM and its MPC for any world's step features), [`error`] (the one
//!   [`Error`](error::Error) of this crate's API).
//! - SAP: [`aggregate`] (the aggregation fit: per-step scores summed over a
//!   trajectory, fitted to its terminal reward), [`scorer`] (the MLP scorer
//!   and its no-spatial ablation), [`plan`] (random-shooting MPC over any
//!   [`plan::Scorer`] and [`plan::Dynamics`]), [`eval`] (episodes, summaries,
//!   reports), [`shard`] (an evaluation split into shards and merged again),
//!   [`rollout`] (recorded episodes with each decision's
//!   candidates, for the explorer), [`checkpoint`] and [`weights`] (files).
//! - Worlds: [`gridworld`], [`platformer`] (our Mario engine and the real
//!   game: the appendix's CNNs for training and inference, the frozen-frame
//!   planner, labels and views, baselines: RUDDER's CNN, DARLA) and
//!   [`reacher`] (the voxel dynamics, RUDDER's features, the explanations
//!   the explorer draws). Each world's
//!   experiment type holds every default of its run, and each parses its
//!   method names into its own `Method` once.

pub mod aggregate;
pub mod checkpoint;
pub mod error;
pub mod eval;
pub mod gridworld;
pub mod im2col;
pub mod layer;
pub mod mlp;
pub mod parallel;
pub mod plan;
pub mod platformer;
pub mod reacher;
pub mod rollout;
pub mod rows;
pub mod rudder;
pub mod scorer;
pub mod shard;
pub mod supervised;
pub mod weights;
