//! Exploration data on configuration A.

use super::config::ReacherExperiment;
use super::{ENV, TRAIN_LEVEL};
use crate::error::{Error, Result};
use sap_datasets::{BiasedRandomWalk, Dataset, DatasetHeader, collect_dataset};
use sap_envs::reacher::{Reacher, ReacherState};

/// Collects the exploration data on configuration A, `explore_steps` per trajectory.
pub fn collect_data(
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<ReacherState>> {
    exp.validate()?;
    let config = exp.explore_world_config();
    let mut env = Reacher::paper(&config, TRAIN_LEVEL)?;
    let mut policy = BiasedRandomWalk::new(exp.explore.clone());
    let header = DatasetHeader {
        env: ENV.into(),
        level: TRAIN_LEVEL.into(),
        env_config: serde_json::to_value(&config).map_err(Error::internal)?,
        policy: serde_json::to_value(&exp.explore).map_err(Error::internal)?,
        seed,
    };
    Ok(collect_dataset(
        &mut env,
        &mut policy,
        exp.explore.trajectories,
        header,
        progress,
    )?)
}
