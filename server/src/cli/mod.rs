//! The `sap` command line: the clap types and the dispatch to each world's
//! commands (`gridworld`, `platformer`, `reacher`, `nes`, `probe`) and the
//! world-free ones (`config`, `bench`, `serve`, `levels`, `grid`, `report`),
//! each family in a file (or folder) of its own here, apart from the
//! explorer.

pub mod bench;
pub mod config;
pub mod grid;
pub mod gridworld;
pub mod levels;
pub mod nes;
pub mod platformer;
pub mod probe;
pub mod reacher;
pub mod report;
pub mod serve;

use crate::args::{CollectPolicy, Common, LevelFormat, World};
use anyhow::{Result, bail};
use clap::{Parser, Subcommand};
use sap_models::shard::Shard;
use std::ffi::OsString;
use std::path::PathBuf;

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

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Collect exploration trajectories on the training level.
    Collect {
        #[command(flatten)]
        common: Common,
        /// What collects (platformer): the exploration policy of `[explore]`;
        /// `privileged`: near-optimal MPC with the engine and the true
        /// reward, for privileged behaviour cloning; `rnd`: a `sap rl` agent
        /// (`--models`) acting epsilon-greedily under `[explore]`'s schedule.
        /// `[explore] trajectories` episodes each.
        #[arg(long, value_enum, default_value = "explore")]
        policy: CollectPolicy,
        /// `--policy rnd`: the `sap rl` output folder whose agent collects.
        #[arg(long)]
        models: Option<PathBuf>,
    },
    /// Train PPO with RND curiosity by interacting with the training level
    /// (platformer, `[ppo]`): with the final sparse reward it is the paper's
    /// RL-curiosity baseline (`ppo-rnd` in `sap eval`); with `[ppo] ext_coef = 0`
    /// and a smaller budget, the exploration agent of `sap collect --policy rnd`.
    Rl {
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
        /// Comma-separated networks to train (platformer: sap, sap-nospatial,
        /// dynamics, bc, bc-privileged, rudder, darla; default: the first four,
        /// or bc-privileged on privileged data; reacher: sap, dynamics, rudder;
        /// default: all).
        #[arg(long, value_delimiter = ',')]
        nets: Option<Vec<String>>,
    },
    /// Evaluate methods on the training level and unseen levels; writes report.md and report.json.
    Eval {
        #[command(flatten)]
        common: Common,
        /// A `sap train` output folder; the shipped weights when omitted. The
        /// Mario worlds take it more than once: networks of several folders
        /// evaluated together (say SAP's and privileged BC's).
        #[arg(long)]
        models: Vec<PathBuf>,
        /// Comma-separated methods (default: the config's).
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
        /// Episodes per method and level.
        #[arg(long)]
        episodes: Option<usize>,
        /// Run only shard K of N (0 <= K < N) of the (level, method, episode)
        /// cells, with the seeds of the whole run, and write `partial.json`
        /// for `sap report merge` (the gridworld and the Mario worlds).
        #[arg(long, value_parser = parse_shard)]
        shard: Option<Shard>,
    },
    /// Score probes (platformer, nes): from states the exploration policy
    /// and the planner visit on each `--level`, hold every action a few agent
    /// steps in the true world and ask whether each method's one-step score
    /// ranks the survivor over the death and the larger gain over the smaller
    /// (`[probe]`). Writes OUT/probe.json and OUT/{death,progress}/report.json.
    Probe {
        #[command(flatten)]
        common: Common,
        /// A `sap train` output folder (repeatable, as `sap eval`); the
        /// shipped weights when omitted (platformer).
        #[arg(long)]
        models: Vec<PathBuf>,
        /// Comma-separated methods whose scores are probed (default: `[probe] methods`).
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
    },
    /// Expand an experiment grid (seeds x data settings x evaluations, a
    /// TOML file) into its job list: one JSON line per `sap` command, with
    /// what it needs, reads and writes, for any scheduler (docs/scale-out.md).
    Grid {
        /// The grid file.
        file: PathBuf,
    },
    /// Work with evaluation reports.
    Report {
        #[command(subcommand)]
        command: ReportCommand,
    },
    /// Validate or convert level layouts (VGLC Processed, VGLC Multi-layer, Mario-AI-Framework, canonical).
    Levels {
        #[command(subcommand)]
        command: LevelsCommand,
    },
    /// Run a fixed action sequence in a platformer level, printing one JSON line per frame.
    Play {
        #[arg(long, value_parser = crate::args::world_arg(), default_value = "platformer")]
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
        /// `--env nes`: the Super Mario Bros ROM (default: $SAP_SMB_ROM, else the
        /// one an installed gym-super-mario-bros ships, found through python3).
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
    /// DARLA's autoencoders on exploration frames of each `--level`
    /// (platformer): writes OUT/reconstructions.png and OUT/reconstructions.json.
    Reconstruct {
        #[command(flatten)]
        common: Common,
        /// A `sap train` output folder holding `darla`.
        #[arg(long)]
        models: PathBuf,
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
        /// Where the page finds evaluation results: every `report.json` under it.
        #[arg(long, default_value = "runs")]
        runs: PathBuf,
        /// Platformer networks: a `sap train --env platformer` output folder
        /// (repeat to serve several together, say SAP's and privileged
        /// BC's); the shipped weights when omitted.
        #[arg(long)]
        models: Vec<PathBuf>,
        /// Gridworld scorers: a `sap train --env gridworld` output folder (default world); the shipped weights when omitted.
        #[arg(long)]
        gridworld_models: Option<PathBuf>,
        /// Reacher networks: a `sap train --env reacher` output folder (default world); the shipped weights when omitted.
        #[arg(long)]
        reacher_models: Option<PathBuf>,
        /// The real game (world `nes`): the Super Mario Bros ROM (default:
        /// $SAP_SMB_ROM, else the one an installed gym-super-mario-bros ships,
        /// found through python3); without one the explorer serves our worlds only.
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
        #[arg(long, value_parser = crate::args::world_arg(), default_value = "gridworld")]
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
        /// Super Mario Bros ROM for the NES figures (default: $SAP_SMB_ROM, else gym-super-mario-bros'; skipped without one).
        #[arg(long)]
        rom: Option<PathBuf>,
        /// A Python with gym-super-mario-bros 7.4.0, to time it beside the NES backend.
        #[arg(long)]
        gym_python: Option<String>,
        /// Only these groups of figures (repeatable; default: all).
        #[arg(long, value_enum)]
        only: Vec<bench::Group>,
    },
}

