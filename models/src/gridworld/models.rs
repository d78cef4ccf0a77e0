//! The trained scorers a models folder holds.

use super::ENV;
use super::config::GridworldExperiment;
use crate::checkpoint::{NOSPATIAL_FILE, SAP_FILE, ScorerCheckpoint};
use crate::error::CheckpointError;
use crate::error::Result;
use crate::scorer::ScoringNet;
use crate::weights::WeightSource;
use sap_envs::gridworld::GridworldConfig;

/// The trained scorers an evaluation can use.
#[derive(Debug, Clone, Default)]
pub struct Models {
    pub sap: Option<ScoringNet>,
    pub sap_nospatial: Option<ScoringNet>,
}

impl Models {
    /// Loads the scorers in `source` that fit `exp`'s world. With
    /// `same_training`, they must also have been trained with `exp`'s scorer
    /// and training configs (how shipped weights are matched to a run's config).
    pub fn load(
        source: &WeightSource,
        exp: &GridworldExperiment,
        same_training: bool,
    ) -> Result<Self> {
        let mut models = Models::default();
        for file in [SAP_FILE, NOSPATIAL_FILE] {
            let Some(ckpt) = ScorerCheckpoint::read(source, file)? else {
                continue;
            };
            let refuse = |detail: String| CheckpointError::Invalid {
                path: format!("{}/{file}", source.label()).into(),
                detail,
            };
            let env_config: GridworldConfig = serde_json::from_value(ckpt.env_config.clone())
                .map_err(|e| refuse(format!("env_config: {e}")))?;
            if ckpt.env != ENV || env_config != exp.env {
                Err(refuse(
                    "trained for another world configuration than this run's [env]".into(),
                ))?;
            }
            if same_training
                && (ckpt.train != exp.scorer || ckpt.scorer.hidden != exp.scorer_net.hidden)
            {
                Err(refuse(
                    "trained with another [scorer] or [scorer_net] config than this run's".into(),
                ))?;
            }
            let net = ckpt.net();
            if ckpt.scorer.spatial {
                models.sap = Some(net)
            } else {
                models.sap_nospatial = Some(net)
            }
        }
        Ok(models)
    }
}
