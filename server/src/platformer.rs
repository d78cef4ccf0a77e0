//! `sap collect --env platformer` and `sap play`: the Mario-like world's commands.

use crate::args::{CollectPolicy, World};
use crate::args::{Common, DATA_FILE, bar, data_path, read_level};
use crate::report;
use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Context as _, Result, bail};
use sap_datasets::Dataset;
use sap_datasets::levels;
use sap_envs::level::Level;
use sap_envs::nes::{NesStep, Rom, Stage};
use sap_envs::platformer::PlatformerState;
use sap_envs::platformer::{Platformer, Status, buttons};
use sap_models::platformer as plat;
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::data::NesSteps;
use sap_models::platformer::experiment::{
    ENSEMBLE, Models, PRIVILEGED_BC, Worlds, default_nets, train_models, train_models_in,
};
use sap_models::shard::{Shape, Shard, assemble};
use sap_models::weights::WeightSource;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use tracing::info;

/// Most frames `sap play` runs.
pub const MAX_PLAY_FRAMES: u64 = 1_000_000;

pub(crate) fn experiment(config: &[PathBuf]) -> Result<PlatformerExperiment> {
    let exp: PlatformerExperiment = read_config(config)?;
    exp.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", crate::run::config_name(config)))?;
    Ok(exp)
}

/// A layout file, with the parser's `FILE:LINE:COL` problems as the error.
pub fn load_level(path: &Path) -> Result<Level> {
    read_level(path, None).map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))
}

/// The one `--level` of a command, or the shipped training level.
fn training_level(levels_given: &[PathBuf]) -> Result<Level> {
    match levels_given {
        [] => levels::shipped(levels::TRAIN)
            .ok_or_else(|| anyhow::anyhow!("the shipped training level does not parse")),
        [one] => load_level(one),
        _ => bail!(
            "give one --level to collect on (got {})",
            levels_given.len()
        ),
    }
}

pub fn collect(common: &Common, policy: CollectPolicy, models: Option<&Path>) -> Result<()> {
    let exp = experiment(&common.config)?;
    let level = training_level(&common.level)?;
    let agent = match (policy, models) {
        (CollectPolicy::Rnd, Some(dir)) => {
            let m = Models::load(&WeightSource::Dir(dir.to_path_buf()), plat::ENV)
                .map_err(anyhow::Error::msg)?;
            let agent = m.rl.ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: no `{}` network (`sap rl`)",
                    dir.display(),
                    plat::rl::RL
                )
            })?;
            // The paper's explorer collects in the level it was trained in.
            if agent.level != level.name {
                bail!(
                    "{}: the agent was trained in `{}`, not `{}` (collect with --level {})",
                    dir.display(),
                    agent.level,
                    level.name,
                    agent.level
                );
            }
            Some(agent)
        }
        (CollectPolicy::Rnd, None) => bail!("--policy rnd needs --models (a `sap rl` output)"),
        (_, Some(_)) => bail!("--models is for --policy rnd"),
        _ => None,
    };
    let out = create_out(&common.out)?;
    let pb = bar(exp.explore.trajectories as u64, "collect");
    let mut progress = |i: usize| pb.set_position(i as u64);
    // `agent` is there exactly for `--policy rnd` (checked above).
    let data = match (&agent, policy) {
        (Some(a), _) => plat::collect::rnd_data(&exp, level, common.seed, a, &mut progress),
        (None, CollectPolicy::Privileged) => {
            plat::collect::privileged_data(&exp, level, common.seed, &mut progress)
        }
        (None, _) => plat::collect::collect_data(&exp, level, common.seed, &mut progress),
    }
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    write_collection(common, &exp, &out, &data, |s| {
        s.world.status == Status::Flag
    })
}

