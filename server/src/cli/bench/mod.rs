//! `sap bench`: speed figures as `bench.json`, a flat object of named figures
//! whose names carry their unit, plus `machine`. Each figure is the median of
//! `repeats` timed runs after one warm-up run, so a noisy machine moves it less;
//! compare figures as ratios taken in one run.

mod reference;

/// Most timed runs per figure `sap bench` accepts.
pub const MAX_REPEATS: usize = 100;

use crate::run::create_out;
use anyhow::{Context, Result, bail};
use rand::Rng as _;
use sap_datasets::levels;
use sap_datasets::{BiasedRandomWalk, ExploreConfig, collect};
use sap_envs::gridworld::LayoutId;
use sap_envs::platformer::{Platformer, PlatformerConfig};
use sap_envs::{Env, seed};
use sap_models::aggregate::TrainConfig;
use sap_models::gridworld::{config::GridworldExperiment, models::Models as GridModels};
use sap_models::plan::{EnvDynamics, plan};
use sap_models::platformer::models::{Models, Net};
use sap_models::platformer::net::{
    DynamicsCnnConfig, DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams,
};
use sap_models::platformer::planner::{FrozenDynamics, FrozenScorer, Imagined, greedy_actions};
use sap_models::platformer::policy::{DynamicsSource, PerfectFrames, PlatformerMpc, ScoreSource};
use sap_models::scorer::ViewScorer;
use sap_models::scorer::{ViewDataset, train_scorer};
use sap_models::weights::WeightSource;
use serde_json::{Map, Value, json};
use std::path::Path;
use std::time::Instant;
use tracing::info;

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

/// The Mario networks' planning figures on a real frame of the shipped level,
/// with the shipped weights (`mario_weights`; seeded random ones if absent):
/// one MPC decision in the appendix's configuration (128 sequences, horizon
/// 10) on the fast path and on the straightforward burn path, and one
/// greedy-action map of the whole 84x84 frame (and of a frame of noise, the
/// worst case for its sharing of repeated crops).
fn mario_planning(
    env: &mut Platformer,
    figures: &mut Map<String, Value>,
    repeats: usize,
) -> Result<()> {
    // The shipped networks when they load, else seeded random ones of the same shape.
    let shipped = Models::load(
        &WeightSource::Shipped(sap_models::platformer::ENV),
        sap_models::platformer::ENV,
    )
    .ok();
    let trained = shipped
        .as_ref()
        .and_then(|m| Some((m.score(Net::Sap)?.clone(), m.dynamics()?.clone())));
    let (scorer_params, dynamics_params) = match &trained {
        Some((s, d)) => (s.params.clone(), d.params.clone()),
        None => (
            ScoreCnnParams::init(&ScoreCnnConfig::default(), 1),
            DynamicsCnnParams::init(&DynamicsCnnConfig::default(), 2),
        ),
    };
    let weights = if trained.is_some() {
        "shipped"
    } else {
        "random"
    };
    figures.insert("mario_weights".into(), json!(weights));
    let (mut obs, _) = env.reset(0);
    for _ in 0..30 {
        match env.step(1) {
            Ok(s) if !s.terminated && !s.truncated => obs = s.observation,
            _ => break,
        }
    }
    let state = env.state().cloned().context("reset gives a state")?;
    let (cx, cy) = env.obs_position(&state.world);
    let start = Imagined::new(cx as f32, cy as f32, [1; 3], [[0.0; 2]; 3]);
    let planner = sap_models::platformer::config::mario_plan();
    let mut rng = seed::rng(0);
    let mut scorer = FrozenScorer::new(&scorer_params);
    let mut dynamics = FrozenDynamics::new(&dynamics_params);
    // Each decision timed on its own and the median taken over many: one
    // decision is a few milliseconds, shorter than this machine's bursts of noise.
    let decisions = 20 * repeats.max(1);
    let secs = median_seconds(decisions, || {
        scorer.set_frame(&obs.data);
        dynamics.set_frame(&obs.data);
        std::hint::black_box(plan(
            &planner,
            5,
            &mut scorer,
            &mut dynamics,
            &start,
            &mut rng,
        ));
    });
    let fast_ms = secs * 1e3;
    figures.insert("mpc_decision_ms".into(), json!(fast_ms));
    let mut burn_scorer = reference::BurnScorer::new(&scorer_params, &obs.data);
    let mut burn_dynamics = reference::BurnDynamics::new(&dynamics_params, &obs.data);
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(plan(
            &planner,
            5,
            &mut burn_scorer,
            &mut burn_dynamics,
            &start,
            &mut rng,
        ));
    });
    figures.insert("mpc_decision_burn_ms".into(), json!(secs * 1e3));
    figures.insert("mpc_decision_speedup".into(), json!(secs * 1e3 / fast_ms));
    let secs = median_seconds(repeats, || {
        scorer.set_frame(&obs.data);
        std::hint::black_box(greedy_actions(&scorer.score_map(5), 5));
    });
    figures.insert("greedy_map_ms".into(), json!(secs * 1e3));
    // The worst case: a frame of noise, where no two crops are the same.
    let mut rng = seed::rng(1);
    let noise: Vec<f32> = obs
        .data
        .iter()
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let secs = median_seconds(repeats, || {
        scorer.set_frame(&noise);
        std::hint::black_box(greedy_actions(&scorer.score_map(5), 5));
    });
    figures.insert("greedy_map_noise_ms".into(), json!(secs * 1e3));
    Ok(())
}

