//! SAP's scorer and its no-spatial ablation trained on exploration data.

use super::ENV;
use crate::aggregate::{TrainConfig, TrainReport};
use crate::checkpoint::ScorerCheckpoint;
use crate::error::Result;
use crate::scorer::{ScorerConfig, ScoringNet};
use crate::scorer::{ViewDataset, train_scorer};
use sap_datasets::Dataset;
use sap_envs::gridworld::{GridState, Gridworld};
use sap_envs::seed;

/// Trains one scorer (`spatial` chooses SAP or the ablation) on a dataset
/// collected in `env` (see [`dataset_world`]).
pub fn train_method(
    data: &Dataset<GridState>,
    env: &Gridworld,
    scorer: &ScorerConfig,
    train: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<ScorerCheckpoint> {
    let views = ViewDataset::from_trajectories(env, &data.trajectories);
    let method = if scorer.spatial {
        "sap"
    } else {
        "sap-nospatial"
    };
    let (net, report): (ScoringNet, TrainReport) =
        train_scorer(&views, scorer, train, seed::derive(seed, method), progress)?;
    ScorerCheckpoint::new(
        method,
        ENV,
        data.header.env_config.clone(),
        &net,
        train,
        seed,
        report,
    )
}