/// `sap rl`: PPO with RND in the training level; writes its checkpoint
/// (`ppo-rnd`, the learning curve in its report) and the run record.
pub fn rl(common: &Common) -> Result<()> {
    let exp = experiment(&common.config)?;
    let level = training_level(&common.level)?;
    let out = create_out(&common.out)?;
    let pb = bar(exp.ppo.steps, "ppo");
    let mut progress = |l: &plat::ppo::PpoLog| {
        pb.set_position(l.steps);
        info!(
            steps = l.steps,
            episodes = l.episodes,
            distance = l.episode_return,
            intrinsic = l.intrinsic,
            entropy = l.entropy,
            seconds = l.seconds,
            "ppo"
        );
    };
    let c =
        plat::rl::train_rl(&exp, &level, common.seed, &mut progress).map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    c.save(&out).map_err(anyhow::Error::msg)?;
    let mut metrics = c.report.clone();
    if let Some(o) = metrics.as_object_mut() {
        let last = o
            .get("curve")
            .and_then(|v| v.as_array())
            .and_then(|a| a.last())
            .cloned();
        o.remove("curve");
        o.insert("last".into(), last.unwrap_or_default());
    }
    info!(report = %metrics, "trained");
    write_run(
        &out,
        &RunRecord {
            command: "rl",
            env: plat::ENV,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics,
        },
    )
}

/// Writes a Mario backend's exploration data into `out` with its run record
/// (trajectories, steps, mean distance, deaths, flags, file size); `flag`
/// tells whether a trajectory's last state is at the flag.
pub(crate) fn write_collection<S: serde::Serialize + serde::de::DeserializeOwned>(
    common: &Common,
    exp: &PlatformerExperiment,
    out: &Path,
    data: &Dataset<S>,
    flag: impl Fn(&S) -> bool,
) -> Result<()> {
    let path = out.join(DATA_FILE);
    data.write(&path)?;
    let t = &data.trajectories;
    let distances: Vec<f32> = t.iter().map(|t| t.terminal_reward).collect();
    let flags = t
        .iter()
        .filter(|t| t.states.last().is_some_and(&flag))
        .count();
    let metrics = json!({
        "level": data.header.level,
        "trajectories": t.len(),
        "steps": t.iter().map(|t| t.len()).sum::<usize>(),
        "mean_distance": sap_models::eval::summarise(&distances).mean,
        "deaths": t.iter().filter(|t| t.terminated).count() - flags,
        "flags": flags,
        "file_bytes": std::fs::metadata(&path).map_or(0, |m| m.len()),
    });
    info!(%metrics, path = %path.display(), "collected");
    write_run(
        out,
        &RunRecord {
            command: "collect",
            env: &data.header.env,
            seed: common.seed,
            git_revision: git_revision(),
            config: exp,
            metrics,
        },
    )
}

/// The learning curves `sap train` writes as it goes: one JSON line per log point.
pub const CURVES: &str = "curves.jsonl";

