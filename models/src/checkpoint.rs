//! Checkpoints: a network's weights, the configs that built and trained it
//! and what training measured, in one file that loads without the trainer's
//! configs (safetensors, see [`crate::weights`]; older JSON files still load).

use crate::aggregate::{TrainConfig, TrainReport};
use crate::error::{CheckpointError, Error, Result};
use crate::layer::LayerParams;
use crate::mlp::validate_params;
use crate::scorer::{ScoreLayout, ScorerConfig, ScoringNet};
use crate::weights::{self, WeightSource};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use std::path::{Path, PathBuf};

/// Checkpoint names (`NAME.safetensors`, or an older `NAME.json`) of SAP's
/// scorer and its no-spatial ablation in a models folder.
pub const SAP_FILE: &str = "sap";
pub const NOSPATIAL_FILE: &str = "sap-nospatial";

pub const FORMAT: &str = "sap-scorer";
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScorerCheckpoint {
    pub format: String,
    pub version: u32,
    /// Report name of the method (`sap`, `sap-nospatial`).
    pub method: String,
    /// World name and configuration the scorer was trained for.
    pub env: String,
    pub env_config: serde_json::Value,
    pub scorer: ScorerConfig,
    pub layout: ScoreLayout,
    pub label_scale: f32,
    pub train: TrainConfig,
    pub seed: u64,
    pub report: TrainReport,
    pub layers: Vec<LayerParams>,
}

impl ScorerCheckpoint {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        method: &str,
        env: &str,
        env_config: serde_json::Value,
        net: &ScoringNet,
        train: &TrainConfig,
        seed: u64,
        report: TrainReport,
    ) -> Result<Self> {
        Ok(Self {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            method: method.into(),
            env: env.into(),
            env_config,
            scorer: net.config.clone(),
            layout: net.layout,
            label_scale: net.label_scale,
            train: train.clone(),
            seed,
            report,
            layers: net.params()?,
        })
    }

    pub fn net(&self) -> ScoringNet {
        ScoringNet::from_params(
            self.scorer.clone(),
            self.layout,
            self.label_scale,
            &self.layers,
        )
    }

    /// Writes `dir/stem.safetensors`.
    pub fn save(&self, dir: &Path, stem: &str) -> Result<PathBuf, CheckpointError> {
        weights::write(self, dir, stem).map_err(|e| CheckpointError::Invalid {
            path: dir.join(stem),
            detail: e.to_string(),
        })
    }

    /// Checkpoint `stem` from `source` (safetensors, or the older JSON), validated.
    pub fn read(source: &WeightSource, stem: &str) -> Result<Option<Self>, CheckpointError> {
        let found = source
            .checkpoint(stem)
            .map_err(|e| CheckpointError::Parse {
                path: PathBuf::from(source.label()),
                detail: e.to_string(),
            })?;
        let Some((label, value)) = found else {
            return Ok(None);
        };
        let path = PathBuf::from(label);
        let c: Self = serde_json::from_value(value).map_err(|e| CheckpointError::Parse {
            path: path.clone(),
            detail: e.to_string(),
        })?;
        c.validate(&path).map(Some)
    }

    /// Parses and validates checkpoint text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, CheckpointError> {
        let c: Self = serde_json::from_str(text).map_err(|e| CheckpointError::Parse {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        c.validate(path)
    }

    fn validate(self, path: &Path) -> Result<Self, CheckpointError> {
        let c = self;
        let p = || path.to_path_buf();
        if c.format != FORMAT || c.version != FORMAT_VERSION {
            return Err(CheckpointError::Invalid {
                path: p(),
                detail: format!(
                    "format `{}` version {}, this build reads `{FORMAT}` version {FORMAT_VERSION}",
                    c.format, c.version
                ),
            });
        }
        if c.layout.spatial != c.scorer.spatial
            || !(c.label_scale.is_finite() && c.label_scale > 0.0)
        {
            return Err(CheckpointError::Invalid {
                path: p(),
                detail: "inconsistent layout or label scale".into(),
            });
        }
        validate_params(&c.layers, c.layout.row_dim(), c.layout.outputs()).map_err(|e| {
            CheckpointError::Invalid {
                path: p(),
                detail: e.to_string(),
            }
        })?;
        Ok(c)
    }
}

/// The format name of a [`NetCheckpoint`] file.
pub const NET_FORMAT: &str = "sap-net";
pub const NET_FORMAT_VERSION: u32 = 1;

/// One trained network: its weights, what trained it and what training measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetCheckpoint<P> {
    pub format: String,
    pub version: u32,
    /// Which network of its world (`sap`, `dynamics`, `bc`, ...).
    pub net: String,
    pub env: String,
    /// The level the data came from.
    pub level: String,
    pub seed: u64,
    pub train: serde_json::Value,
    pub report: serde_json::Value,
    pub params: P,
}

/// Weights that can check themselves after loading.
pub trait Checked {
    fn check(&self) -> Result<()>;
}

impl<P> NetCheckpoint<P> {
    /// A checkpoint in the current format; `train` and `report` are kept as
    /// JSON (what trained the network and what training measured).
    pub fn new(
        net: &str,
        env: &str,
        level: &str,
        seed: u64,
        train: impl Serialize,
        report: impl Serialize,
        params: P,
    ) -> Self {
        Self {
            format: NET_FORMAT.into(),
            version: NET_FORMAT_VERSION,
            net: net.into(),
            env: env.into(),
            level: level.into(),
            seed,
            train: serde_json::to_value(train).unwrap_or_default(),
            report: serde_json::to_value(report).unwrap_or_default(),
            params,
        }
    }
}

impl<P: Serialize + DeserializeOwned + Checked> NetCheckpoint<P> {
    /// Writes `dir/NET.safetensors` (`NET` is the network's kind).
    pub fn save(&self, dir: &Path) -> Result<PathBuf> {
        Ok(weights::write(self, dir, &self.net)?)
    }

    /// Network `net` of world `env` from `source` (safetensors, or the older
    /// JSON), validated; `None` if the source has none.
    pub fn read(source: &WeightSource, env: &str, net: &str) -> Result<Option<Self>> {
        let Some((label, value)) = source.checkpoint(net)? else {
            return Ok(None);
        };
        let invalid = |detail: String| CheckpointError::Invalid {
            path: label.clone().into(),
            detail,
        };
        let c: Self =
            serde_json::from_value(value).map_err(|e| invalid(format!("not a checkpoint: {e}")))?;
        Ok(Some(
            c.checked(env, net).map_err(|e| invalid(e.to_string()))?,
        ))
    }

    /// Parses and validates a checkpoint of network kind `net`.
    pub fn parse(text: &str, env: &str, net: &str) -> Result<Self> {
        let c: Self = serde_json::from_str(text)
            .map_err(|e| Error::data(format!("not a checkpoint: {e}")))?;
        c.checked(env, net)
    }

    /// `self` if it is a valid checkpoint of network `net` for world `env`.
    fn checked(self, env: &str, net: &str) -> Result<Self> {
        let c = self;
        if c.format != NET_FORMAT || c.version != NET_FORMAT_VERSION {
            return Err(Error::data(format!(
                "format `{} v{}`, expected `{NET_FORMAT} v{NET_FORMAT_VERSION}`",
                c.format, c.version
            )));
        }
        if c.net != net || c.env != env {
            return Err(Error::data(format!(
                "a `{}` network for `{}`, expected `{net}` for `{env}`",
                c.net, c.env
            )));
        }
        c.params
            .check()
            .map_err(|e| Error::data(format!("bad weights: {e}")))?;
        Ok(c)
    }
}
