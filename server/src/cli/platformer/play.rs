//! `sap play`: a level played by a sequence of held buttons, the positions printed.

use super::setup::{experiment, load_level};
use anyhow::{Result, bail};
use sap_envs::platformer::{Platformer, Status, buttons};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Most frames `sap play` runs.
pub const MAX_PLAY_FRAMES: u64 = 1_000_000;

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
pub fn play(level: &Path, actions: &str, config: &[PathBuf]) -> Result<()> {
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