pub fn train(common: &Common, data: &Path, nets: Option<Vec<String>>) -> Result<()> {
    let exp = experiment(&common.config)?;
    if !common.level.is_empty() {
        bail!("--level is not used by `sap train`: the data's header holds its level");
    }
    let path = data_path(data);
    let env = env_name(common.env);
    // Read before the output folder exists, so a bad --data leaves nothing behind.
    let dataset = if common.env == World::Nes {
        Stored::Nes(Dataset::read(&path, env)?)
    } else {
        Stored::Engine(Dataset::read(&path, env)?)
    };
    let header = match &dataset {
        Stored::Nes(d) => &d.header,
        Stored::Engine(d) => &d.header,
    };
    let nets = nets.unwrap_or_else(|| default_nets(header));
    let out = create_out(&common.out)?;
    // One bar per network (two train at a time), and every log point as a
    // line of `curves.jsonl` as it comes, so a killed run keeps its curves.
    let bars = indicatif::MultiProgress::new();
    let mut shown: Vec<(String, indicatif::ProgressBar)> = vec![];
    let curves_path = out.join(CURVES);
    let mut curves = std::fs::File::create(&curves_path)
        .with_context(|| format!("{}: cannot write", curves_path.display()))?;
    let started = std::time::Instant::now();
    let mut warned = false;
    let mut progress = |net: &str, i: usize, total: usize, loss: f32| {
        let line = json!({
            "net": net,
            "iteration": i,
            "total": total,
            "loss": loss,
            "seconds": started.elapsed().as_secs_f64(),
        });
        if let Err(e) = writeln!(curves, "{line}")
            && !std::mem::replace(&mut warned, true)
        {
            tracing::warn!(path = %curves_path.display(), "learning curves not written: {e}");
        }
        let pb = match shown.iter().position(|(n, _)| n == net) {
            Some(k) => &shown[k].1,
            None => {
                shown.push((net.to_string(), bars.add(bar(total as u64, net))));
                &shown[shown.len() - 1].1
            }
        };
        pb.set_position(i as u64);
        if i == total {
            pb.finish_and_clear();
            info!(net, loss, "trained");
        }
    };
    let models = match &dataset {
        Stored::Nes(d) => train_models_in(&exp, &NesSteps, d, &nets, common.seed, &mut progress),
        Stored::Engine(d) => train_models(&exp, d, &nets, common.seed, &mut progress),
    }
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    models.save(&out).map_err(anyhow::Error::msg)?;
    let mut metrics = serde_json::Map::new();
    for (n, r) in [
        ("sap", models.sap.as_ref().map(|c| &c.report)),
        (
            "sap-nospatial",
            models.sap_nospatial.as_ref().map(|c| &c.report),
        ),
        ("dynamics", models.dynamics.as_ref().map(|c| &c.report)),
        ("bc", models.bc.as_ref().map(|c| &c.report)),
        (
            PRIVILEGED_BC,
            models.bc_privileged.as_ref().map(|c| &c.report),
        ),
        ("rudder", models.rudder.as_ref().map(|c| &c.report)),
        ("darla", models.darla.as_ref().map(|c| &c.report)),
        (ENSEMBLE, models.sap_ensemble.as_ref().map(|c| &c.report)),
    ] {
        if let Some(r) = r {
            let mut r = r.clone();
            // The ensemble's report is one per member.
            let each = match r.as_array_mut() {
                Some(members) => members.iter_mut().collect(),
                None => vec![&mut r],
            };
            for m in each {
                if let Some(o) = m.as_object_mut() {
                    o.remove("curve");
                }
            }
            info!(net = n, report = %r, "trained");
            metrics.insert(n.into(), r);
        }
    }
    write_run(
        &out,
        &RunRecord {
            command: "train",
            env,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics: serde_json::Value::Object(metrics),
        },
    )
}

