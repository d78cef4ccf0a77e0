//! `sap collect|train|eval --env reacher`: the blocked reacher's commands.

use crate::args::{Common, DATA_FILE, bar, data_path};
use sap_models::checkpoint::SAP_FILE;

use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Result, bail};
use sap_datasets::Dataset;
use sap_envs::reacher::{ReacherConfig, ReacherState};
use sap_models::checkpoint::{Checked, NetCheckpoint, ScorerCheckpoint};
use sap_models::reacher::config::ReacherExperiment;
use sap_models::reacher::models::{Models, Net};
use sap_models::reacher::{self as reach, collect, eval, train};
use sap_models::supervised::SupervisedReport;
use sap_models::weights::WeightSource;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::json;
use std::path::Path;
use tracing::info;

/// The run's config; `--level NAME` (repeatable) picks the configurations to evaluate.
fn experiment(common: &Common) -> Result<ReacherExperiment> {
    let mut exp: ReacherExperiment = read_config(&common.config)?;
    if !common.level.is_empty() {
        exp.eval.levels = common
            .level
            .iter()
            .map(|l| l.display().to_string())
            .collect();
    }
    exp.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", crate::run::config_name(&common.config)))?;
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
    let data = collect::collect_data(&exp, common.seed, &mut |i| pb.set_position(i as u64))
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

pub fn train(common: &Common, data: &Path, nets: Option<Vec<String>>) -> Result<()> {
    let exp = experiment(common)?;
    let path = data_path(data);
    let dataset = Dataset::<ReacherState>::read(&path, reach::ENV)?;
    let config: ReacherConfig = serde_json::from_value(dataset.header.env_config.clone())
        .map_err(|e| anyhow::anyhow!("{}: env_config: {e}", path.display()))?;
    // The exploration's own length and starts aside, the same world.
    let same = ReacherConfig {
        max_steps: exp.env.max_steps,
        start_spread_m: exp.env.start_spread_m,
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
    let nets: Vec<Net> = match nets {
        Some(names) => names.iter().map(|n| n.parse()).collect::<Result<_, _>>()?,
        None => Net::ALL.to_vec(),
    };
    let out = create_out(&common.out)?;
    let mut metrics = serde_json::Map::new();
    let level = dataset.header.level.as_str();
    if nets.contains(&Net::Sap) {
        let pb = bar(exp.scorer.iterations as u64, "sap");
        let (net, report) =
            train::train_scorer(&dataset, &env, &exp, common.seed, &mut |it, loss| {
                pb.set_position(it as u64);
                pb.set_message(format!("sap {loss:.4}"));
            })
            .map_err(anyhow::Error::msg)?;
        pb.finish_and_clear();
        info!(
            net = "sap",
            fit_rmse = report.fit_rmse,
            seconds = report.seconds,
            "trained"
        );
        metrics.insert(
            "sap".into(),
            json!({ "fit_rmse": report.fit_rmse, "final_loss": report.final_loss, "seconds": report.seconds }),
        );
        let env_config = serde_json::to_value(&exp.env)?;
        ScorerCheckpoint::new(
            "sap",
            reach::ENV,
            env_config,
            &net,
            &exp.scorer,
            common.seed,
            report,
        )
        .map_err(anyhow::Error::msg)?
        .save(&out, SAP_FILE)?;
    }
    if nets.contains(&Net::Dynamics) {
        let m = train_net("dynamics", &exp.dynamics, exp.dynamics.iterations, |p| {
            train::train_dynamics(&dataset, &env, &exp, common.seed, p)
        })?
        .save(&out, level, common.seed)?;
        metrics.insert("dynamics".into(), m);
    }
    if nets.contains(&Net::Rudder) {
        let m = train_net("rudder", &exp.rudder, exp.rudder.iterations, |p| {
            train::train_rudder(&dataset, &env, &exp, common.seed, p)
        })?
        .save(&out, level, common.seed)?;
        metrics.insert("rudder".into(), m);
    }
    record(
        &out,
        "train",
        common,
        &exp,
        serde_json::Value::Object(metrics),
    )
}

/// A trained supervised network (the dynamics model or RUDDER) before it is saved.
struct TrainedNet<'a, P, C> {
    name: &'a str,
    config: &'a C,
    params: P,
    report: SupervisedReport,
}

/// Runs `fit` (one of the supervised trainings) behind a progress bar.
fn train_net<'a, P, C>(
    name: &'a str,
    config: &'a C,
    iterations: usize,
    fit: impl FnOnce(&mut dyn FnMut(usize, f32)) -> sap_models::error::Result<(P, SupervisedReport)>,
) -> Result<TrainedNet<'a, P, C>> {
    let pb = bar(iterations as u64, name);
    let (params, report) = fit(&mut |it, loss| {
        pb.set_position(it as u64);
        pb.set_message(format!("{name} {loss:.4}"));
    })?;
    pb.finish_and_clear();
    info!(net = name, holdout = %report.holdout, seconds = report.seconds, "trained");
    Ok(TrainedNet {
        name,
        config,
        params,
        report,
    })
}