/// Training speed of the Mario networks in burn:
/// - `scorer_train_steps_per_s`: the scoring CNN on 256 random sub-regions
///   with a squared-error loss and Adam, as `../shared/bench/torch_reference.py`
///   measures PyTorch (545 steps/s there);
/// - `scorer_train_trajectory_batches_per_s`: SAP's real step, the aggregation
///   loss on a batch of 256 labelled trajectories of exploration data;
/// - the same two `_by_hand`: the hand-written step ([`sap_models::platformer::net_grad`]);
/// - `nospatial_train_trajectory_batches_per_s` (and `_by_hand`): the
///   no-spatial ablation's scorer, the same loss on the whole 36x36 view;
/// - `dynamics_train_steps_per_s`: the dynamics CNN at batch 64 on real examples;
/// - `bc_train_steps_per_s`, `rudder_train_steps_per_s`, `darla_train_steps_per_s`
///   (DARLA's three loops in turn): each at its config's batch.
fn mario_training(figures: &mut Map<String, Value>, repeats: usize) -> Result<()> {
    use sap_models::platformer::{self as plat, data, fit};

    let steps = 50;
    for (by_hand, name) in [
        (false, "scorer_train_steps_per_s"),
        (true, "scorer_train_steps_per_s_by_hand"),
    ] {
        let mut reference = reference::ReferenceStep::new(256, 3, by_hand);
        let secs = median_seconds(repeats, || {
            std::hint::black_box(reference.run(steps));
        });
        figures.insert(name.into(), json!(steps as f64 / secs));
    }

    let mut exp = plat::config::PlatformerExperiment::default();
    exp.explore.trajectories = 300;
    let level = levels::shipped(levels::TRAIN).context("the shipped training level parses")?;
    let dataset =
        plat::collect::collect_data(&exp, level, 0, &mut |_| {}).map_err(anyhow::Error::msg)?;
    let env = plat::collect::dataset_world(&dataset).map_err(anyhow::Error::msg)?;
    // SAP's scorer on sub-regions and its no-spatial ablation on the whole
    // view, each by burn's autodiff (one core) and by hand (both cores).
    let iterations = 5;
    use sap_models::aggregate::{TrainConfig, Trainer};
    for (kind, prefix) in [
        (data::ViewKind::Regions, "scorer"),
        (data::ViewKind::Whole, "nospatial"),
    ] {
        let agg = data::score_data(&env, &dataset.trajectories, &exp.label, (kind, exp.view), 0)
            .map_err(anyhow::Error::msg)?;
        for (trainer, suffix) in [(Trainer::Burn, ""), (Trainer::Hand, "_by_hand")] {
            let cfg = TrainConfig {
                iterations,
                log_every: iterations,
                trainer,
                ..exp.scorer.clone()
            };
            let secs = median_seconds(repeats.min(3), || {
                std::hint::black_box(
                    fit::train_score_cnn(&agg, &exp.score_net(kind), &cfg, 0, &mut |_, _| {}).ok(),
                );
            });
            figures.insert(
                format!("{prefix}_train_trajectory_batches_per_s{suffix}"),
                json!(iterations as f64 / secs),
            );
        }
    }
    // Behaviour cloning, RUDDER and DARLA (each burn on one core): their
    // configs' batches, steps per second.
    let clones = data::clone_data(&env, &dataset.trajectories, 5000, 0);
    let supervised = |base: &sap_models::supervised::SupervisedConfig, iterations: usize| {
        sap_models::supervised::SupervisedConfig {
            iterations,
            log_every: iterations,
            ..base.clone()
        }
    };
    let cfg = supervised(&exp.bc, 20);
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(fit::train_clone(&clones, &cfg, 0, &mut |_, _| {}).ok());
    });
    figures.insert("bc_train_steps_per_s".into(), json!(20.0 / secs));
    let sequences = data::rudder_data(&env, &dataset.trajectories, &exp.rudder_net, 300);
    let cfg = supervised(&exp.rudder, 5);
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(
            plat::rudder::train_rudder(&sequences, &exp.rudder_net, &cfg, 0, &mut |_, _| {}).ok(),
        );
    });
    figures.insert("rudder_train_steps_per_s".into(), json!(5.0 / secs));
    let loops = [
        supervised(&exp.darla_dae, 10),
        supervised(&exp.darla_vae, 10),
        supervised(&exp.darla_bc, 10),
    ];
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(
            plat::darla::train_darla(
                &clones,
                &exp.darla_net,
                [&loops[0], &loops[1], &loops[2]],
                0,
                &mut |_, _| {},
            )
            .ok(),
        );
    });
    figures.insert("darla_train_steps_per_s".into(), json!(30.0 / secs));
    let examples = data::dynamics_data(
        &env,
        &dataset.trajectories,
        (&exp.dynamics_net, &exp.dynamics_data),
        5000,
        0,
    )
    .map_err(anyhow::Error::msg)?;
    let iterations = 200;
    let cfg = sap_models::supervised::SupervisedConfig {
        iterations,
        log_every: iterations,
        ..exp.dynamics.clone()
    };
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(
            fit::train_dynamics(&examples, &exp.dynamics_net, &cfg, 0, &mut |_, _| {}).ok(),
        );
    });
    figures.insert(
        "dynamics_train_steps_per_s".into(),
        json!(iterations as f64 / secs),
    );

    // PPO with RND: environment steps per second of training (rollouts and
    // updates) at `[ppo]`'s defaults, over four updates.
    let level = levels::shipped(levels::TRAIN).context("the shipped training level parses")?;
    let mut rl = exp.clone();
    rl.ppo.steps = 4 * rl.ppo.batch() as u64;
    rl.ppo.norm_init_steps = 0;
    let secs = median_seconds(repeats.min(3), || {
        std::hint::black_box(plat::rl::train_rl(&rl, &level, 0, &mut |_| {}).ok());
    });
    figures.insert(
        "ppo_train_env_steps_per_s".into(),
        json!(rl.ppo.steps as f64 / secs),
    );
    Ok(())
}