pub fn eval(
    common: &Common,
    models_dirs: &[std::path::PathBuf],
    methods: Option<Vec<String>>,
    episodes: Option<usize>,
    shard: Option<Shard>,
) -> Result<()> {
    let mut exp = experiment(&common.config)?;
    if let Some(m) = methods {
        exp.eval.methods = m;
    }
    if let Some(n) = episodes {
        exp.eval.episodes = n;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let nes = common.env == World::Nes;
    let env = env_name(common.env);
    let (models, labels) = models_of(common, models_dirs)?;
    let train_level = models.train_level();
    // Levels (and the ROM) are read before the output folder exists.
    let targets = targets(common)?;
    let out = create_out(&common.out)?;
    let pb = bar(0, "eval");
    let mut progress = |m: &str, l: &str, _| {
        pb.inc(1);
        pb.set_message(format!("{m} {l}"));
    };
    let rows = |levels: usize| (levels * exp.eval.methods.len()) as u64;
    let whole = shard.unwrap_or(Shard::WHOLE);
    let (shape, results) = match &targets {
        Targets::Nes(names, stages, rom) => {
            pb.set_length(rows(names.len()));
            let make = |l: usize| plat::collect::nes_world(&exp, rom, stages[l]);
            let worlds = Worlds {
                env,
                names,
                make: &make,
            };
            cells(
                &exp,
                &models,
                &worlds,
                &train_level,
                (common.seed, whole),
                &mut progress,
            )
        }
        Targets::Engine(levels) => {
            pb.set_length(rows(levels.len()));
            let names: Vec<String> = levels.iter().map(|l| l.name.clone()).collect();
            let make = |l: usize| exp.world(levels[l].clone());
            let worlds = Worlds {
                env,
                names: &names,
                make: &make,
            };
            cells(
                &exp,
                &models,
                &worlds,
                &train_level,
                (common.seed, whole),
                &mut progress,
            )
        }
    }
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `{env}`, seed {}, models: {} (trained on `{train_level}`). Metric: distance \
         (x_pos at the episode's end minus at its start), {} episodes per row, sticky actions p = {}. \
         The run's config is in `config.toml` beside this report.",
        common.seed, labels, exp.eval.episodes, exp.env.sticky
    );
    let title = if nes {
        "Super Mario Bros (NES) evaluation"
    } else {
        "Platformer evaluation"
    };
    if let Some(shard) = shard {
        return report::write_shard(
            &out,
            (shard, shape, &results),
            (env, common.seed, &exp),
            (models_dirs, title, notes),
        );
    }
    let report = assemble(&shape, &results);
    report::write_report(&out, &report, title, &notes)?;
    for r in &report.rows {
        info!(method = %r.method, level = %r.level, mean = r.mean, ci95_low = r.ci95_low, ci95_high = r.ci95_high, "result");
    }
    write_run(
        &out,
        &RunRecord {
            command: "eval",
            env,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics: json!({ "models": labels, "rows": report.rows.len() }),
        },
    )
}

/// The cells `shard` takes of an evaluation of `worlds` (with the whole
/// run's seeds), and the evaluation's shape.
fn cells<E: sap_envs::MarioWorld + sap_datasets::platformer::Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    worlds: &Worlds<E>,
    train_level: &str,
    (seed, shard): (u64, Shard),
    progress: &mut (dyn FnMut(&str, &str, usize) + Send),
) -> sap_models::error::Result<(Shape, Vec<Vec<Vec<f32>>>)> {
    let shape = plat::experiment::eval_shape(exp, worlds, train_level)?;
    let results = plat::experiment::evaluate_shard(exp, models, worlds, seed, shard, progress)?;
    Ok((shape, results))
}

/// The networks of `--models` (folders trained together or apart; the
/// shipped weights when none is given, except on the NES) and their label.
pub(crate) fn models_of(common: &Common, dirs: &[PathBuf]) -> Result<(Models, String)> {
    let sources: Vec<WeightSource> = match dirs {
        [] if common.env == World::Nes => {
            bail!("--env nes: give --models (a `sap train --env nes` output)")
        }
        [] => vec![WeightSource::Shipped(plat::ENV)],
        dirs => dirs.iter().map(|d| WeightSource::Dir(d.clone())).collect(),
    };
    let labels = sources
        .iter()
        .map(|s| s.label())
        .collect::<Vec<_>>()
        .join(" + ");
    let models = Models::load_all(&sources, env_name(common.env)).map_err(anyhow::Error::msg)?;
    Ok((models, labels))
}

/// The `--level`s of an evaluation or a probe, read (with the ROM) before
/// anything is written.
pub(crate) fn targets(common: &Common) -> Result<Targets> {
    if common.env != World::Nes {
        return Ok(Targets::Engine(eval_levels(&common.level)?));
    }
    let names: Vec<String> = if common.level.is_empty() {
        vec!["smb-1-1".into(), "smb-2-1".into()]
    } else {
        common
            .level
            .iter()
            .map(|p| p.to_string_lossy().into_owned())
            .collect()
    };
    let stages = names
        .iter()
        .map(|n| Stage::parse(n))
        .collect::<Result<_, _>>()?;
    let rom = crate::rom::RomSearch::run(common.rom.as_deref()).rom()?;
    Ok(Targets::Nes(names, stages, rom))
}

