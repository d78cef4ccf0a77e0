//! `sap levels`: validate layouts (and whether their exit can be reached)
//! or convert them to the canonical format.

use crate::args::LevelFormat;
use crate::args::read_level;
use anyhow::{Context, Result, bail};
use sap_envs::level;
use std::path::{Path, PathBuf};

/// Expansions the reachability search may spend on one layout.
const REACH_BUDGET: usize = 200_000;

/// A `FILE:LINE:COL` line when the search finds no way to the layout's exit.
fn unreachable_exit(path: &Path, level: level::Level) -> Option<String> {
    use sap_envs::platformer::{Layout, PlatformerConfig, reach};
    let layout = Layout::new(level);
    let r = reach::exit_reachable(&layout, &PlatformerConfig::default(), REACH_BUDGET);
    (!r.reachable).then(|| {
        format!(
            "{}:1:{}: the exit (column {}) is not reachable: the furthest a search of the \
             movement got is x_pos {} (after {} states)",
            path.display(),
            layout.exit_column + 1,
            layout.exit_column + 1,
            r.best_x,
            r.expanded
        )
    })
}

/// `sap levels check`: prints `FILE:LINE:COL: message` per problem and fails if any.
pub fn check(files: &[PathBuf], format: Option<LevelFormat>, reachable: bool) -> Result<()> {
    let mut bad = 0;
    for f in files {
        let problems = match read_level(f, format) {
            Err(lines) => lines,
            Ok(l) if reachable => unreachable_exit(f, l).into_iter().collect(),
            Ok(_) => vec![],
        };
        if !problems.is_empty() {
            bad += 1;
            for l in problems {
                println!("{l}");
            }
        }
    }
    if bad > 0 {
        bail!("{bad} of {} layouts have problems", files.len());
    }
    Ok(())
}

/// `sap levels render`: the whole layout at its start as a PNG.
pub fn render(file: &Path, format: Option<LevelFormat>, out: &Path) -> Result<()> {
    let l = read(file, format)?;
    let env =
        sap_envs::platformer::Platformer::new(l, Default::default()).map_err(anyhow::Error::msg)?;
    env.render_level(&env.start_state(0))
        .save(out)
        .with_context(|| format!("{}: cannot write PNG", out.display()))?;
    Ok(())
}

/// `sap levels canonical`: the layout in the canonical format.
pub fn canonical(file: &Path, format: Option<LevelFormat>) -> Result<()> {
    print!("{}", read(file, format)?.to_canonical());
    Ok(())
}

fn read(file: &Path, format: Option<LevelFormat>) -> Result<level::Level> {
    read_level(file, format).map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))
}
