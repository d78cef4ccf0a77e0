//! `sap eval` on the Mario worlds: methods over levels and episodes, whole or in shards.

use super::super::report;
use super::setup::{env_name, experiment, load_level};
use crate::args::World;
use crate::args::{Common, bar};
use crate::run::{RunRecord, create_out, git_revision, write_run};
use anyhow::{Result, bail};
use sap_datasets::levels;
use sap_envs::level::Level;
use sap_envs::nes::{Rom, Stage};
use sap_models::platformer as plat;
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::eval::Worlds;
use sap_models::platformer::models::Models;
use sap_models::shard::{Shape, Shard, assemble};
use sap_models::weights::WeightSource;
use serde_json::json;
use std::path::PathBuf;
use tracing::info;

pub fn eval(
    common: &Common,
    models_dirs: &[std::path::PathBuf],
    methods: Option<Vec<String>>,
    episodes: Option<usize>,
    shard: Option<Shard>,
) -> Result<()> {
    let mut exp = experiment(&common.config)?;
    if let Some(m) = methods {
        exp.eval.methods = crate::args::methods("flags: --methods", m)?;
    }
    if let Some(n) = episodes {
        exp.eval.episodes = n;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let nes = common.env == World::Nes;
    let env = env_name(common.env);
    let (models, labels) = models_of(common, models_dirs)?;
    let train_level = models.train_level();
    // Levels (and the ROM) are read before the output folder exists.
    let targets = targets(common)?;
    let out = create_out(&common.out)?;
    let pb = bar(0, "eval");
    let mut progress = |m: &str, l: &str, _| {
        pb.inc(1);
        pb.set_message(format!("{m} {l}"));
    };
    let rows = |levels: usize| (levels * exp.eval.methods.len()) as u64;
    let whole = shard.unwrap_or(Shard::WHOLE);
    let (shape, results) = match &targets {
        Targets::Nes(names, stages, rom) => {
            pb.set_length(rows(names.len()));
            let make = |l: usize| plat::collect::nes_world(&exp, rom, stages[l]);
            let worlds = Worlds {
                env,
                names,
                make: &make,
            };
            cells(
                &exp,
                &models,
                &worlds,
                &train_level,
                (common.seed, whole),
                &mut progress,
            )
        }
        Targets::Engine(levels) => {
            pb.set_length(rows(levels.len()));
            let names: Vec<String> = levels.iter().map(|l| l.name.clone()).collect();
            let make = |l: usize| exp.world(levels[l].clone());
            let worlds = Worlds {
                env,
                names: &names,
                make: &make,
            };
            cells(
                &exp,
                &models,
                &worlds,
                &train_level,
                (common.seed, whole),
                &mut progress,
            )
        }
    }
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `{env}`, seed {}, models: {} (trained on `{train_level}`). Metric: distance \
         (x_pos at the episode's end minus at its start), {} episodes per row, sticky actions p = {}. \
         The run's config is in `config.toml` beside this report.",
        common.seed, labels, exp.eval.episodes, exp.env.sticky
    );
    let title = if nes {
        "Super Mario Bros (NES) evaluation"
    } else {
        "Platformer evaluation"
    };
    if let Some(shard) = shard {
        return report::write_shard(
            &out,
            (shard, shape, &results),
            (env, common.seed, &exp),
            (models_dirs, title, notes),
        );
    }
    let report = assemble(&shape, &results);
    report::write_report(&out, &report, title, &notes)?;
    for r in &report.rows {
        info!(method = %r.method, level = %r.level, mean = r.mean, ci95_low = r.ci95_low, ci95_high = r.ci95_high, "result");
    }
    write_run(
        &out,
        &RunRecord {
            command: "eval",
            env,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics: json!({ "models": labels, "rows": report.rows.len() }),
        },
    )
}

/// The cells `shard` takes of an evaluation of `worlds` (with the whole
/// run's seeds), and the evaluation's shape.
fn cells<E: sap_envs::MarioWorld + sap_datasets::platformer::Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    worlds: &Worlds<E>,
    train_level: &str,
    (seed, shard): (u64, Shard),
    progress: &mut (dyn FnMut(&str, &str, usize) + Send),
) -> sap_models::error::Result<(Shape, Vec<Vec<Vec<f32>>>)> {
    let shape = plat::eval::eval_shape(exp, worlds, train_level)?;
    let results = plat::eval::evaluate_shard(exp, models, worlds, seed, shard, progress)?;
    Ok((shape, results))
}

/// The networks of `--models` (folders trained together or apart; the
/// shipped weights when none is given, except on the NES) and their label.
pub(crate) fn models_of(common: &Common, dirs: &[PathBuf]) -> Result<(Models, String)> {
    let sources: Vec<WeightSource> = match dirs {
        [] if common.env == World::Nes => {
            bail!("--env nes: give --models (a `sap train --env nes` output)")
        }
        [] => vec![WeightSource::Shipped(plat::ENV)],
        dirs => dirs.iter().map(|d| WeightSource::Dir(d.clone())).collect(),
    };
    let labels = sources
        .iter()
        .map(|s| s.label())
        .collect::<Vec<_>>()
        .join(" + ");
    let models = Models::load_all(&sources, env_name(common.env)).map_err(anyhow::Error::msg)?;
    Ok((models, labels))
}

/// The `--level`s of an evaluation or a probe, read (with the ROM) before
/// anything is written.
pub(crate) fn targets(common: &Common) -> Result<Targets> {
    if common.env != World::Nes {
        return Ok(Targets::Engine(eval_levels(&common.level)?));
    }
    let names: Vec<String> = if common.level.is_empty() {
        vec!["smb-1-1".into(), "smb-2-1".into()]
    } else {
        common
            .level
            .iter()
            .map(|p| p.to_string_lossy().into_owned())
            .collect()
    };
    let stages = names
        .iter()
        .map(|n| Stage::parse(n))
        .collect::<Result<_, _>>()?;
    let rom = crate::rom::RomSearch::run(common.rom.as_deref()).rom()?;
    Ok(Targets::Nes(names, stages, rom))
}

/// The levels of an evaluation: layouts of our engine, or stages of the real game with its ROM.
pub(crate) enum Targets {
    Engine(Vec<Level>),
    Nes(Vec<String>, Vec<Stage>, Rom),
}

/// The `--level` layouts of `sap eval`, or the shipped levels.
pub(super) fn eval_levels(given: &[PathBuf]) -> Result<Vec<Level>> {
    Ok(if given.is_empty() {
        levels::SHIPPED
            .iter()
            .filter_map(|(n, _)| levels::shipped(n))
            .collect()
    } else {
        given.iter().map(|p| load_level(p)).collect::<Result<_>>()?
    })
}
