//! Exploration data on the training layout, and the world a dataset was
//! collected in rebuilt from its header.

use super::ENV;
use super::config::GridworldExperiment;
use crate::error::{Error, Result};
use sap_datasets::{BiasedRandomWalk, Dataset, DatasetHeader, collect_dataset};
use sap_envs::Env;
use sap_envs::gridworld::{GridState, Gridworld, GridworldConfig, LayoutId, MOVES};

/// Collects the exploration data on the training layout.
pub fn collect_data(
    exp: &GridworldExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<GridState>> {
    exp.validate()?;
    let mut env = exp.world(LayoutId::Train)?;
    let mut policy = BiasedRandomWalk::new(exp.explore.clone());
    let header = DatasetHeader {
        env: ENV.into(),
        level: LayoutId::Train.name(),
        env_config: serde_json::to_value(&exp.env).map_err(Error::internal)?,
        policy: serde_json::to_value(&exp.explore).map_err(Error::internal)?,
        seed,
    };
    let n = exp.explore.trajectories;
    Ok(collect_dataset(&mut env, &mut policy, n, header, progress)?)
}

/// Rebuilds the world a dataset was collected in, from its header.
pub fn dataset_world(data: &Dataset<GridState>) -> Result<Gridworld> {
    let cfg: GridworldConfig = serde_json::from_value(data.header.env_config.clone())
        .map_err(|e| Error::data(format!("dataset header: env_config: {e}")))?;
    let layout = LayoutId::parse(&data.header.level)?;
    let env = Gridworld::new(&cfg, layout)?;
    let mut probe = env.clone();
    for (i, t) in data.trajectories.iter().enumerate() {
        if let Some(bad) = t.states.iter().find(|s| probe.set_state(s).is_err()) {
            return Err(Error::data(format!(
                "trajectory {i}: state {bad:?} does not fit the dataset's world"
            )));
        }
        if t.actions.iter().any(|&a| usize::from(a) >= MOVES.len()) {
            return Err(Error::data(format!("trajectory {i}: action out of range")));
        }
    }
    Ok(env)
}