/// The levels of an evaluation: layouts of our engine, or stages of the real game with its ROM.
pub(crate) enum Targets {
    Engine(Vec<Level>),
    Nes(Vec<String>, Vec<Stage>, Rom),
}

/// Exploration data of either Mario backend.
enum Stored {
    Engine(Dataset<PlatformerState>),
    Nes(Dataset<NesStep>),
}

/// The name reports and checkpoints give a Mario backend.
pub(crate) fn env_name(world: World) -> &'static str {
    if world == World::Nes {
        plat::NES_ENV
    } else {
        plat::ENV
    }
}

/// The `--level` layouts of `sap eval`, or the shipped levels.
fn eval_levels(given: &[PathBuf]) -> Result<Vec<Level>> {
    Ok(if given.is_empty() {
        levels::SHIPPED
            .iter()
            .filter_map(|(n, _)| levels::shipped(n))
            .collect()
    } else {
        given.iter().map(|p| load_level(p)).collect::<Result<_>>()?
    })
}

/// Frames shown per level by `sap reconstruct`, and frames its errors average over.
const SHOWN: usize = 6;
const MEASURED: usize = 400;

/// DARLA's autoencoders on exploration frames of each level: writes
/// `reconstructions.png` (per level a row: each shown frame, its DAE and its
/// VAE reconstruction) and `reconstructions.json` (mean squared pixel error
/// of each autoencoder per level).
pub fn reconstruct(common: &Common, models_dir: &Path) -> Result<()> {
    use sap_models::platformer::darla::{FrozenDarla, PIXELS};
    use sap_models::platformer::data::{WHOLE, WHOLE_DIM, clone_data};
    let mut exp = experiment(&common.config)?;
    let models = Models::load(&WeightSource::Dir(models_dir.to_path_buf()), plat::ENV)
        .map_err(anyhow::Error::msg)?;
    let darla = models
        .darla
        .ok_or_else(|| anyhow::anyhow!("{}: no `darla` checkpoint", models_dir.display()))?;
    let net = FrozenDarla::new(&darla.params).map_err(anyhow::Error::msg)?;
    let levels = eval_levels(&common.level)?;
    let out = create_out(&common.out)?;
    exp.explore.trajectories = 8;
    let scale = 3u32;
    let side = WHOLE as u32 * scale;
    let mut sheet = image::GrayImage::new(side * 3 * SHOWN as u32, side * levels.len() as u32);
    let mut errors = serde_json::Map::new();
    for (row, level) in levels.iter().enumerate() {
        let name = level.name.clone();
        let data = plat::collect::collect_data(&exp, level.clone(), common.seed, &mut |_| {})
            .map_err(anyhow::Error::msg)?;
        let env = plat::collect::dataset_world(&data).map_err(anyhow::Error::msg)?;
        let views = clone_data(&env, &data.trajectories, MEASURED, common.seed).views;
        let frames: Vec<f32> = views
            .chunks(WHOLE_DIM)
            .flat_map(|v| {
                v[WHOLE_DIM - PIXELS..]
                    .iter()
                    .map(|&b| f32::from(b) / 255.0)
            })
            .collect();
        let [dae, vae] = net
            .reconstruct_frames(&frames)
            .map_err(anyhow::Error::msg)?;
        let mse = |r: &[f32]| {
            r.iter()
                .zip(&frames)
                .map(|(a, b)| f64::from(a - b).powi(2))
                .sum::<f64>()
                / frames.len().max(1) as f64
        };
        errors.insert(
            name,
            json!({"frames": frames.len() / PIXELS, "dae_pixel_mse": mse(&dae), "vae_pixel_mse": mse(&vae)}),
        );
        let n = frames.len() / PIXELS;
        for k in 0..SHOWN.min(n) {
            // Evenly through the drawn frames.
            let f = k * n / SHOWN;
            for (col, img) in [&frames, &dae, &vae].into_iter().enumerate() {
                let pixels = &img[f * PIXELS..(f + 1) * PIXELS];
                let x0 = (k * 3 + col) as u32 * side;
                for (i, &v) in pixels.iter().enumerate() {
                    let g = image::Luma([(v.clamp(0.0, 1.0) * 255.0).round() as u8]);
                    let (x, y) = ((i % WHOLE) as u32 * scale, (i / WHOLE) as u32 * scale);
                    for dy in 0..scale {
                        for dx in 0..scale {
                            sheet.put_pixel(x0 + x + dx, row as u32 * side + y + dy, g);
                        }
                    }
                }
            }
        }
    }
    let png = out.join("reconstructions.png");
    sheet
        .save(&png)
        .with_context(|| format!("{}: cannot write", png.display()))?;
    let text = serde_json::to_string_pretty(&errors)? + "\n";
    std::fs::write(out.join("reconstructions.json"), text)
        .with_context(|| format!("{}: cannot write reconstructions.json", out.display()))?;
    info!(out = %out.display(), "reconstructed");
    Ok(())
}

