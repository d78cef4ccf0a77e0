//! `sap collect | train | eval --env gridworld`: the hidden-reward
//! gridworld's pipeline, writing run folders.

use super::report;
use crate::args::{Common, DATA_FILE, bar, data_path};
use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Result, bail};
use sap_datasets::Dataset;
use sap_envs::gridworld::{GridState, Gridworld, LayoutId};
use sap_models::checkpoint::{NOSPATIAL_FILE, SAP_FILE};
use sap_models::gridworld::config::{GridworldExperiment, Method};
use sap_models::gridworld::models::Models;
use sap_models::gridworld::{self as grid, collect, eval, probe, train};
use sap_models::scorer::ScorerConfig;
use sap_models::shard::{Shard, assemble};
use sap_models::weights::WeightSource;
use serde_json::json;
use std::path::{Path, PathBuf};
use tracing::{info, warn};

fn experiment(common: &Common) -> Result<GridworldExperiment> {
    if !common.level.is_empty() {
        bail!("--level is for the platformer; gridworld layouts are named by the config");
    }
    let exp: GridworldExperiment = read_config(&common.config)?;
    exp.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", crate::run::config_name(&common.config)))?;
    Ok(exp)
}

/// Writes the run folder's `run.json` and `config.toml` for a gridworld command.
pub fn record(
    out: &Path,
    command: &str,
    seed: u64,
    exp: &GridworldExperiment,
    metrics: serde_json::Value,
) -> Result<()> {
    let git_revision = git_revision();
    write_run(
        out,
        &RunRecord {
            command,
            env: grid::ENV,
            seed,
            git_revision,
            config: exp,
            metrics,
        },
    )
}

pub fn collect(common: &Common) -> Result<()> {
    let exp = experiment(common)?;
    let out = create_out(&common.out)?;
    let data = collect_into(&exp, common.seed, &out)?;
    let rewards: Vec<f32> = data
        .trajectories
        .iter()
        .map(|t| t.terminal_reward)
        .collect();
    let s = sap_models::eval::summarise(&rewards);
    info!(
        trajectories = rewards.len(),
        mean_terminal_reward = s.mean,
        "collected"
    );
    let metrics = json!({ "trajectories": rewards.len(), "mean_terminal_reward": s.mean });
    record(&out, "collect", common.seed, &exp, metrics)
}

fn collect_into(exp: &GridworldExperiment, seed: u64, out: &Path) -> Result<Dataset<GridState>> {
    let pb = bar(exp.explore.trajectories as u64, "collect");
    let data = collect::collect_data(exp, seed, &mut |i| pb.set_position(i as u64))
        .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let path = out.join(DATA_FILE);
    data.write(&path)?;
    info!(path = %path.display(), "wrote trajectories");
    Ok(data)
}

pub fn train(common: &Common, data: &Path) -> Result<()> {
    let exp = experiment(common)?;
    let path = data_path(data);
    let dataset = Dataset::<GridState>::read(&path, grid::ENV)?;
    let env =
        collect::dataset_world(&dataset).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let out = create_out(&common.out)?;
    let metrics = train_into(&exp, &dataset, &env, common.seed, &out)?;
    record(&out, "train", common.seed, &exp, metrics)
}

/// Trains both scorers, saves them into `out`, returns their metrics.
fn train_into(
    exp: &GridworldExperiment,
    data: &Dataset<GridState>,
    train_env: &Gridworld,
    seed: u64,
    out: &Path,
) -> Result<serde_json::Value> {
    let unseen = exp.world(LayoutId::Test(1)).map_err(anyhow::Error::msg)?;
    let mut metrics = serde_json::Map::new();
    for (spatial, file) in [(true, SAP_FILE), (false, NOSPATIAL_FILE)] {
        let scorer = ScorerConfig {
            spatial,
            ..exp.scorer_net.clone()
        };
        let method = if spatial { "sap" } else { "sap-nospatial" };
        let pb = bar(exp.scorer.iterations as u64, method);
        let ckpt = train::train_method(
            data,
            train_env,
            &scorer,
            &exp.scorer,
            seed,
            &mut |it, loss| {
                pb.set_position(it as u64);
                pb.set_message(format!("{method} {loss:.4}"));
            },
        )
        .map_err(anyhow::Error::msg)?;
        pb.finish_and_clear();
        let net = ckpt.net();
        let rho_train = probe::spearman(
            &probe::category_scores(&net, train_env),
            train_env.categories().hidden_rewards(),
        );
        let (learned, hidden) = probe::layout_category_scores(&net, &unseen);
        let rho_unseen = probe::spearman(&learned, &hidden);
        info!(
            method,
            final_loss = ckpt.report.final_loss,
            fit_rmse = ckpt.report.fit_rmse,
            spearman_train = rho_train,
            spearman_unseen = rho_unseen,
            seconds = ckpt.report.seconds,
            "trained"
        );
        metrics.insert(
            method.into(),
            json!({
                "final_loss": ckpt.report.final_loss,
                "fit_rmse": ckpt.report.fit_rmse,
                "category_spearman_train": rho_train,
                "category_spearman_test_1": rho_unseen,
                "seconds": ckpt.report.seconds,
            }),
        );
        ckpt.save(out, file)?;
    }
    Ok(serde_json::Value::Object(metrics))
}

