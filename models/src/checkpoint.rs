//! Checkpoints: a scorer's weights, the configs that built and trained it and
//! its label scale, in one JSON file that loads without the trainer's configs.
//! The networks are small (a few thousand weights), and JSON keeps them
//! diffable and readable by other tools; `f32` values print in their shortest
//! round-tripping form, so a load gives back the exact weights.

use crate::mlp::{LayerParams, validate_params};
use crate::scorer::{ScoreLayout, ScorerConfig, ScoringNet};
use crate::train::{TrainConfig, TrainReport};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use std::path::{Path, PathBuf};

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

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a scorer checkpoint: {detail}")]
    Parse { path: PathBuf, detail: String },
    #[error("{path}: {detail}")]
    Invalid { path: PathBuf, detail: String },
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
    ) -> Result<Self, String> {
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

    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let text = serde_json::to_string(self).map_err(|e| CheckpointError::Invalid {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text + "\n").map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let text = std::fs::read_to_string(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates checkpoint text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, CheckpointError> {
        let p = || path.to_path_buf();
        let c: Self = serde_json::from_str(text).map_err(|e| CheckpointError::Parse {
            path: p(),
            detail: e.to_string(),
        })?;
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
        validate_params(&c.layers, c.layout.row_dim(), c.layout.outputs())
            .map_err(|detail| CheckpointError::Invalid { path: p(), detail })?;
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
    fn check(&self) -> Result<(), String>;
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
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let text = serde_json::to_string(self).map_err(|e| e.to_string())?;
        std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn load(env: &str, path: &Path, net: &str) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text, env, net).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses and validates a checkpoint of network kind `net`.
    pub fn parse(text: &str, env: &str, net: &str) -> Result<Self, String> {
        let c: Self = serde_json::from_str(text).map_err(|e| format!("not a checkpoint: {e}"))?;
        if c.format != NET_FORMAT || c.version != NET_FORMAT_VERSION {
            return Err(format!(
                "format `{} v{}`, expected `{NET_FORMAT} v{NET_FORMAT_VERSION}`",
                c.format, c.version
            ));
        }
        if c.net != net || c.env != env {
            return Err(format!(
                "a `{}` network for `{}`, expected `{net}` for `{env}`",
                c.net, c.env
            ));
        }
        c.params.check().map_err(|e| format!("bad weights: {e}"))?;
        Ok(c)
    }
}
