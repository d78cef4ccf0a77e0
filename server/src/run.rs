//! Run folders: every command writes what produced its outputs.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// `run.json`: the command, seed, git revision, effective config and metrics.
#[derive(Debug, Serialize)]
pub struct RunRecord<'a, C: Serialize, M: Serialize> {
    pub command: &'a str,
    pub env: &'a str,
    pub seed: u64,
    pub git_revision: String,
    pub config: &'a C,
    pub metrics: M,
}

/// The source tree's revision (`-dirty` if it has uncommitted changes), or `unknown`.
pub fn git_revision() -> String {
    let dir = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => "unknown".into(),
    }
}

pub fn create_out(dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create output folder", dir.display()))?;
    Ok(dir.to_path_buf())
}

/// Writes `run.json` and `config.toml` into `dir`.
pub fn write_run<C: Serialize, M: Serialize>(dir: &Path, record: &RunRecord<C, M>) -> Result<()> {
    let json = serde_json::to_string_pretty(record)?;
    std::fs::write(dir.join("run.json"), json + "\n")
        .with_context(|| format!("{}: cannot write run.json", dir.display()))?;
    let toml = toml::to_string(record.config).context("config does not serialise as TOML")?;
    std::fs::write(dir.join("config.toml"), toml)
        .with_context(|| format!("{}: cannot write config.toml", dir.display()))?;
    Ok(())
}

/// Reads a TOML config; errors are one line: `FILE:LINE:COL: message`.
pub fn read_config<C: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<C> {
    let Some(path) = path else {
        return Ok(C::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read config", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        let (line, col) = e
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                (line, col)
            })
            .unwrap_or((1, 1));
        anyhow::anyhow!(
            "{}:{line}:{col}: {}",
            path.display(),
            e.message().trim().replace('\n', " ")
        )
    })
}