impl<P: Serialize + DeserializeOwned + Checked, C: Serialize> TrainedNet<'_, P, C> {
    /// Writes `<name>.safetensors` into `out`; returns the run record's metrics.
    fn save(self, out: &Path, level: &str, seed: u64) -> Result<serde_json::Value> {
        let metrics = json!({
            "holdout": self.report.holdout,
            "final_loss": self.report.final_loss,
            "seconds": self.report.seconds,
        });
        NetCheckpoint::new(
            self.name,
            reach::ENV,
            level,
            seed,
            self.config,
            &self.report,
            self.params,
        )
        .save(out)
        .map_err(anyhow::Error::msg)?;
        Ok(metrics)
    }
}

pub fn eval(
    common: &Common,
    models: Option<&Path>,
    methods: Option<Vec<String>>,
    episodes: Option<usize>,
) -> Result<()> {
    let mut exp = experiment(common)?;
    if let Some(m) = methods {
        exp.eval.methods = crate::args::methods("flags: --methods", m)?;
    }
    if let Some(n) = episodes {
        exp.eval.episodes = n;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let source = WeightSource::or_shipped(models, reach::ENV);
    let nets = Models::load(&source, &exp)?;
    for &m in &exp.eval.methods {
        if let Err(e) = nets.check(m) {
            bail!("{e}: give --models DIR (a `sap train --env reacher` output)");
        }
    }
    let out = create_out(&common.out)?;
    let pb = bar(
        (exp.eval.methods.len() * exp.eval.levels.len()) as u64,
        "eval",
    );
    let report = eval::evaluate(&exp, &nets, common.seed, &|m, l, steps| {
        pb.set_message(format!("{m} {l}"));
        pb.inc(1);
        // Rows take minutes each: log each one's result as it is done.
        let s = sap_models::eval::summarise(steps);
        info!(
            method = m,
            level = l,
            mean = s.mean,
            ci95_low = s.ci95_low,
            ci95_high = s.ci95_high,
            "row done"
        );
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `reacher`, seed {}, trained on configuration `A`. Metric: steps to reach the goal plane (lower is better; {} when it never does), {} episodes per row; `-perfect` plans with the world itself, the others with the learned dynamics.",
        common.seed, exp.env.max_steps, exp.eval.episodes
    );
    report.write(&out, "Reacher evaluation", &notes)?;
    for r in &report.rows {
        info!(method = %r.method, level = %r.level, mean = r.mean, ci95_low = r.ci95_low, ci95_high = r.ci95_high, "result");
    }
    let metrics = json!({ "models": source.label(), "rows": report.rows.len() });
    record(&out, "eval", common, &exp, metrics)
}