/// The training level and the unseen ones of `sap reproduce` (VGLC Processed names).
pub const REPRODUCE_TRAIN: &str = "mario-1-1";
pub const REPRODUCE_TEST: [&str; 5] = [
    "mario-2-1",
    "mario-3-1",
    "mario-4-1",
    "mario-5-1",
    "mario-6-1",
];
/// The planning-horizon ablation: its methods and levels (the paper's table).
pub const HORIZON_METHODS: [&str; 6] = ["sap-h8", "sap", "sap-h12", "mbhp-h8", "mbhp", "mbhp-h12"];
pub const HORIZON_LEVELS: [&str; 2] = ["mario-1-1", "mario-2-1"];

pub fn reproduce(
    common: &Common,
    levels_dir: Option<&Path>,
    episodes: Option<usize>,
) -> Result<()> {
    if common.env != World::Platformer {
        bail!("`sap reproduce` runs the platformer experiment; use --env platformer");
    }
    if !common.level.is_empty() {
        bail!("--level is not used by `sap reproduce`: its levels are fixed (see the README)");
    }
    // A name is read from the shipped copies (see `args::read_level`).
    let file = |n: &str| match levels_dir {
        Some(dir) => dir.join("vglc/Processed").join(format!("{n}.txt")),
        None => PathBuf::from(n),
    };
    if let Some(dir) = levels_dir {
        for n in std::iter::once(REPRODUCE_TRAIN).chain(REPRODUCE_TEST) {
            if !file(n).is_file() {
                bail!(
                    "{}: not found in --levels {}",
                    file(n).display(),
                    dir.display()
                );
            }
        }
    }
    let out = create_out(&common.out)?;
    let step = |dir: &str, level: Vec<PathBuf>| Common {
        env: common.env,
        config: common.config.clone(),
        seed: common.seed,
        out: out.join(dir),
        level,
        rom: None,
    };
    info!("collecting on {REPRODUCE_TRAIN}");
    collect(
        &step("data", vec![file(REPRODUCE_TRAIN)]),
        CollectPolicy::Explore,
        None,
    )?;
    info!("training");
    train(&step("models", vec![]), &out.join("data"), None)?;
    let models = [out.join("models")];
    let all: Vec<PathBuf> = std::iter::once(REPRODUCE_TRAIN)
        .chain(REPRODUCE_TEST)
        .map(file)
        .collect();
    info!("evaluating");
    eval(&step("eval", all), &models, None, episodes, None)?;
    info!("planning horizons");
    eval(
        &step("horizons", HORIZON_LEVELS.map(file).to_vec()),
        &models,
        Some(HORIZON_METHODS.map(String::from).to_vec()),
        episodes,
        None,
    )?;
    let grids = object_grids(&WeightSource::Dir(out.join("models")), "sap")?;
    std::fs::write(
        out.join("objects.json"),
        serde_json::to_string_pretty(&grids)? + "\n",
    )
    .with_context(|| format!("{}: cannot write objects.json", out.display()))?;
    info!(out = %out.display(), "reproduced");
    Ok(())
}

