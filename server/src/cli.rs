//! `sap collect | train | eval`, with the common flags of ARCHITECTURE.md.

use crate::run::{RunRecord, create_out, git_revision, read_config, write_run};
use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use sap_datasets::Dataset;
use sap_envs::gridworld::{GridState, Gridworld, LayoutId};
use sap_envs::level;
use sap_models::checkpoint::ScorerCheckpoint;
use sap_models::gridworld::{self as grid, GridworldExperiment, Models};
use sap_models::scorer::ScorerConfig;
use sap_models::weights::WeightSource;
use serde_json::json;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use tracing::{info, warn};

/// File names inside run folders.
pub const DATA_FILE: &str = "trajectories.sapt";
/// Checkpoint names (`NAME.safetensors`, or an older `NAME.json`) in models folders.
pub const SAP_FILE: &str = "sap";
pub const NOSPATIAL_FILE: &str = "sap-nospatial";

#[derive(Debug, Parser)]
#[command(
    name = "sap",
    version = crate::run::VERSION,
    about = "SAP: zero-shot policies from exploration data by spatial-temporal reward decomposition"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum World {
    Gridworld,
    Platformer,
    Reacher,
    /// The real Super Mario Bros on the NES emulator (`--level smb-W-S`, `--rom`).
    Nes,
}

