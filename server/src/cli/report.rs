//! Sharded evaluations on disk: a shard's `partial.json`, and `sap report
//! merge` building the report the unsharded run writes.

use crate::run::{RunRecord, create_out, git_revision, write_atomic, write_run};
use anyhow::{Context, Result, bail};
use sap_models::eval::{MEAN_LEVEL, Report, ReportRow, Split, summarise_f64};
use sap_models::shard::{Partial, RunKey, Shape, Shard, merge as merge_partials};
use serde::Serialize;
use std::fmt::Write as _;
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
    let shards: Vec<String> = partials.iter().map(|p| p.shard.to_string()).collect();
    // The seed in `run.json`, as an unsharded evaluation's, so `sap report
    // seeds` reads either; `report.md` last: with it the merge is finished.
    let record = serde_json::json!({
        "command": "report merge",
        "seed": run.seed,
        "git_revision": git_revision(),
        "shards": shards,
    });
    write_atomic(&out.join("config.toml"), run.config.as_bytes())?;
    write_atomic(
        &out.join("run.json"),
        (serde_json::to_string_pretty(&record)? + "\n").as_bytes(),
    )?;
    write_report(&out, &report, &run.title, &notes)?;
    tracing::info!(rows = report.rows.len(), shards = %shards.join(" "), "merged");
    Ok(())
}

/// One method's per-seed values at one level (and split), in the order of the seeds.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct PerSeed {
    pub level: String,
    pub method: String,
    pub split: Split,
    pub values: Vec<f64>,
}

/// `a - b` on the same seed (same data and dynamics), over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Paired {
    pub level: String,
    pub split: Split,
    pub a: String,
    pub b: String,
    /// Mean over seeds of `a - b`, with its 95% interval over seeds.
    pub mean: f64,
    pub ci95_low: f64,
    pub ci95_high: f64,
    /// `a`'s mean over seeds divided by `b`'s.
    pub ratio_of_means: f64,
    pub per_seed: Vec<f64>,
}

/// What `sap report seeds` writes to `report.json`: the eval report's rows
/// (mean over seeds of the per-seed means, with a Student-t 95% interval
/// over seeds, `episodes` per seed), so readers of eval reports plot it,
/// then the seeds, the per-seed table and the paired differences.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct SeedReport {
    pub rows: Vec<ReportRow>,
    pub seeds: Vec<u64>,
    pub per_seed: Vec<PerSeed>,
    pub paired: Vec<Paired>,
}