fn needs(exp: &GridworldExperiment, m: &Models) -> bool {
    exp.eval.methods.iter().any(|x| match x {
        Method::Sap => m.sap.is_none(),
        Method::SapNospatial => m.sap_nospatial.is_none(),
        _ => false,
    })
}

pub fn eval(
    common: &Common,
    models_dir: Option<&Path>,
    methods: Option<Vec<String>>,
    episodes: Option<usize>,
    shard: Option<Shard>,
) -> Result<()> {
    let mut exp = experiment(common)?;
    if let Some(m) = methods {
        exp.eval.methods = crate::args::methods("flags: --methods", m)?;
    }
    if let Some(n) = episodes {
        exp.eval.episodes = n;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let out = create_out(&common.out)?;
    let (mut models, mut source) = match models_dir {
        Some(dir) => {
            if !dir.is_dir() {
                bail!("{}: no such models folder", dir.display());
            }
            let m = Models::load(&WeightSource::Dir(dir.to_path_buf()), &exp, false)?;
            if needs(&exp, &m) {
                bail!(
                    "{}: has no checkpoint for a requested method ({SAP_FILE}, {NOSPATIAL_FILE})",
                    dir.display()
                );
            }
            (m, dir.display().to_string())
        }
        None => {
            // Shipped weights fit only the default world and training; otherwise train here.
            let m =
                Models::load(&WeightSource::Shipped(grid::ENV), &exp, true).unwrap_or_else(|e| {
                    warn!("shipped weights not used: {e:#}");
                    Models::default()
                });
            (m, "shipped".to_string())
        }
    };
    if needs(&exp, &models) {
        if shard.is_some() {
            bail!(
                "--shard: no suitable weights to evaluate; train them once (`sap train`) and give --models"
            );
        }
        let train_dir = create_out(&out.join("train"))?;
        info!(dir = %train_dir.display(), "no suitable weights: collecting and training on the fly");
        let data = collect_into(&exp, common.seed, &train_dir)?;
        let env = collect::dataset_world(&data).map_err(anyhow::Error::msg)?;
        let metrics = train_into(&exp, &data, &env, common.seed, &train_dir)?;
        record(&train_dir, "train", common.seed, &exp, metrics)?;
        models = Models::load(&WeightSource::Dir(train_dir.clone()), &exp, false)?;
        source = train_dir.display().to_string();
    }
    let layouts = exp.eval.test_layouts + usize::from(exp.eval.train_layout);
    let pb = bar((exp.eval.methods.len() * layouts) as u64, "eval");
    let shape = eval::eval_shape(&exp).map_err(anyhow::Error::msg)?;
    let results = eval::evaluate_shard(
        &exp,
        &models,
        common.seed,
        shard.unwrap_or(Shard::WHOLE),
        &mut |m, l| {
            pb.inc(1);
            pb.set_message(format!("{m} {l}"));
        },
    )
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `gridworld`, seed {}, models: {source}. Metric: the episode's return (sum of hidden rewards collected). \
         Rows `all-test` pool the {} unseen layouts. The run's config is in `config.toml` beside this report.",
        common.seed, exp.eval.test_layouts
    );
    const TITLE: &str = "Gridworld evaluation";
    if let Some(shard) = shard {
        let dirs: Vec<PathBuf> = models_dir.map(Path::to_path_buf).into_iter().collect();
        return report::write_shard(
            &out,
            (shard, shape, &results),
            (grid::ENV, common.seed, &exp),
            (&dirs, TITLE, notes),
        );
    }
    let report = assemble(&shape, &results);
    report::write_report(&out, &report, TITLE, &notes)?;
    for r in report
        .rows
        .iter()
        .filter(|r| r.level == "all-test" || r.level == "train")
    {
        info!(method = %r.method, level = %r.level, mean = r.mean, ci95_low = r.ci95_low, ci95_high = r.ci95_high, "result");
    }
    let metrics = json!({ "models": source, "rows": report.rows.len() });
    record(&out, "eval", common.seed, &exp, metrics)
}
