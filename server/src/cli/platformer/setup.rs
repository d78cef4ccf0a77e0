//! The platformer commands' shared setup: the experiment from its config layers, a level from its file.

use crate::args::World;
use crate::args::read_level;
use crate::run::read_config;
use anyhow::{Result, bail};
use sap_datasets::levels;
use sap_envs::level::Level;
use sap_models::platformer as plat;
use sap_models::platformer::config::PlatformerExperiment;
use std::path::{Path, PathBuf};

pub(crate) fn experiment(config: &[PathBuf]) -> Result<PlatformerExperiment> {
    let exp: PlatformerExperiment = read_config(config)?;
    exp.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", crate::run::config_name(config)))?;
    Ok(exp)
}

/// A layout file, with the parser's `FILE:LINE:COL` problems as the error.
pub fn load_level(path: &Path) -> Result<Level> {
    read_level(path, None).map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))
}

/// The one `--level` of a command, or the shipped training level.
pub(super) fn training_level(levels_given: &[PathBuf]) -> Result<Level> {
    match levels_given {
        [] => levels::shipped(levels::TRAIN)
            .ok_or_else(|| anyhow::anyhow!("the shipped training level does not parse")),
        [one] => load_level(one),
        _ => bail!(
            "give one --level to collect on (got {})",
            levels_given.len()
        ),
    }
}

/// The name reports and checkpoints give a Mario backend.
pub(crate) fn env_name(world: World) -> &'static str {
    if world == World::Nes {
        plat::NES_ENV
    } else {
        plat::ENV
    }
}
