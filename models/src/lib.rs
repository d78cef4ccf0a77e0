//! SAP's learning and planning: the scoring networks and their trainer, the
//! MPC planner, baselines, evaluation reports and checkpoints.

pub mod checkpoint;
pub mod cnn;
pub mod eval;
pub mod fast;
pub mod frozen;
pub mod gemm;
pub mod gridworld;
pub mod helper;
pub mod mlp;
pub mod plan;
pub mod platformer;
pub mod reacher;
pub mod rollout;
pub mod score_grad;
pub mod scorer;
pub mod train;
pub mod weights;
