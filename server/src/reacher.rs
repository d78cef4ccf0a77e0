//! `sap collect|train|eval --env reacher`: the blocked reacher's commands.

use crate::cli::{Common, DATA_FILE, SAP_FILE, bar, data_path};

/// The dynamics model's checkpoint in a models folder.
pub const DYNAMICS_FILE: &str = "dynamics.json";
/// RUDDER's LSTM.
pub const RUDDER_FILE: &str = "rudder.json";
use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Result, bail};
use sap_datasets::Dataset;
use sap_envs::reacher::{ReacherConfig, ReacherState};
use sap_models::checkpoint::{NET_FORMAT, NET_FORMAT_VERSION, NetCheckpoint, ScorerCheckpoint};
use sap_models::platformer::train::SupervisedReport;
use sap_models::reacher::dynamics::{FrozenVoxelDynamics, VoxelDynamicsParams};
use sap_models::reacher::rudder::{FrozenRudder, RudderParams};
use sap_models::reacher::{self as reach, ReacherExperiment, ReacherNets};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;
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

pub fn train(common: &Common, data: &Path, nets: Option<Vec<String>>) -> Result<()> {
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
    let nets = nets.unwrap_or_else(|| reach::NETS.map(String::from).to_vec());
    if let Some(n) = nets.iter().find(|n| !reach::NETS.contains(&n.as_str())) {
        bail!(
            "unknown network `{n}`; the reacher trains {}",
            reach::NETS.join(", ")
        );
    }
    let out = create_out(&common.out)?;
    let mut metrics = serde_json::Map::new();
    let level = dataset.header.level.clone();
    // The dynamics model and RUDDER share one checkpoint format.
    let save = |name: &str,
                train: serde_json::Value,
                report: &SupervisedReport,
                params: serde_json::Value|
     -> Result<serde_json::Value> {
        let text = serde_json::to_string(&json!({
            "format": NET_FORMAT, "version": NET_FORMAT_VERSION, "net": name, "env": reach::ENV,
            "level": level, "seed": common.seed, "train": train, "report": report, "params": params,
        }))?;
        std::fs::write(out.join(format!("{name}.json")), text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
        info!(net = name, holdout = %report.holdout, seconds = report.seconds, "trained");
        Ok(
            json!({ "holdout": report.holdout, "final_loss": report.final_loss, "seconds": report.seconds }),
        )
    };
    if nets.iter().any(|n| n == "sap") {
        let pb = bar(exp.train.iterations as u64, "sap");
        let (net, report) =
            reach::train_scorer(&dataset, &env, &exp, common.seed, &mut |it, loss| {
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
            &exp.train,
            common.seed,
            report,
        )
        .map_err(anyhow::Error::msg)?
        .save(&out.join(SAP_FILE))?;
    }
    if nets.iter().any(|n| n == "dynamics") {
        let pb = bar(exp.dynamics_train.iterations as u64, "dynamics");
        let (params, report) =
            reach::train_dynamics(&dataset, &env, &exp, common.seed, &mut |it, loss| {
                pb.set_position(it as u64);
                pb.set_message(format!("dynamics {loss:.4}"));
            })
            .map_err(anyhow::Error::msg)?;
        pb.finish_and_clear();
        let m = save(
            "dynamics",
            serde_json::to_value(&exp.dynamics_train)?,
            &report,
            serde_json::to_value(&params)?,
        )?;
        metrics.insert("dynamics".into(), m);
    }
    if nets.iter().any(|n| n == "rudder") {
        let pb = bar(exp.rudder_train.iterations as u64, "rudder");
        let (params, report) =
            reach::train_rudder(&dataset, &env, &exp, common.seed, &mut |it, loss| {
                pb.set_position(it as u64);
                pb.set_message(format!("rudder {loss:.4}"));
            })
            .map_err(anyhow::Error::msg)?;
        pb.finish_and_clear();
        let m = save(
            "rudder",
            serde_json::to_value(&exp.rudder_train)?,
            &report,
            serde_json::to_value(&params)?,
        )?;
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

/// The shipped networks of the default run (`models/weights/reacher`).
pub fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights/reacher")
}

/// The networks in `dir` (any may be absent).
fn load_nets(dir: &Path, exp: &ReacherExperiment) -> Result<ReacherNets> {
    let mut nets = ReacherNets::default();
    let path = dir.join(SAP_FILE);
    if path.exists() {
        let ckpt = ScorerCheckpoint::load(&path)?;
        let config: ReacherConfig = serde_json::from_value(ckpt.env_config.clone())
            .map_err(|e| anyhow::anyhow!("{}: env_config: {e}", path.display()))?;
        if ckpt.env != reach::ENV || config != exp.env {
            bail!(
                "{}: trained for another world than this run's [env]",
                path.display()
            );
        }
        nets.sap = Some(ckpt.net());
    }
    let path = dir.join(DYNAMICS_FILE);
    if path.exists() {
        let ckpt = NetCheckpoint::<VoxelDynamicsParams>::load(reach::ENV, &path, "dynamics")
            .map_err(anyhow::Error::msg)?;
        let net = FrozenVoxelDynamics::new(&ckpt.params)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        nets.dynamics = Some(Arc::new(net));
    }
    let path = dir.join(RUDDER_FILE);
    if path.exists() {
        let ckpt = NetCheckpoint::<RudderParams>::load(reach::ENV, &path, "rudder")
            .map_err(anyhow::Error::msg)?;
        let net = FrozenRudder::new(&ckpt.params)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        nets.rudder = Some(Arc::new(net));
    }
    Ok(nets)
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
    let dir = models.map_or_else(shipped_dir, Path::to_path_buf);
    let nets = load_nets(&dir, &exp)?;
    for m in &exp.eval.methods {
        if let Err(e) = nets.check(m) {
            bail!("{e}: give --models DIR (a `sap train --env reacher` output)");
        }
    }
    let out = create_out(&common.out)?;
    let pb = bar(
        (exp.eval.methods.len() * exp.eval.levels.len()) as u64,
        "eval",
    );
    let report = reach::evaluate(&exp, &nets, common.seed, &|m, l| {
        pb.set_message(format!("{m} {l}"));
        pb.inc(1);
        // Rows take minutes each: say which are done when no bar shows.
        info!(method = m, level = l, "row done");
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
    let metrics = json!({ "models": dir.display().to_string(), "rows": report.rows.len() });
    record(&out, "eval", common, &exp, metrics)
}