#[derive(Debug, Subcommand)]
pub enum ReportCommand {
    /// Write a finished `sap probe` run's reports again from the states its
    /// `probe.json` holds (every probe, in place), without running a world.
    Probe {
        /// The probe run's output folder.
        dir: PathBuf,
    },
    /// Merge the partial reports of `sap eval --shard K/N` runs into the
    /// report the unsharded run writes (`report.json`, `report.md`).
    Merge {
        /// The shards' output folders (each holding `partial.json`).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Aggregate one evaluation per seed (the same levels and methods) into
    /// means over seeds with 95% intervals over seeds, the per-seed table and
    /// paired differences (`report.json`, `report.md`).
    Seeds {
        /// The evaluations' folders (each holding `report.json` and `run.json`).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Paired differences `a - b` on the same seed, as `a:b` (repeatable);
        /// pairs whose methods a report lacks are left out.
        #[arg(long = "pair", value_parser = parse_pair,
              default_values = ["sap:mbhp", "sap:sap-nospatial"])]
        pairs: Vec<(String, String)>,
        /// Another study's evaluations on the same seeds (a lever, a config
        /// layer); its methods join as `method@TAG`, so `--pair sap@TAG:sap`
        /// pairs the two seed by seed.
        #[arg(long, num_args = 1.., requires = "tag")]
        also: Vec<PathBuf>,
        /// The other study's name (`--also`).
        #[arg(long, requires = "also")]
        tag: Option<String>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

fn parse_pair(s: &str) -> Result<(String, String), String> {
    match s.split_once(':') {
        Some((a, b)) if !a.is_empty() && !b.is_empty() && a != b => Ok((a.into(), b.into())),
        _ => Err(format!("`{s}`: a pair is two different methods, `a:b`")),
    }
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.0)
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
        Command::Collect {
            common,
            policy,
            models,
        } => match common.env {
            World::Platformer => platformer::collect(&common, policy, models.as_deref()),
            _ if policy != CollectPolicy::Explore || models.is_some() => {
                bail!("--policy privileged or rnd and --models are for the platformer")
            }
            World::Gridworld => gridworld::collect(&common),
            World::Reacher => reacher::collect(&common),
            World::Nes => nes::collect(&common),
        },
        Command::Rl { common } => match common.env {
            World::Platformer => platformer::rl(&common),
            _ => bail!("`sap rl` trains in the platformer (--env platformer)"),
        },
        Command::Train { common, data, nets } => match common.env {
            World::Gridworld if nets.is_some() => {
                bail!("--nets is for the platformer and the reacher")
            }
            World::Gridworld => gridworld::train(&common, &data),
            World::Reacher => reacher::train(&common, &data, nets),
            World::Platformer | World::Nes => platformer::train(&common, &data, nets),
        },
        Command::Eval {
            common,
            models,
            methods,
            episodes,
            shard,
        } => {
            let one = || match models.as_slice() {
                [] => Ok(None),
                [dir] => Ok(Some(dir.as_path())),
                _ => {
                    bail!("--models once: only the Mario worlds evaluate several folders together")
                }
            };
            match common.env {
                World::Gridworld => gridworld::eval(&common, one()?, methods, episodes, shard),
                World::Reacher if shard.is_some() => {
                    bail!("--shard is for the gridworld and the Mario worlds")
                }
                World::Reacher => reacher::eval(&common, one()?, methods, episodes),
                World::Platformer | World::Nes => {
                    platformer::eval(&common, &models, methods, episodes, shard)
                }
            }
        }
        Command::Probe {
            common,
            models,
            methods,
        } => match common.env {
            World::Platformer | World::Nes => probe::command(&common, &models, methods),
            _ => bail!("`sap probe` probes the Mario worlds (--env platformer or nes)"),
        },
        Command::Grid { file } => grid::command(&file),
        Command::Report {
            command: ReportCommand::Merge { dirs, out },
        } => report::merge(&dirs, &out),
        Command::Report {
            command: ReportCommand::Probe { dir },
        } => probe::rederive(&dir),
        Command::Report {
            command:
                ReportCommand::Seeds {
                    dirs,
                    pairs,
                    also,
                    tag,
                    out,
                },
        } => {
            let also = tag.map(|t| (t, also));
            report::seeds(&dirs, also.as_ref(), &pairs, &out)
        }
        Command::Play {
            env,
            level,
            actions,
            config,
            rom,
        } => match env {
            World::Gridworld | World::Reacher => {
                bail!("`sap play` runs the platformer; use --env platformer")
            }
            World::Platformer => platformer::play(&level, &actions, &config),
            World::Nes => nes::play(&level, rom.as_deref(), &actions),
        },
        Command::Reproduce {
            common,
            levels,
            episodes,
        } => platformer::reproduce(&common, levels.as_deref(), episodes),
        Command::Objects { models, net } => platformer::objects(models.as_deref(), &net),
        Command::Reconstruct { common, models } => {
            if common.env != World::Platformer {
                anyhow::bail!(
                    "`sap reconstruct` shows DARLA on the platformer; use --env platformer"
                );
            }
            platformer::reconstruct(&common, &models)
        }
        Command::Config { env } => {
            print!("{}", config::for_world(env)?);
            Ok(())
        }
        Command::Bench {
            out,
            repeats,
            rom,
            gym_python,
            only,
        } => bench::command(
            &out,
            repeats,
            &bench::NesBench {
                rom: crate::rom::RomSearch::run(rom.as_deref()).found,
                python: gym_python,
            },
            &only,
        ),
        Command::Serve {
            addr,
            allow_hosts,
            data,
            runs,
            models,
            gridworld_models,
            reacher_models,
            rom,
            nes_models,
        } => serve::serve(
            (&addr, &allow_hosts),
            (&data, &runs),
            &models,
            [gridworld_models.as_deref(), reacher_models.as_deref()],
            (rom.as_deref(), nes_models.as_deref()),
        ),
        Command::Levels { command } => match command {
            LevelsCommand::Check {
                format,
                reachable,
                files,
            } => levels::check(&files, format, reachable),
            LevelsCommand::Render { format, file, out } => levels::render(&file, format, &out),
            LevelsCommand::Canonical { format, file } => levels::canonical(&file, format),
        },
    }
}
