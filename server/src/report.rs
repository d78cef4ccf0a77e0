//! Sharded evaluations on disk: a shard's `partial.json`, and `sap report
//! merge` building the report the unsharded run writes.

use crate::run::{RunRecord, create_out, git_revision, write_atomic, write_run};
use anyhow::{Context, Result, bail};
use sap_models::eval::Report;
use sap_models::shard::{Partial, RunKey, Shape, Shard, merge as merge_partials};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The file a shard writes.
pub const PARTIAL: &str = "partial.json";

/// A report's `report.json` and `report.md`, each written atomically.
pub fn write_report(dir: &Path, report: &Report, title: &str, notes: &str) -> Result<()> {
    let json = serde_json::to_string_pretty(report)? + "\n";
    write_atomic(&dir.join("report.json"), json.as_bytes())?;
    write_atomic(
        &dir.join("report.md"),
        report.to_markdown(title, notes).as_bytes(),
    )
}

/// A shard's output: its cells `results` (what [`Shard::episodes`] gives of
/// each pair) in `partial.json`, written last and atomically (a shard
/// without it did not finish), and the run record.
pub fn write_shard<C: Serialize>(
    out: &Path,
    (shard, shape, results): (Shard, Shape, &[Vec<Vec<f32>>]),
    (env, seed, config): (&'static str, u64, &C),
    (models, title, notes): (&[PathBuf], &str, String),
) -> Result<()> {
    let run = RunKey {
        shape,
        seed,
        config: toml::to_string(config).context("config does not serialise as TOML")?,
        models: models_digest(models)?,
        title: title.into(),
    };
    let partial = Partial::new(run, notes, shard, results);
    tracing::info!(shard = %shard, cells = partial.cells.len(), "evaluated");
    write_run(
        out,
        &RunRecord {
            command: "eval",
            env,
            seed: partial.run.seed,
            git_revision: git_revision(),
            config,
            metrics: serde_json::json!({
                "shard": partial.shard.to_string(),
                "cells": partial.cells.len(),
            }),
        },
    )?;
    let json = serde_json::to_string_pretty(&partial)? + "\n";
    write_atomic(&out.join(PARTIAL), json.as_bytes())
}

/// What identifies the evaluated networks across machines: a digest of
/// their files' names and bytes (not of their folders' paths).
pub fn models_digest(dirs: &[PathBuf]) -> Result<String> {
    if dirs.is_empty() {
        return Ok("shipped".into());
    }
    // FNV-1a, 64 bits: stable across platforms and releases.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    for dir in dirs {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("{}: cannot read models folder", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_network(p))
            .collect();
        files.sort();
        eat(b"folder");
        for f in files {
            let bytes =
                std::fs::read(&f).with_context(|| format!("{}: cannot read", f.display()))?;
            eat(f.file_name().map_or(&[][..], |n| n.as_encoded_bytes()));
            eat(&(bytes.len() as u64).to_le_bytes());
            eat(&bytes);
        }
    }
    Ok(format!("fnv1a64:{h:016x}"))
}

/// Checkpoints, not a run's record or config.
fn is_network(p: &Path) -> bool {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    (name.ends_with(".safetensors") || name.ends_with(".json")) && name != "run.json"
}

/// `sap report merge DIR... --out OUT`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let mut partials = Vec::with_capacity(dirs.len());
    for d in dirs {
        let path = d.join(PARTIAL);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "{}: no {PARTIAL} (not a `sap eval --shard` output, or the shard did not finish: run it again)",
                d.display()
            )
        })?;
        let p: Partial = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a partial report", path.display()))?;
        partials.push(p);
    }
    let counts: Vec<usize> = partials.iter().map(|p| p.shard.count).collect();
    if counts.windows(2).any(|w| w[0] != w[1]) {
        bail!("the partials split their run differently (shard counts {counts:?})");
    }
    let (run, notes, report): (RunKey, String, Report) =
        merge_partials(&partials).map_err(anyhow::Error::msg)?;
    let out = create_out(out)?;
    // `report.md` last: a merge folder with it is a finished merge.
    write_atomic(&out.join("config.toml"), run.config.as_bytes())?;
    write_report(&out, &report, &run.title, &notes)?;
    let shards: Vec<String> = partials.iter().map(|p| p.shard.to_string()).collect();
    tracing::info!(rows = report.rows.len(), shards = %shards.join(" "), "merged");
    Ok(())
}
