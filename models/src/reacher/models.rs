//! The trained networks a models folder holds, in their planning form.

use super::ENV;
use super::config::{Method, Planner, ReacherExperiment};
use super::dynamics::FrozenVoxelDynamics;
use super::rudder::FrozenRudder;
use crate::checkpoint::{Checked, NetCheckpoint, SAP_FILE, ScorerCheckpoint};
use crate::error::{CheckpointError, Error, Result};
use crate::scorer::ScoringNet;
use crate::weights::WeightSource;
use sap_envs::reacher::ReacherConfig;
use serde::Serialize;
use std::sync::Arc;

/// Network `net` from `source` in its planning form, if present.
fn frozen<P, F>(
    source: &WeightSource,
    net: &str,
    freeze: impl FnOnce(&P) -> Result<F>,
) -> Result<Option<Arc<F>>>
where
    P: Serialize + serde::de::DeserializeOwned + Checked,
{
    let Some(ckpt) = NetCheckpoint::<P>::read(source, ENV, net)? else {
        return Ok(None);
    };
    Ok(Some(Arc::new(freeze(&ckpt.params)?)))
}

/// The trained networks a reacher evaluation can use.
#[derive(Debug, Clone, Default)]
pub struct Models {
    pub sap: Option<ScoringNet>,
    pub dynamics: Option<Arc<FrozenVoxelDynamics>>,
    pub rudder: Option<Arc<FrozenRudder>>,
}

/// A network the reacher trains; its file in a models folder is
/// `NAME.safetensors` with NAME its [`Net::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Net {
    Sap,
    Dynamics,
    /// RUDDER's LSTM.
    Rudder,
}

impl Net {
    pub const ALL: [Net; 3] = [Net::Sap, Net::Dynamics, Net::Rudder];

    pub fn name(self) -> &'static str {
        match self {
            Net::Sap => SAP_FILE,
            Net::Dynamics => "dynamics",
            Net::Rudder => "rudder",
        }
    }
}

impl std::str::FromStr for Net {
    type Err = Error;
    fn from_str(name: &str) -> Result<Net> {
        Error::pick_network(&Net::ALL, Net::name, name)
    }
}

impl Models {
    /// The networks in `source` that it holds (any may be absent); SAP's
    /// scorer must have been trained in `exp`'s world.
    pub fn load(source: &WeightSource, exp: &ReacherExperiment) -> Result<Self> {
        let mut nets = Models::default();
        if let Some(ckpt) = ScorerCheckpoint::read(source, SAP_FILE)? {
            let refuse = |detail: String| CheckpointError::Invalid {
                path: format!("{}/{SAP_FILE}", source.label()).into(),
                detail,
            };
            let config: ReacherConfig = serde_json::from_value(ckpt.env_config.clone())
                .map_err(|e| refuse(format!("env_config: {e}")))?;
            if ckpt.env != ENV || config != exp.env {
                Err(refuse(
                    "trained for another world than this run's [env]".into(),
                ))?;
            }
            nets.sap = Some(ckpt.net());
        }
        nets.dynamics = frozen(source, Net::Dynamics.name(), FrozenVoxelDynamics::new)?;
        nets.rudder = frozen(source, Net::Rudder.name(), FrozenRudder::new)?;
        Ok(nets)
    }

    /// Whether `method` can run with these networks (`Err` names what is missing).
    pub fn check(&self, method: Method) -> Result<()> {
        let Method::Plan { by, perfect } = method else {
            return Ok(());
        };
        if by == Planner::Sap && self.sap.is_none() {
            return Err(Error::MissingNetwork("sap".into()));
        }
        if by == Planner::Rudder && self.rudder.is_none() {
            return Err(Error::MissingNetwork("rudder".into()));
        }
        if !perfect && self.dynamics.is_none() {
            return Err(Error::MissingNetwork("dynamics".into()));
        }
        Ok(())
    }
}