/// Prints the object grids of a trained scorer as one JSON object: per
/// object, the scores `[action][position]` (positions as
/// `sap_models::platformer::visual::AROUND`) and the lowest position of "right".
pub fn objects(models_dir: Option<&Path>, net: &str) -> Result<()> {
    let dir = WeightSource::or_shipped(models_dir, plat::ENV);
    println!(
        "{}",
        serde_json::to_string_pretty(&object_grids(&dir, net)?)?
    );
    Ok(())
}

fn object_grids(dir: &WeightSource, net: &str) -> Result<serde_json::Value> {
    use sap_models::platformer::visual::{AROUND, Object, ObjectGrid};
    let models = Models::load(dir, plat::ENV).map_err(anyhow::Error::msg)?;
    let params = match net {
        "sap" => models.sap,
        "sap-nospatial" => models.sap_nospatial,
        other => bail!("--net {other}: expected sap or sap-nospatial"),
    }
    .map(|c| c.params)
    .ok_or_else(|| anyhow::anyhow!("{}: no `{net}` checkpoint", dir.label()))?;
    let mut out = serde_json::Map::new();
    for o in Object::ALL {
        let g = ObjectGrid::new(&params, o).map_err(anyhow::Error::msg)?;
        let right = 1;
        out.insert(
            o.name().into(),
            json!({
                "scores": g.scores,
                "lowest_right": AROUND[g.lowest(right)],
                "agent_left_is_lowest_right": g.lowest(right) == 3,
            }),
        );
    }
    Ok(json!({
        "positions": AROUND,
        "actions": sap_envs::platformer::ACTION_NAMES,
        "objects": out,
    }))
}

/// Parses `A` or `AxN` items, comma-separated: action `A` (0..=4) for `N` frames.
pub fn parse_actions(seq: &str) -> Result<Vec<(usize, u64)>> {
    let mut out = Vec::new();
    let mut total = 0u64;
    for (i, item) in seq.split(',').enumerate() {
        let item = item.trim();
        let (a, n) = item.split_once('x').unwrap_or((item, "1"));
        let bad = || {
            anyhow::anyhow!(
                "--actions item {} `{item}`: expected ACTION or ACTIONxFRAMES",
                i + 1
            )
        };
        let a: usize = a.trim().parse().map_err(|_| bad())?;
        let n: u64 = n.trim().parse().map_err(|_| bad())?;
        if a >= sap_envs::platformer::ACTION_NAMES.len() {
            bail!(
                "--actions item {} `{item}`: action {a} is not one of 0..=4 (NOOP, right, right+A, right+B, right+A+B)",
                i + 1
            );
        }
        total = total.saturating_add(n);
        if total > MAX_PLAY_FRAMES {
            bail!("--actions asks for more than {MAX_PLAY_FRAMES} frames");
        }
        out.push((a, n));
    }
    Ok(out)
}

/// Runs a fixed action sequence frame by frame (no sticky actions) and prints
/// one JSON line per frame: `frame`, `x_pos`, `y_pos`, `status`.
pub fn play(level: &Path, actions: &str, config: &[PathBuf]) -> Result<()> {
    let exp = experiment(config)?;
    let plan = parse_actions(actions)?;
    let env = Platformer::new(load_level(level)?, exp.env).map_err(anyhow::Error::msg)?;
    let mut world = env.start_state(0).world;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut frame = 0u64;
    'run: for (a, n) in plan {
        for _ in 0..n {
            env.frame(&mut world, buttons(a));
            frame += 1;
            let line = json!({
                "frame": frame,
                "x_pos": world.body.x / sap_envs::platformer::SUB,
                "y_pos": env.y_pos(&world),
                "status": world.status.name(),
            });
            writeln!(out, "{line}")?;
            if world.status != Status::Alive {
                break 'run;
            }
        }
    }
    out.flush()?;
    Ok(())
}