/// Runs the gridworld figures with the shipped SAP weights and writes `out/bench.json`.
/// The NES backend's figures, when a ROM is given: frames per second of
/// the raw frames (the parity test's input, restarting at each death) and
/// agent steps per second with observations; beside them, when `python`
/// has gym-super-mario-bros, its rate on the same frames (one timed run).
fn nes_figures(
    rom: &Path,
    python: Option<&str>,
    figures: &mut Map<String, Value>,
    repeats: usize,
) -> Result<()> {
    use sap_envs::nes::{Draw, NesConfig, NesMario, Rom, Stage, jumping_run, run_frames};
    let rom = Rom::read(rom)?;
    let stage = Stage::parse("smb-1-1")?;
    let frames = jumping_run(3000);
    for (name, draw) in [
        ("nes_frames_per_s", Draw::Off),
        ("nes_drawn_frames_per_s", Draw::On),
    ] {
        let mut rates = vec![];
        for _ in 0..repeats.max(1) {
            rates.push(run_frames(&rom, stage, &frames, draw)?.1);
        }
        rates.sort_by(f64::total_cmp);
        figures.insert(name.into(), json!(rates[rates.len() / 2]));
    }
    // tetanes-core (the cycle-accurate reference our console is checked
    // against, the backend before it) on the same frames, in the same run.
    let mut reference = super::nes::Tetanes::boot(&rom, stage)?;
    let start = reference.save()?;
    let t = Instant::now();
    for &b in &frames {
        if sap_envs::nes::gym_step(&mut reference, b, Draw::On)? {
            reference.restore(&start)?;
        }
    }
    figures.insert(
        "tetanes_frames_per_s".into(),
        json!(frames.len() as f64 / t.elapsed().as_secs_f64()),
    );
    let mut env = NesMario::new(&rom, stage, NesConfig::default())?;
    figures.insert(
        "nes_obs_steps_per_s".into(),
        json!(env_steps_per_s(&mut env, 1000, true, repeats)),
    );
    // Planning through the emulator as `sap eval` runs `mbhp-perfect`: MBHP's
    // prior over 128 sequences of 10 agent steps, the emulator stepping them
    // (without pictures, on both cores), from a state 25 steps (walking right)
    // into 1-1, where the emulator's time is all there is.
    let (_, _) = env.reset(0);
    for _ in 0..25 {
        env.step(1)?;
    }
    let state = env.state().cloned().context("reset gives a state")?;
    let mut mpc = PlatformerMpc::new(
        sap_models::platformer::config::mario_plan(),
        &ScoreSource::Prior,
        &DynamicsSource::Perfect(PerfectFrames::Frozen),
        &env,
    )?;
    let mut rng = seed::rng(0);
    let secs = median_seconds(repeats.max(1), || {
        std::hint::black_box(mpc.decide(&env, &state, &mut rng));
    });
    figures.insert("nes_perfect_decision_ms".into(), json!(secs * 1e3));
    if let Some(py) = python {
        let (_, fps) = super::nes::gym_trace(py, stage, &frames)?;
        figures.insert("gym_super_mario_bros_frames_per_s".into(), json!(fps));
    }
    Ok(())
}