/// Aggregates one eval report per seed (`reports[i]` of seed `seeds[i]`).
/// Every report must hold the same (level, method, split) rows; `pairs` are
/// `(a, b)` method names, each pair left out where a report lacks either.
pub fn over_seeds(
    reports: &[Report],
    seeds: &[u64],
    pairs: &[(String, String)],
) -> Result<SeedReport> {
    let Some(first) = reports.first() else {
        bail!("no reports to aggregate");
    };
    if reports.len() != seeds.len() {
        bail!("{} reports for {} seeds", reports.len(), seeds.len());
    }
    for (i, s) in seeds.iter().enumerate() {
        if seeds[..i].contains(s) {
            bail!("seed {s} is given twice: a seed study needs distinct seeds");
        }
    }
    let key = |r: &ReportRow| (r.level.clone(), r.method.clone(), r.split);
    let mut keys: Vec<(String, String, Split)> = first.rows.iter().map(key).collect();
    for (r, s) in reports[1..].iter().zip(&seeds[1..]) {
        let mut theirs: Vec<_> = r.rows.iter().map(key).collect();
        let mut ours = keys.clone();
        theirs.sort();
        ours.sort();
        if theirs != ours {
            bail!("seed {s}'s report has other rows than seed {}'s", seeds[0]);
        }
    }
    // Each split's mean over its levels, per method, as one more level
    // (unless the reports carry their own, as the probes' do).
    let mut with_means = Vec::new();
    for split in [Split::Train, Split::Test] {
        let levels: std::collections::BTreeSet<&str> = keys
            .iter()
            .filter(|k| k.2 == split)
            .map(|k| k.0.as_str())
            .collect();
        if levels.len() > 1 && !levels.contains(MEAN_LEVEL) {
            let mut methods: Vec<&str> = vec![];
            for k in keys.iter().filter(|k| k.2 == split) {
                if !methods.contains(&k.1.as_str()) {
                    methods.push(&k.1);
                }
            }
            for m in methods {
                with_means.push((MEAN_LEVEL.to_string(), m.to_string(), split));
            }
        }
    }
    keys.extend(with_means);
    let value = |r: &Report, (level, method, split): &(String, String, Split)| -> f64 {
        let found = r
            .rows
            .iter()
            .find(|x| (&x.level, &x.method, x.split) == (level, method, *split));
        match found {
            // A probe's level where no state had a pair to count.
            Some(x) if x.episodes == 0 => f64::NAN,
            Some(x) => x.mean,
            None if level == MEAN_LEVEL => {
                let v: Vec<f64> = r
                    .rows
                    .iter()
                    .filter(|x| x.split == *split && x.method == *method)
                    .map(|x| x.mean)
                    .collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            }
            None => f64::NAN,
        }
    };
    let mut rows = vec![];
    let mut per_seed = vec![];
    for k in &keys {
        let values: Vec<f64> = reports.iter().map(|r| value(r, k)).collect();
        let s = summarise_f64(&finite(&values));
        let like = first
            .rows
            .iter()
            .find(|x| x.method == k.1 && x.split == k.2)
            .expect("every key comes from the first report's rows");
        let episodes = first
            .rows
            .iter()
            .find(|x| x.level == k.0 && x.method == k.1 && x.split == k.2)
            .map_or(like.episodes, |x| x.episodes);
        let mut row = ReportRow::new(&like.env, &k.1, &k.0, k.2, &like.metric, s);
        row.episodes = episodes;
        if s.n > 0 {
            rows.push(row);
        }
        per_seed.push(PerSeed {
            level: k.0.clone(),
            method: k.1.clone(),
            split: k.2,
            values,
        });
    }
    let mut paired = vec![];
    for (a, b) in pairs {
        for k in keys.iter().filter(|k| &k.1 == a) {
            let kb = (k.0.clone(), b.clone(), k.2);
            if !keys.contains(&kb) {
                continue;
            }
            let (va, vb): (Vec<f64>, Vec<f64>) =
                reports.iter().map(|r| (value(r, k), value(r, &kb))).unzip();
            let diff: Vec<f64> = va.iter().zip(&vb).map(|(x, y)| x - y).collect();
            let s = summarise_f64(&finite(&diff));
            if s.n == 0 {
                continue;
            }
            let both = |v: &[f64]| -> f64 {
                let kept: Vec<f64> = v
                    .iter()
                    .zip(&diff)
                    .filter(|(_, d)| d.is_finite())
                    .map(|(x, _)| *x)
                    .collect();
                kept.iter().sum::<f64>() / kept.len() as f64
            };
            paired.push(Paired {
                level: k.0.clone(),
                split: k.2,
                a: a.clone(),
                b: b.clone(),
                mean: s.mean,
                ci95_low: s.ci95_low,
                ci95_high: s.ci95_high,
                ratio_of_means: both(&va) / both(&vb),
                per_seed: diff,
            });
        }
    }
    Ok(SeedReport {
        rows,
        seeds: seeds.to_vec(),
        per_seed,
        paired,
    })
}

impl SeedReport {
    /// The eval report's tables over seeds, then the per-seed values and the pairs.
    pub fn to_markdown(&self, title: &str) -> String {
        let n = self.seeds.len();
        let seeds: Vec<String> = self.seeds.iter().map(u64::to_string).collect();
        let notes = format!(
            "Over {n} seeds ({}): each cell is the mean over seeds of the per-seed mean, with a \
             Student-t 95% interval over seeds; n is the episodes per seed. `{MEAN_LEVEL}` is the \
             mean over a split's levels, taken per seed.",
            seeds.join(", ")
        );
        let mut md = Report {
            rows: self.rows.clone(),
        }
        .to_markdown(title, &notes);
        let _ = writeln!(md, "\n## Per seed\n");
        let _ = writeln!(md, "| level | method | {} |", seeds.join(" | "));
        let _ = writeln!(md, "|---|---|{}", "---|".repeat(n));
        for p in &self.per_seed {
            let v: Vec<String> = p.values.iter().map(|v| cell(*v, 2)).collect();
            let _ = writeln!(md, "| {} | {} | {} |", p.level, p.method, v.join(" | "));
        }
        if !self.paired.is_empty() {
            let _ = writeln!(
                md,
                "\n## Paired differences (same seed's data and dynamics)\n\n\
                 | level | a - b | mean [95% CI over seeds] | a / b (means) | per seed |\n|---|---|---|---|---|"
            );
            for p in &self.paired {
                let v: Vec<String> = p.per_seed.iter().map(|v| cell(*v, 1)).collect();
                let _ = writeln!(
                    md,
                    "| {} | {} - {} | {:.2} [{:.2}, {:.2}] | {:.2}x | {} |",
                    p.level,
                    p.a,
                    p.b,
                    p.mean,
                    p.ci95_low,
                    p.ci95_high,
                    p.ratio_of_means,
                    v.join(", ")
                );
            }
        }
        md
    }
}

