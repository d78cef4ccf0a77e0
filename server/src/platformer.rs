//! `sap collect --env platformer` and `sap play`: the Mario-like world's commands.

use crate::cli::{Common, DATA_FILE, bar, read_level};
use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Result, bail};
use sap_datasets::levels;
use sap_envs::level::Level;
use sap_envs::platformer::{Platformer, Status, buttons};
use sap_models::platformer::{self as plat, PlatformerExperiment};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use tracing::info;

/// Most frames `sap play` runs.
pub const MAX_PLAY_FRAMES: u64 = 1_000_000;

fn experiment(config: Option<&Path>) -> Result<PlatformerExperiment> {
    let exp: PlatformerExperiment = read_config(config)?;
    let name = config.map_or("default config".into(), |p| p.display().to_string());
    exp.validate().map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    Ok(exp)
}

/// A layout file, with the parser's `FILE:LINE:COL` problems as the error.
pub fn load_level(path: &Path) -> Result<Level> {
    read_level(path, None).map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))
}

/// The one `--level` of a command, or the shipped training level.
fn training_level(levels_given: &[PathBuf]) -> Result<Level> {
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

pub fn collect(common: &Common) -> Result<()> {
    let exp = experiment(common.config.as_deref())?;
    let level = training_level(&common.level)?;
    let out = create_out(&common.out)?;
    let pb = bar(exp.explore.trajectories as u64, "collect");
    let data = plat::collect_data(&exp, level, common.seed, &mut |i| pb.set_position(i as u64))
        .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let path = out.join(DATA_FILE);
    data.write(&path)?;
    let distances: Vec<f32> = data
        .trajectories
        .iter()
        .map(|t| t.terminal_reward)
        .collect();
    let s = sap_models::eval::summarise(&distances);
    let ended = |want: Status| {
        data.trajectories
            .iter()
            .filter(|t| t.states.last().is_some_and(|s| s.world.status == want))
            .count()
    };
    let steps: usize = data.trajectories.iter().map(|t| t.len()).sum();
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    let metrics = json!({
        "level": data.header.level,
        "trajectories": distances.len(),
        "steps": steps,
        "mean_distance": s.mean,
        "deaths": ended(Status::Dead),
        "flags": ended(Status::Flag),
        "file_bytes": bytes,
    });
    info!(%metrics, path = %path.display(), "collected");
    write_run(
        &out,
        &RunRecord {
            command: "collect",
            env: plat::ENV,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics,
        },
    )
}

/// Parses `A` or `AxN` items, comma-separated: action `A` (0..=4) for `N` frames.
pub fn parse_actions(seq: &str) -> Result<Vec<(usize, u64)>> {
    let mut out = Vec::new();
    let mut total = 0u64;
    for (i, item) in seq.split(',').enumerate() {
        let item = item.trim();
        let (a, n) = item.split_once('x').unwrap_or((item, "1"));
        let bad = || {
            anyhow::anyhow!(
                "--actions item {} `{item}`: expected ACTION or ACTIONxFRAMES",
                i + 1
            )
        };
        let a: usize = a.trim().parse().map_err(|_| bad())?;
        let n: u64 = n.trim().parse().map_err(|_| bad())?;
        if a >= sap_envs::platformer::ACTION_NAMES.len() {
            bail!(
                "--actions item {} `{item}`: action {a} is not one of 0..=4 (NOOP, right, right+A, right+B, right+A+B)",
                i + 1
            );
        }
        total = total.saturating_add(n);
        if total > MAX_PLAY_FRAMES {
            bail!("--actions asks for more than {MAX_PLAY_FRAMES} frames");
        }
        out.push((a, n));
    }
    Ok(out)
}

/// Runs a fixed action sequence frame by frame (no sticky actions) and prints
/// one JSON line per frame: `frame`, `x_pos`, `y_pos`, `status`.
pub fn play(level: &Path, actions: &str, config: Option<&Path>) -> Result<()> {
    let exp = experiment(config)?;
    let plan = parse_actions(actions)?;
    let env = Platformer::new(load_level(level)?, exp.env).map_err(anyhow::Error::msg)?;
    let mut world = env.start_state(0).world;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut frame = 0u64;
    'run: for (a, n) in plan {
        for _ in 0..n {
            env.frame(&mut world, buttons(a));
            frame += 1;
            let line = json!({
                "frame": frame,
                "x_pos": world.body.x / sap_envs::platformer::SUB,
                "y_pos": env.y_pos(&world),
                "status": world.status.name(),
            });
            writeln!(out, "{line}")?;
            if world.status != Status::Alive {
                break 'run;
            }
        }
    }
    out.flush()?;
    Ok(())
}