/// Flags every command shares, so scripts drive every world the same way.
#[derive(Debug, Args)]
pub struct Common {
    /// Which world.
    #[arg(long, value_enum, default_value = "gridworld")]
    pub env: World,
    /// TOML experiment config, or a shipped preset (`paper`: the paper's text;
    /// `authors`: the SAP authors' code); repeat to layer them, later ones
    /// winning. Missing sections and fields keep the defaults (`sap config`).
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// Master seed of every random process in the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Level layout file or shipped level name (platformer: `train`, `mario-2-1`,
    /// `mario-multi-5-1`, ...; repeatable), or a stage name such as `smb-2-1`
    /// (`--env nes`). Default: the shipped levels (NES: smb-1-1).
    #[arg(long)]
    pub level: Vec<PathBuf>,
    /// `--env nes`: the Super Mario Bros ROM (default: $SAP_SMB_ROM).
    #[arg(long)]
    pub rom: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Collect exploration trajectories on the training level.
    Collect {
        #[command(flatten)]
        common: Common,
    },
    /// Train SAP and the no-spatial ablation (and, on the platformer, the
    /// dynamics model and behaviour cloning) on collected trajectories.
    Train {
        #[command(flatten)]
        common: Common,
        /// A `sap collect` output folder, or a trajectory file.
        #[arg(long)]
        data: PathBuf,
        /// Comma-separated networks to train (platformer: sap,sap-nospatial,dynamics,bc;
        /// reacher: sap,dynamics,rudder; default: all).
        #[arg(long, value_delimiter = ',')]
        nets: Option<Vec<String>>,
    },
    /// Evaluate methods on the training level and unseen levels; writes report.md and report.json.
    Eval {
        #[command(flatten)]
        common: Common,
        /// A `sap train` output folder; the shipped weights when omitted.
        #[arg(long)]
        models: Option<PathBuf>,
        /// Comma-separated methods (default: the config's).
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
        /// Episodes per method and level.
        #[arg(long)]
        episodes: Option<usize>,
    },
    /// Validate or convert level layouts (VGLC Processed, VGLC Multi-layer, Mario-AI-Framework, canonical).
    Levels {
        #[command(subcommand)]
        command: LevelsCommand,
    },
    /// Run a fixed action sequence in a platformer level, printing one JSON line per frame.
    Play {
        #[arg(long, value_enum, default_value = "platformer")]
        env: World,
        /// The level layout (any format the level parser reads) or a shipped level name.
        #[arg(long)]
        level: PathBuf,
        /// `ACTIONxFRAMES,...`, e.g. `3x60,4x60`: action 3 for 60 frames, then 4 for 60
        /// (0 NOOP, 1 right, 2 right+A, 3 right+B, 4 right+A+B; sticky actions off).
        #[arg(long)]
        actions: String,
        /// TOML config (its [env] section sets the physics); repeat to layer.
        #[arg(long)]
        config: Vec<PathBuf>,
        /// `--env nes`: the Super Mario Bros ROM (default: $SAP_SMB_ROM).
        #[arg(long)]
        rom: Option<PathBuf>,
    },
    /// The paper's Mario experiment on the real layouts: collect and train on
    /// World 1-1, evaluate zero-shot on unseen levels and the planning
    /// horizons; writes DIR/{data,models,eval,horizons} and DIR/objects.json.
    Reproduce {
        #[command(flatten)]
        common: Common,
        /// A folder holding `vglc/Processed/mario-*.txt` to use instead of
        /// the shipped copies of those layouts.
        #[arg(long)]
        levels: Option<PathBuf>,
        /// Episodes per method and level.
        #[arg(long)]
        episodes: Option<usize>,
    },
    /// Score the agent in the 8 positions around objects (koopa, goomba, pipe,
    /// ground, pit edge) with a trained platformer scorer; prints JSON.
    Objects {
        /// A `sap train` output folder; the shipped weights when omitted.
        #[arg(long)]
        models: Option<PathBuf>,
        /// `sap` or `sap-nospatial`.
        #[arg(long, default_value = "sap")]
        net: String,
    },
    /// Start the explorer (the browser UI and its JSON API) on the shipped
    /// weights, or on a `sap train` output; prints the URL.
    Serve {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: String,
        /// Another `Host` name to answer as (repeatable): a loopback server
        /// answers only its own names, against DNS rebinding.
        #[arg(long = "allow-host", value_name = "NAME")]
        allow_hosts: Vec<String>,
        /// Where uploaded layouts are kept (created if missing).
        #[arg(long, default_value = "runs/explorer-data")]
        data: PathBuf,
        /// Platformer networks: a `sap train --env platformer` output folder; the shipped weights when omitted.
        #[arg(long)]
        models: Option<PathBuf>,
        /// Gridworld scorers: a `sap train --env gridworld` output folder (default world); the shipped weights when omitted.
        #[arg(long)]
        gridworld_models: Option<PathBuf>,
        /// Reacher networks: a `sap train --env reacher` output folder (default world); the shipped weights when omitted.
        #[arg(long)]
        reacher_models: Option<PathBuf>,
        /// The real game (world `nes`): the Super Mario Bros ROM (default:
        /// $SAP_SMB_ROM); without one the explorer serves our worlds only.
        #[arg(long)]
        rom: Option<PathBuf>,
        /// Networks for the real game: a `sap train --env nes` output folder
        /// (none are shipped; without it the methods that need none).
        #[arg(long)]
        nes_models: Option<PathBuf>,
    },
    /// Print a world's default config as TOML, each field with its doc comment
    /// (a starting point for `--config`).
    Config {
        #[arg(long, value_enum, default_value = "gridworld")]
        env: World,
    },
    /// Measure speed figures (medians after a warm-up); writes bench.json.
    Bench {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Timed runs per figure.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Super Mario Bros ROM for the NES figures (default: $SAP_SMB_ROM; skipped without one).
        #[arg(long)]
        rom: Option<PathBuf>,
        /// A Python with gym-super-mario-bros 7.4.0, to time it beside the NES backend.
        #[arg(long)]
        gym_python: Option<String>,
    },
}

