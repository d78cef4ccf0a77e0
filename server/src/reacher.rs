//! `sap collect|train|eval --env reacher`: the blocked reacher's commands.

use crate::cli::{Common, DATA_FILE, SAP_FILE, bar, data_path};
use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Result, bail};
use sap_datasets::Dataset;
use sap_envs::reacher::{ReacherConfig, ReacherState};
use sap_models::checkpoint::ScorerCheckpoint;
use sap_models::reacher::{self as reach, ReacherExperiment};
use serde_json::json;
use std::path::Path;
use tracing::info;

/// The run's config; `--level NAME` (repeatable) picks the configurations to evaluate.
fn experiment(common: &Common) -> Result<ReacherExperiment> {
    let mut exp: ReacherExperiment = read_config(common.config.as_deref())?;
    if !common.level.is_empty() {
        exp.eval.levels = common
            .level
            .iter()
            .map(|l| l.display().to_string())
            .collect();
    }
    let name = common
        .config
        .as_deref()
        .map_or("default config".into(), |p| p.display().to_string());
    exp.validate().map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    Ok(exp)
}

fn record(
    out: &Path,
    command: &str,
    common: &Common,
    exp: &ReacherExperiment,
    metrics: serde_json::Value,
) -> Result<()> {
    write_run(
        out,
        &RunRecord {
            command,
            env: reach::ENV,
            seed: common.seed,
            git_revision: git_revision(),
            config: exp,
            metrics,
        },
    )
}

pub fn collect(common: &Common) -> Result<()> {
    let exp = experiment(common)?;
    let out = create_out(&common.out)?;
    let pb = bar(exp.explore.trajectories as u64, "collect");
    let data = reach::collect_data(&exp, common.seed, &mut |i| pb.set_position(i as u64))
        .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    data.write(&out.join(DATA_FILE))?;
    let reached = data.trajectories.iter().filter(|t| t.terminated).count();
    let rewards: Vec<f32> = data
        .trajectories
        .iter()
        .map(|t| t.terminal_reward)
        .collect();
    let mean = sap_models::eval::summarise(&rewards).mean;
    info!(
        trajectories = rewards.len(),
        reached,
        mean_progress_m = mean,
        "collected"
    );
    let metrics =
        json!({ "trajectories": rewards.len(), "reached": reached, "mean_progress_m": mean });
    record(&out, "collect", common, &exp, metrics)
}

pub fn train(common: &Common, data: &Path) -> Result<()> {
    let exp = experiment(common)?;
    let path = data_path(data);
    let dataset = Dataset::<ReacherState>::read(&path, reach::ENV)?;
    let config: ReacherConfig = serde_json::from_value(dataset.header.env_config.clone())
        .map_err(|e| anyhow::anyhow!("{}: env_config: {e}", path.display()))?;
    let same = ReacherConfig {
        max_steps: exp.env.max_steps,
        ..config
    };
    if same != exp.env {
        bail!(
            "{}: collected in another world than this run's [env]",
            path.display()
        );
    }
    let env = exp
        .world(&dataset.header.level)
        .map_err(anyhow::Error::msg)?;
    let out = create_out(&common.out)?;
    let pb = bar(exp.train.iterations as u64, "sap");
    let (net, report) = reach::train_scorer(&dataset, &env, &exp, common.seed, &mut |it, loss| {
        pb.set_position(it as u64);
        pb.set_message(format!("sap {loss:.4}"));
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    info!(
        fit_rmse = report.fit_rmse,
        seconds = report.seconds,
        "trained"
    );
    let metrics = json!({ "sap": { "fit_rmse": report.fit_rmse, "final_loss": report.final_loss, "seconds": report.seconds } });
    let env_config = serde_json::to_value(&exp.env)?;
    ScorerCheckpoint::new(
        "sap",
        reach::ENV,
        env_config,
        &net,
        &exp.train,
        common.seed,
        report,
    )
    .map_err(anyhow::Error::msg)?
    .save(&out.join(SAP_FILE))?;
    record(&out, "train", common, &exp, metrics)
}

pub fn eval(
    common: &Common,
    models: Option<&Path>,
    methods: Option<Vec<String>>,
    episodes: Option<usize>,
) -> Result<()> {
    let mut exp = experiment(common)?;
    if let Some(m) = methods {
        exp.eval.methods = m;
    }
    if let Some(n) = episodes {
        exp.eval.episodes = n;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let needs_sap = exp.eval.methods.iter().any(|m| m == "sap-perfect");
    let net = match models {
        Some(dir) => {
            let path = dir.join(SAP_FILE);
            let ckpt = ScorerCheckpoint::load(&path)?;
            let config: ReacherConfig = serde_json::from_value(ckpt.env_config.clone())
                .map_err(|e| anyhow::anyhow!("{}: env_config: {e}", path.display()))?;
            if ckpt.env != reach::ENV || config != exp.env {
                bail!(
                    "{}: trained for another world than this run's [env]",
                    path.display()
                );
            }
            Some(ckpt.net())
        }
        None if needs_sap => {
            bail!("sap-perfect needs --models DIR (a `sap train --env reacher` output)")
        }
        None => None,
    };
    let out = create_out(&common.out)?;
    let pb = bar(
        (exp.eval.methods.len() * exp.eval.levels.len()) as u64,
        "eval",
    );
    let report = reach::evaluate(&exp, net.as_ref(), common.seed, &mut |m, l| {
        pb.set_message(format!("{m} {l}"));
        pb.inc(1);
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `reacher`, seed {}, trained on configuration `A`. Metric: steps to reach the goal plane (lower is better; {} when it never does), {} episodes per row; `-perfect` plans with the world itself.",
        common.seed, exp.env.max_steps, exp.eval.episodes
    );
    report.write(&out, "Reacher evaluation", &notes)?;
    for r in &report.rows {
        info!(method = %r.method, level = %r.level, mean = r.mean, ci95_low = r.ci95_low, ci95_high = r.ci95_high, "result");
    }
    let metrics =
        json!({ "models": models.map(|d| d.display().to_string()), "rows": report.rows.len() });
    record(&out, "eval", common, &exp, metrics)
}
