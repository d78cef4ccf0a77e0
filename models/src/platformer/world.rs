//! The platformer's worlds as the pipeline builds them: the real game's
//! stage under `[env]`'s wrappers, and the world a dataset was collected in,
//! rebuilt from its header.

use super::config::PlatformerExperiment;
use crate::error::{Error, Result};
use sap_datasets::Dataset;
use sap_envs::level::{self, Format};
use sap_envs::nes::{NesConfig, NesMario, Rom, Stage};
use sap_envs::platformer::{Platformer, PlatformerConfig, PlatformerState};

/// The real game's world for `stage` under the `[env]` section's agent-step
/// wrappers (frames per step, sticky actions, time limit); the rest of
/// `[env]` is our engine's physics and does not apply to the NES.
pub fn nes_world(exp: &PlatformerExperiment, rom: &Rom, stage: Stage) -> Result<NesMario> {
    let config = NesConfig {
        frames_per_step: exp.env.frames_per_step,
        sticky: exp.env.sticky,
        max_steps: exp.env.max_steps,
    };
    Ok(NesMario::new(rom, stage, config)?)
}

/// Rebuilds the world a dataset was collected in, from its header.
pub fn dataset_world(data: &Dataset<PlatformerState>) -> Result<Platformer> {
    let c = &data.header.env_config;
    let config: PlatformerConfig = serde_json::from_value(c["env"].clone())
        .map_err(|e| Error::data(format!("dataset header: env config: {e}")))?;
    let text = c["layout"]
        .as_str()
        .ok_or_else(|| Error::data("dataset header: no level layout"))?;
    let level = level::parse(text, &data.header.level, Some(Format::Canonical))
        .map_err(|p| Error::data(format!("dataset header: level layout: {}", p[0])))?;
    Ok(Platformer::new(level, config)?)
}