/// A per-seed value, `-` where that seed has none.
fn cell(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".into()
    }
}

/// The values a seed has (a probe's level can have none at some seed).
fn finite(values: &[f64]) -> Vec<f64> {
    values.iter().copied().filter(|v| v.is_finite()).collect()
}

/// `sap report seeds DIR... --out OUT`: each DIR an evaluation's folder
/// (`report.json` and the `run.json` that names its seed). `also` (a tag and
/// its folders) is another study on the same seeds: its rows join the same
/// seed's as `method@TAG`, so a pair such as `sap@TAG:sap` compares the
/// two studies seed by seed.
pub fn seeds(
    dirs: &[PathBuf],
    also: Option<&(String, Vec<PathBuf>)>,
    pairs: &[(String, String)],
    out: &Path,
) -> Result<()> {
    let (mut reports, seeds) = read_seeded(dirs)?;
    if let Some((tag, dirs)) = also {
        if tag.is_empty() || tag.contains([':', '@', ' ']) {
            bail!("`--tag {tag}`: a tag is a word without `:`, `@` or spaces");
        }
        let (theirs, their_seeds) = read_seeded(dirs)?;
        let mut sorted = (seeds.clone(), their_seeds.clone());
        sorted.0.sort_unstable();
        sorted.1.sort_unstable();
        if sorted.0 != sorted.1 {
            bail!("`--tag {tag}` has seeds {their_seeds:?}, the study has {seeds:?}");
        }
        for (report, seed) in theirs.into_iter().zip(&their_seeds) {
            let i = seeds.iter().position(|s| s == seed).expect("same seeds");
            reports[i].rows.extend(report.rows.into_iter().map(|mut r| {
                r.method = format!("{}@{tag}", r.method);
                r
            }));
        }
    }
    let study = over_seeds(&reports, &seeds, pairs)?;
    let out = create_out(out)?;
    let json = serde_json::to_string_pretty(&study)? + "\n";
    write_atomic(&out.join("report.json"), json.as_bytes())?;
    write_atomic(
        &out.join("report.md"),
        study.to_markdown("Over seeds").as_bytes(),
    )?;
    tracing::info!(
        seeds = seeds.len(),
        rows = study.rows.len(),
        "aggregated over seeds"
    );
    Ok(())
}