/// Where the NES figures come from: the ROM and, optionally, a Python with
/// gym-super-mario-bros to time beside it.
#[derive(Debug, Clone, Default)]
pub struct NesBench {
    pub rom: Option<std::path::PathBuf>,
    pub python: Option<String>,
}

/// The groups of figures `sap bench --only` picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Group {
    /// The gridworld's world, planner and scorer training.
    Gridworld,
    /// The Mario-like world and planning with its networks.
    Platformer,
    /// Every trainer of the Mario networks.
    Training,
    /// The NES backend: frames, agent steps, planning through the emulator.
    Nes,
}

pub fn run(
    out: &Path,
    models: &GridModels,
    repeats: usize,
    nes: &NesBench,
    only: &[Group],
) -> Result<Value> {
    let wanted = |g: Group| only.is_empty() || only.contains(&g);
    let mut figures = Map::new();
    if wanted(Group::Gridworld) {
        gridworld_figures(models, &mut figures, repeats)?;
    }
    if wanted(Group::Platformer) {
        // The platformer on the shipped training level (a full-length layout).
        let level = levels::shipped(levels::TRAIN).context("the shipped training level parses")?;
        let mut platformer =
            Platformer::new(level, PlatformerConfig::default()).map_err(anyhow::Error::msg)?;
        step_figures("platformer", &mut platformer, &mut figures, repeats);

        mario_planning(&mut platformer, &mut figures, repeats)?;
    }
    if wanted(Group::Training) {
        mario_training(&mut figures, repeats)?;
    }
    if wanted(Group::Nes) {
        match &nes.rom {
            Some(rom) => nes_figures(rom, nes.python.as_deref(), &mut figures, repeats)?,
            None => {
                figures.insert(
                    "nes_frames_per_s".into(),
                    json!("not run: give --rom or SAP_SMB_ROM"),
                );
            }
        }
    }
    figures.insert("machine".into(), machine());
    let report = Value::Object(figures);
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create output folder", out.display()))?;
    let path = out.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(report)
}

/// A world's steps per second without and with its observations.
fn step_figures<E: Env>(
    world: &str,
    env: &mut E,
    figures: &mut Map<String, Value>,
    repeats: usize,
) {
    figures.insert(
        format!("{world}_steps_per_s"),
        json!(env_steps_per_s(env, 200_000, false, repeats)),
    );
    figures.insert(
        format!("{world}_obs_steps_per_s"),
        json!(env_steps_per_s(env, 20_000, true, repeats)),
    );
}

/// The gridworld's figures: the world with and without observations, one
/// SAP decision through the world itself and scorer training.
fn gridworld_figures(
    models: &GridModels,
    figures: &mut Map<String, Value>,
    repeats: usize,
) -> Result<()> {
    let exp = GridworldExperiment::default();
    let mut env = exp.world(LayoutId::Train).map_err(anyhow::Error::msg)?;
    step_figures("gridworld", &mut env, figures, repeats);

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
        ..exp.scorer.clone()
    };
    let secs = median_seconds(repeats, || {
        std::hint::black_box(train_scorer(&views, &exp.scorer_net, &cfg, 0, &mut |_, _| {}).ok());
    });
    figures.insert(
        "gridworld_scorer_train_steps_per_s".into(),
        json!(iterations as f64 / secs),
    );
    Ok(())
}

/// `sap bench`: every figure, on the shipped weights, into `out/bench.json`.
pub fn command(out: &Path, repeats: usize, nes: &NesBench, only: &[Group]) -> Result<()> {
    if !(1..=MAX_REPEATS).contains(&repeats) {
        bail!("--repeats {repeats} is outside 1..={MAX_REPEATS}");
    }
    let exp = GridworldExperiment::default();
    let models = GridModels::load(
        &WeightSource::Shipped(sap_models::gridworld::ENV),
        &exp,
        true,
    )?;
    let out = create_out(out)?;
    let report = run(&out, &models, repeats, nes, only)?;
    info!(%report, "bench");
    super::gridworld::record(&out, "bench", 0, &exp, report)
}