#[derive(Debug, Subcommand)]
pub enum LevelsCommand {
    /// Check layouts: prints `FILE:LINE:COL: message` per problem; exit 1 if any.
    Check {
        /// The format of every file (detected per file when omitted).
        #[arg(long, value_enum)]
        format: Option<LevelFormat>,
        /// Also search the platformer's movement (enemies removed) for a way to the exit.
        #[arg(long)]
        reachable: bool,
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Draw a whole layout at its start as a PNG (the colour frames the explorer shows).
    Render {
        #[arg(long, value_enum)]
        format: Option<LevelFormat>,
        file: PathBuf,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a layout in the canonical format.
    Canonical {
        #[arg(long, value_enum)]
        format: Option<LevelFormat>,
        file: PathBuf,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LevelFormat {
    Canonical,
    VglcProcessed,
    VglcMultiLayer,
    MarioAi,
}

impl From<LevelFormat> for level::Format {
    fn from(f: LevelFormat) -> Self {
        match f {
            LevelFormat::Canonical => level::Format::Canonical,
            LevelFormat::VglcProcessed => level::Format::VglcProcessed,
            LevelFormat::VglcMultiLayer => level::Format::VglcMultiLayer,
            LevelFormat::MarioAi => level::Format::MarioAi,
        }
    }
}

/// Most timed runs per figure `sap bench` accepts.
pub const MAX_REPEATS: usize = 100;

pub fn main_with(args: impl IntoIterator<Item = OsString>) -> Result<()> {
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            print!("{e}");
            return Ok(());
        }
        Err(e) => {
            // clap's first line, without its own `error: ` (main adds one).
            let text = e.to_string();
            let line = text.lines().next().unwrap_or("invalid arguments");
            bail!("{}", line.strip_prefix("error: ").unwrap_or(line))
        }
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,tetanes_core=warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    match cli.command {
        Command::Collect { common } => match common.env {
            World::Gridworld => collect(&common),
            World::Platformer => crate::platformer::collect(&common),
            World::Reacher => crate::reacher::collect(&common),
            World::Nes => crate::nes::collect(&common),
        },
        Command::Train { common, data, nets } if common.env == World::Reacher => {
            crate::reacher::train(&common, &data, nets)
        }
        Command::Eval {
            common,
            models,
            methods,
            episodes,
        } if common.env == World::Reacher => {
            crate::reacher::eval(&common, models.as_deref(), methods, episodes)
        }
        Command::Train { common, data, nets }
            if matches!(common.env, World::Platformer | World::Nes) =>
        {
            crate::platformer::train(&common, &data, nets)
        }
        Command::Eval {
            common,
            models,
            methods,
            episodes,
        } if matches!(common.env, World::Platformer | World::Nes) => {
            crate::platformer::eval(&common, models.as_deref(), methods, episodes)
        }
        Command::Play {
            env: World::Gridworld | World::Reacher,
            ..
        } => {
            bail!("`sap play` runs the platformer; use --env platformer")
        }
        Command::Play {
            env: World::Nes,
            level,
            actions,
            rom,
            ..
        } => crate::nes::play(&level, rom.as_deref(), &actions),
        Command::Play {
            level,
            actions,
            config,
            ..
        } => crate::platformer::play(&level, &actions, &config),
        Command::Train { nets: Some(_), .. } => bail!("--nets is for the platformer"),
        Command::Train { common, data, .. } => train(&common, &data),
        Command::Eval {
            common,
            models,
            methods,
            episodes,
        } => eval(&common, models.as_deref(), methods, episodes),
        Command::Config { env } => {
            print!("{}", crate::config::for_world(env)?);
            Ok(())
        }
        Command::Bench {
            out,
            repeats,
            rom,
            gym_python,
        } => bench(
            &out,
            repeats,
            &crate::bench::NesBench {
                rom: sap_envs::nes::rom_path(rom.as_deref()).ok(),
                python: gym_python,
            },
        ),
        Command::Serve {
            addr,
            allow_hosts,
            data,
            models,
            gridworld_models,
            reacher_models,
            rom,
            nes_models,
        } => serve(
            (&addr, &allow_hosts),
            &data,
            [
                models.as_deref(),
                gridworld_models.as_deref(),
                reacher_models.as_deref(),
            ],
            (rom.as_deref(), nes_models.as_deref()),
        ),
        Command::Reproduce {
            common,
            levels,
            episodes,
        } => crate::platformer::reproduce(&common, levels.as_deref(), episodes),
        Command::Objects { models, net } => crate::platformer::objects(models.as_deref(), &net),
        Command::Levels { command } => levels(command),
    }
}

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
fn record(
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

pub(crate) fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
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
    let data = grid::collect_data(exp, seed, &mut |i| pb.set_position(i as u64))
        .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let path = out.join(DATA_FILE);
    data.write(&path)?;
    info!(path = %path.display(), "wrote trajectories");
    Ok(data)
}

pub(crate) fn data_path(data: &Path) -> PathBuf {
    if data.is_dir() {
        data.join(DATA_FILE)
    } else {
        data.to_path_buf()
    }
}

pub fn train(common: &Common, data: &Path) -> Result<()> {
    let exp = experiment(common)?;
    let path = data_path(data);
    let dataset = Dataset::<GridState>::read(&path, grid::ENV)?;
    let env =
        grid::dataset_world(&dataset).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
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
            ..exp.scorer.clone()
        };
        let method = if spatial { "sap" } else { "sap-nospatial" };
        let pb = bar(exp.train.iterations as u64, method);
        let ckpt = grid::train_method(
            data,
            train_env,
            &scorer,
            &exp.train,
            seed,
            &mut |it, loss| {
                pb.set_position(it as u64);
                pb.set_message(format!("{method} {loss:.4}"));
            },
        )
        .map_err(anyhow::Error::msg)?;
        pb.finish_and_clear();
        let net = ckpt.net();
        let rho_train = grid::spearman(
            &grid::category_scores(&net, train_env),
            train_env.categories().hidden_rewards(),
        );
        let (learned, hidden) = grid::layout_category_scores(&net, &unseen);
        let rho_unseen = grid::spearman(&learned, &hidden);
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

/// The shipped gridworld scorers (compiled in from `models/weights/gridworld`).
pub fn shipped() -> WeightSource {
    WeightSource::Shipped(grid::ENV)
}

/// Loads the checkpoints in `dir` that fit `exp`'s world. With `same_training`,
/// they must also have been trained with `exp`'s scorer and training configs
/// (how shipped weights are matched to a run's config).
pub fn load_models(
    source: &WeightSource,
    exp: &GridworldExperiment,
    same_training: bool,
) -> Result<Models> {
    let mut models = Models::default();
    for file in [SAP_FILE, NOSPATIAL_FILE] {
        let Some(ckpt) = ScorerCheckpoint::read(source, file)? else {
            continue;
        };
        let path = format!("{}/{file}", source.label());
        let env_config: sap_envs::gridworld::GridworldConfig =
            serde_json::from_value(ckpt.env_config.clone())
                .with_context(|| format!("{path}: env_config"))?;
        if ckpt.env != grid::ENV || env_config != exp.env {
            bail!(
                "{}: trained for another world configuration than this run's [env]",
                path
            );
        }
        if same_training && (ckpt.train != exp.train || ckpt.scorer.hidden != exp.scorer.hidden) {
            bail!(
                "{}: trained with another [train] or [scorer] config than this run's",
                path
            );
        }
        let net = ckpt.net();
        if ckpt.scorer.spatial {
            models.sap = Some(net)
        } else {
            models.sap_nospatial = Some(net)
        }
    }
    Ok(models)
}

fn needs(exp: &GridworldExperiment, m: &Models) -> bool {
    exp.eval.methods.iter().any(|x| {
        (x == "sap" && m.sap.is_none()) || (x == "sap-nospatial" && m.sap_nospatial.is_none())
    })
}

pub fn eval(
    common: &Common,
    models_dir: Option<&Path>,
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
    let out = create_out(&common.out)?;
    let (mut models, mut source) = match models_dir {
        Some(dir) => {
            if !dir.is_dir() {
                bail!("{}: no such models folder", dir.display());
            }
            let m = load_models(&WeightSource::Dir(dir.to_path_buf()), &exp, false)?;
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
            let m = load_models(&shipped(), &exp, true).unwrap_or_else(|e| {
                warn!("shipped weights not used: {e:#}");
                Models::default()
            });
            (m, "shipped".to_string())
        }
    };
    if needs(&exp, &models) {
        let train_dir = create_out(&out.join("train"))?;
        info!(dir = %train_dir.display(), "no suitable weights: collecting and training on the fly");
        let data = collect_into(&exp, common.seed, &train_dir)?;
        let env = grid::dataset_world(&data).map_err(anyhow::Error::msg)?;
        let metrics = train_into(&exp, &data, &env, common.seed, &train_dir)?;
        record(&train_dir, "train", common.seed, &exp, metrics)?;
        models = load_models(&WeightSource::Dir(train_dir.clone()), &exp, false)?;
        source = train_dir.display().to_string();
    }
    let layouts = exp.eval.test_layouts + usize::from(exp.eval.train_layout);
    let pb = bar((exp.eval.methods.len() * layouts) as u64, "eval");
    let report = grid::evaluate(&exp, &models, common.seed, &mut |m, l| {
        pb.inc(1);
        pb.set_message(format!("{m} {l}"));
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let notes = format!(
        "World `gridworld`, seed {}, models: {source}. Metric: the episode's return (sum of hidden rewards collected). \
         Rows `all-test` pool the {} unseen layouts. The run's config is in `config.toml` beside this report.",
        common.seed, exp.eval.test_layouts
    );
    report
        .write(&out, "Gridworld evaluation", &notes)
        .with_context(|| format!("{}: cannot write report", out.display()))?;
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

pub fn bench(out: &Path, repeats: usize, nes: &crate::bench::NesBench) -> Result<()> {
    if !(1..=MAX_REPEATS).contains(&repeats) {
        bail!("--repeats {repeats} is outside 1..={MAX_REPEATS}");
    }
    let exp = GridworldExperiment::default();
    let models = load_models(&shipped(), &exp, true)?;
    let out = create_out(out)?;
    let report = crate::bench::run(&out, &models, repeats, nes)?;
    info!(%report, "bench");
    record(&out, "bench", 0, &exp, report)
}

/// Reads and parses one layout; problems come back as `FILE:LINE:COL: message` lines.
/// A layout file, or a shipped layout by name (`train`, `mario-2-1`,
/// `mario-multi-5-1`, ...) where no such file exists; the parser's problems
/// as `FILE:LINE:COL: message` lines.
pub(crate) fn read_level(
    path: &Path,
    format: Option<LevelFormat>,
) -> std::result::Result<level::Level, Vec<String>> {
    if !path.exists()
        && let Some(l) = path.to_str().and_then(sap_datasets::levels::shipped)
    {
        return Ok(l);
    }
    if !path.exists() && path.components().count() == 1 && path.extension().is_none() {
        let known: Vec<_> = sap_datasets::levels::names().collect();
        return Err(vec![format!(
            "{}:1:1: no such file, nor a shipped level (shipped: {})",
            path.display(),
            known.join(", ")
        )]);
    }
    let name = path
        .file_stem()
        .map_or("level".into(), |s| s.to_string_lossy().into_owned());
    let text = std::fs::read(path).map_err(|e| vec![format!("{}:1:1: {e}", path.display())])?;
    let text = String::from_utf8(text).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let before = &e.as_bytes()[..at];
        let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
        let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
        vec![format!("{}:{line}:{col}: not UTF-8 text", path.display())]
    })?;
    level::parse(&text, &name, format.map(Into::into)).map_err(|ps| {
        ps.iter()
            .map(|p| format!("{}:{p}", path.display()))
            .collect()
    })
}

/// Expansions the reachability search may spend on one layout.
const REACH_BUDGET: usize = 200_000;

/// A `FILE:LINE:COL` line when the search finds no way to the layout's exit.
fn unreachable_exit(path: &Path, level: level::Level) -> Option<String> {
    use sap_envs::platformer::{Layout, PlatformerConfig, reach};
    let layout = Layout::new(level);
    let r = reach::exit_reachable(&layout, &PlatformerConfig::default(), REACH_BUDGET);
    (!r.reachable).then(|| {
        format!(
            "{}:1:{}: the exit (column {}) is not reachable: the furthest a search of the \
             movement got is x_pos {} (after {} states)",
            path.display(),
            layout.exit_column + 1,
            layout.exit_column + 1,
            r.best_x,
            r.expanded
        )
    })
}

pub fn levels(command: LevelsCommand) -> Result<()> {
    match command {
        LevelsCommand::Check {
            format,
            reachable,
            files,
        } => {
            let mut bad = 0;
            for f in &files {
                let problems = match read_level(f, format) {
                    Err(lines) => lines,
                    Ok(l) if reachable => unreachable_exit(f, l).into_iter().collect(),
                    Ok(_) => vec![],
                };
                if !problems.is_empty() {
                    bad += 1;
                    for l in problems {
                        println!("{l}");
                    }
                }
            }
            if bad > 0 {
                bail!("{bad} of {} layouts have problems", files.len());
            }
            Ok(())
        }
        LevelsCommand::Render { format, file, out } => {
            let l = read_level(&file, format)
                .map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))?;
            let env = sap_envs::platformer::Platformer::new(l, Default::default())
                .map_err(anyhow::Error::msg)?;
            env.render_level(&env.start_state(0))
                .save(&out)
                .with_context(|| format!("{}: cannot write PNG", out.display()))?;
            Ok(())
        }
        LevelsCommand::Canonical { format, file } => {
            let l = read_level(&file, format)
                .map_err(|lines| anyhow::anyhow!("{}", lines.join("; ")))?;
            print!("{}", l.to_canonical());
            Ok(())
        }
    }
}

/// Loads the worlds and runs the explorer until SIGTERM or Ctrl-C.
/// `models`: the platformer's, the gridworld's and the reacher's networks' folders.
fn serve(
    (addr, allow_hosts): (&str, &[String]),
    data: &Path,
    models: [Option<&Path>; 3],
    nes: (Option<&Path>, Option<&Path>),
) -> Result<()> {
    use crate::explorer::{
        Explorer, gridworld::GridworldView, platformer::PlatformerView, reacher::ReacherView,
        store::Store, world::Limits,
    };
    let [models, grid_models, reacher_models] = models;
    let limits = Limits::default();
    let store = |world: &str| {
        Store::open(data, world)
            .map(|s| s.with_quota(limits.uploads))
            .with_context(|| format!("cannot use {} for uploads", data.display()))
    };
    let source = WeightSource::or_shipped(models, sap_models::platformer::ENV);
    let nets =
        sap_models::platformer::experiment::Models::load(&source, sap_models::platformer::ENV)
            .unwrap_or_else(|e| {
                tracing::warn!("no platformer networks ({e}); serving the methods that need none");
                Default::default()
            });
    let platformer =
        PlatformerView::new(nets, Some(store("platformer")?)).map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(grid_models, grid::ENV);
    let scorers =
        load_models(&source, &GridworldExperiment::default(), false).unwrap_or_else(|e| {
            tracing::warn!("no gridworld scorers ({e:#}); serving the methods that need none");
            Default::default()
        });
    let gridworld =
        GridworldView::new(scorers, Some(store("gridworld")?)).map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(reacher_models, sap_models::reacher::ENV);
    let nets = crate::reacher::load_nets(&source, &Default::default()).unwrap_or_else(|e| {
        tracing::warn!("no reacher networks ({e:#}); serving the methods that need none");
        Default::default()
    });
    let reacher = ReacherView::new(nets, Some(store("reacher")?)).map_err(anyhow::Error::msg)?;
    let mut worlds: Vec<std::sync::Arc<dyn crate::explorer::world::WorldView>> = vec![
        std::sync::Arc::new(platformer),
        std::sync::Arc::new(gridworld),
        std::sync::Arc::new(reacher),
    ];
    if let Some(view) = nes_view(nes)? {
        worlds.push(std::sync::Arc::new(view));
    }
    let explorer = Explorer::new(worlds, limits);
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(async {
            let listener = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("cannot listen on {addr}"))?;
            crate::explorer::serve(listener, allow_hosts, explorer, std::future::pending()).await
        })
}

/// The real game's view when a ROM is given (flag or $SAP_SMB_ROM): a ROM or
/// networks that were asked for and cannot be used stop the server.
fn nes_view(
    (rom, models): (Option<&Path>, Option<&Path>),
) -> Result<Option<crate::explorer::nes::NesView>> {
    use sap_envs::nes::{NesError, Rom, rom_path};
    let path = match rom_path(rom) {
        Ok(p) => p,
        Err(NesError::NoRom) if models.is_none() => {
            tracing::info!(
                "no Super Mario Bros ROM (--rom or $SAP_SMB_ROM): not serving the real game"
            );
            return Ok(None);
        }
        Err(e) => bail!("--nes-models needs the real game: {e}"),
    };
    let rom = Rom::read(&path)?;
    let nets = match models {
        Some(dir) => {
            let source = WeightSource::Dir(dir.to_path_buf());
            sap_models::platformer::experiment::Models::load(
                &source,
                sap_models::platformer::NES_ENV,
            )
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("cannot load the NES networks in {}", dir.display()))?
        }
        None => Default::default(),
    };
    let view = crate::explorer::nes::NesView::new(nets, rom).map_err(anyhow::Error::msg)?;
    Ok(Some(view))
}