/// Each folder's `report.json` and the seed its `run.json` names.
fn read_seeded(dirs: &[PathBuf]) -> Result<(Vec<Report>, Vec<u64>)> {
    let mut reports = vec![];
    let mut seeds = vec![];
    for d in dirs {
        let read = |name: &str| {
            std::fs::read_to_string(d.join(name))
                .with_context(|| format!("{}: no {name} (not a finished evaluation)", d.display()))
        };
        let report: Report = serde_json::from_str(&read("report.json")?)
            .with_context(|| format!("{}: report.json is not a report", d.display()))?;
        let run: serde_json::Value = serde_json::from_str(&read("run.json")?)
            .with_context(|| format!("{}: run.json is not a run record", d.display()))?;
        let seed = run["seed"]
            .as_u64()
            .with_context(|| format!("{}: run.json names no seed", d.display()))?;
        reports.push(report);
        seeds.push(seed);
    }
    Ok((reports, seeds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_models::eval::Summary;

    fn report(values: &[(&str, &str, Split, f64)]) -> Report {
        Report {
            rows: values
                .iter()
                .map(|&(level, method, split, mean)| {
                    let s = Summary {
                        n: 30,
                        mean,
                        ci95_low: mean - 1.0,
                        ci95_high: mean + 1.0,
                    };
                    ReportRow::new("platformer", method, level, split, "distance", s)
                })
                .collect(),
        }
    }

    fn three_seeds() -> Vec<Report> {
        let (tr, te) = (Split::Train, Split::Test);
        [(10.0, 4.0, 1.0), (14.0, 6.0, 3.0), (12.0, 8.0, 2.0)]
            .iter()
            .map(|&(sap_a, sap_b, mbhp)| {
                report(&[
                    ("1-1", "sap", tr, 100.0),
                    ("1-1", "mbhp", tr, 90.0),
                    ("a", "sap", te, sap_a),
                    ("a", "mbhp", te, mbhp),
                    ("b", "sap", te, sap_b),
                    ("b", "mbhp", te, mbhp),
                ])
            })
            .collect()
    }

    #[test]
    fn seeds_give_means_intervals_and_paired_differences_over_seeds() {
        let pairs = [("sap".to_string(), "mbhp".to_string())];
        let r = over_seeds(&three_seeds(), &[0, 1, 2], &pairs).expect("aggregates");
        let row = |level: &str, method: &str| {
            r.rows
                .iter()
                .find(|x| x.level == level && x.method == method)
                .expect("a row")
        };
        // sap on `a`: 10, 14, 12 over seeds: mean 12, sd 2, half-width t(2) * 2 / sqrt(3).
        let half = 4.303 * 2.0 / 3f64.sqrt();
        let a = row("a", "sap");
        assert!((a.mean - 12.0).abs() < 1e-12 && (a.ci95_high - 12.0 - half).abs() < 1e-9);
        assert_eq!(a.episodes, 30, "episodes per seed");
        // The unseen mean is per seed first: sap (7, 10, 10), mbhp (1, 3, 2).
        let m = row(MEAN_LEVEL, "sap");
        assert!((m.mean - 9.0).abs() < 1e-12, "{}", m.mean);
        assert!(
            r.rows
                .iter()
                .all(|x| !(x.level == MEAN_LEVEL && x.split == Split::Train))
        );
        let p = r
            .paired
            .iter()
            .find(|p| p.level == MEAN_LEVEL)
            .expect("the unseen mean is paired");
        assert_eq!(p.per_seed, vec![6.0, 7.0, 8.0]);
        assert!((p.mean - 7.0).abs() < 1e-12 && p.ci95_low > 0.0);
        assert!((p.ratio_of_means - 4.5).abs() < 1e-12);
        assert_eq!(r.per_seed.len(), r.rows.len());
        let md = r.to_markdown("t");
        assert!(md.contains("| mean | sap - mbhp | 7.00 ["), "{md}");
    }

    #[test]
    fn a_level_without_pairs_at_one_seed_is_left_out_of_that_seed_only() {
        let mut reports = three_seeds();
        let row = |r: &mut Report| {
            r.rows
                .iter_mut()
                .find(|x| x.level == "a" && x.method == "sap")
                .map(|x| x.episodes = 0)
        };
        row(&mut reports[1]).expect("a row");
        let pairs = [("sap".to_string(), "mbhp".to_string())];
        let r = over_seeds(&reports, &[0, 1, 2], &pairs).expect("aggregates");
        let a = r.rows.iter().find(|x| x.level == "a" && x.method == "sap");
        assert!(
            (a.expect("a row").mean - 11.0).abs() < 1e-12,
            "seeds 0 and 2: 10, 12"
        );
        let p = r.paired.iter().find(|p| p.level == "a").expect("paired");
        assert!(
            p.per_seed[1].is_nan() && (p.mean - 9.5).abs() < 1e-12,
            "{p:?}"
        );
        assert!((p.ratio_of_means - 11.0 / 1.5).abs() < 1e-12);
        let md = r.to_markdown("t");
        assert!(md.contains("| a | sap | 10.00 | - | 12.00 |"), "{md}");
        // No seed has it: no row, rather than a zero.
        for rep in &mut reports {
            row(rep);
        }
        let r = over_seeds(&reports, &[0, 1, 2], &pairs).expect("aggregates");
        assert!(!r.rows.iter().any(|x| x.level == "a" && x.method == "sap"));
    }

    #[test]
    fn reports_that_do_not_match_are_refused() {
        let mut reports = three_seeds();
        assert!(
            over_seeds(&reports, &[0, 1, 1], &[]).is_err(),
            "a seed twice"
        );
        assert!(
            over_seeds(&reports, &[0, 1], &[]).is_err(),
            "a report without its seed"
        );
        reports[2].rows.pop();
        let e = over_seeds(&reports, &[0, 1, 2], &[]).expect_err("a row missing");
        assert!(e.to_string().contains("seed 2"), "{e}");
        assert!(over_seeds(&[], &[], &[]).is_err());
    }
}
