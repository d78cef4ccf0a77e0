//! `sap bench`: speed figures as `bench.json`, a flat object of named figures
//! whose names carry their unit, plus `machine`. Each figure is the median of
//! `repeats` timed runs after one warm-up run, so a noisy machine moves it less;
//! compare figures as ratios taken in one run.

use anyhow::{Context, Result};
use rand::Rng as _;
use sap_datasets::levels;
use sap_datasets::{BiasedRandomWalk, ExploreConfig, collect};
use sap_envs::gridworld::LayoutId;
use sap_envs::platformer::{Platformer, PlatformerConfig};
use sap_envs::{Env, seed};
use sap_models::gridworld::{GridworldExperiment, Models};
use sap_models::plan::{EnvDynamics, plan};
use sap_models::scorer::ViewScorer;
use sap_models::train::{TrainConfig, ViewDataset, train_scorer};
use serde_json::{Map, Value, json};
use std::path::Path;
use std::time::Instant;

/// Median seconds of `repeats` runs of `f`, after one warm-up run.
pub fn median_seconds(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Cores and CPU model of this machine.
pub fn machine() -> Value {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    json!({ "cores": cores, "cpu_model": cpu })
}

/// Steps per second of `advance` (or `step`, with observations) with random
/// actions, resetting at episode ends.
fn env_steps_per_s<E: Env>(
    env: &mut E,
    steps: usize,
    with_observation: bool,
    repeats: usize,
) -> f64 {
    let mut rng = seed::rng(0);
    let n = env.spec().action_count();
    let secs = median_seconds(repeats, || {
        env.reset(0);
        for i in 0..steps {
            let a = rng.random_range(0..n);
            let done = if with_observation {
                env.step(a).map(|s| s.terminated || s.truncated)
            } else {
                env.advance(a).map(|o| o.done())
            };
            if done.unwrap_or(true) {
                env.reset(i as u64);
            }
        }
    });
    steps as f64 / secs
}

/// Runs the gridworld figures with the shipped SAP weights and writes `out/bench.json`.
pub fn run(out: &Path, models: &Models, repeats: usize) -> Result<Value> {
    let exp = GridworldExperiment::default();
    let mut env = exp.world(LayoutId::Train).map_err(anyhow::Error::msg)?;
    let mut figures = Map::new();
    figures.insert(
        "gridworld_steps_per_s".into(),
        json!(env_steps_per_s(&mut env, 200_000, false, repeats)),
    );
    figures.insert(
        "gridworld_obs_steps_per_s".into(),
        json!(env_steps_per_s(&mut env, 20_000, true, repeats)),
    );

    // The platformer on the shipped training level (a full-length layout).
    let level = levels::shipped(levels::TRAIN).context("the shipped training level parses")?;
    let mut platformer =
        Platformer::new(level, PlatformerConfig::default()).map_err(anyhow::Error::msg)?;
    figures.insert(
        "platformer_steps_per_s".into(),
        json!(env_steps_per_s(&mut platformer, 200_000, false, repeats)),
    );
    figures.insert(
        "platformer_obs_steps_per_s".into(),
        json!(env_steps_per_s(&mut platformer, 20_000, true, repeats)),
    );

    // One SAP decision: exhaustive 4^4 sequences through the world itself.
    let net = models
        .sap
        .clone()
        .context("bench needs the shipped SAP weights (models/weights/gridworld/sap.json)")?;
    let mut scorer = ViewScorer::new(env.clone(), net).map_err(anyhow::Error::msg)?;
    let mut dynamics = EnvDynamics::new(env.clone());
    env.reset(1);
    let start = env.state().cloned().context("reset gives a state")?;
    let mut rng = seed::rng(0);
    let decisions = 20;
    let secs = median_seconds(repeats, || {
        for _ in 0..decisions {
            std::hint::black_box(plan(
                &exp.plan,
                4,
                &mut scorer,
                &mut dynamics,
                &start,
                &mut rng,
            ));
        }
    });
    figures.insert(
        "gridworld_mpc_decision_ms".into(),
        json!(secs * 1e3 / decisions as f64),
    );

    // Scorer training at the appendix's batch size.
    let mut policy = BiasedRandomWalk::new(ExploreConfig::default());
    let mut data_env = exp.world(LayoutId::Train).map_err(anyhow::Error::msg)?;
    let trajectories = collect(&mut data_env, &mut policy, 500, 0, &mut |_| {})
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let views = ViewDataset::from_trajectories(&data_env, &trajectories);
    let iterations = 200;
    let cfg = TrainConfig {
        iterations,
        log_every: iterations,
        ..exp.train.clone()
    };
    let secs = median_seconds(repeats, || {
        std::hint::black_box(train_scorer(&views, &exp.scorer, &cfg, 0, &mut |_, _| {}).ok());
    });
    figures.insert(
        "gridworld_scorer_train_steps_per_s".into(),
        json!(iterations as f64 / secs),
    );

    figures.insert("machine".into(), machine());
    let report = Value::Object(figures);
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create output folder", out.display()))?;
    let path = out.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(report)
}
