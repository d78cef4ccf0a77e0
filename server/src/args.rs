//! What every world's commands share: the common flags, run-folder file
//! names, progress bars, and reading a layout file or a shipped level.

use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use sap_envs::level;
use std::path::{Path, PathBuf};

/// The exploration data's file name inside run folders.
pub const DATA_FILE: &str = "trajectories.sapt";

pub use sap_models::World;

/// `--env`: a [`World`] by name, each listed in `--help`.
pub fn world_arg() -> impl clap::builder::TypedValueParser<Value = World> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser as _};
    PossibleValuesParser::new(World::ALL.map(|w| {
        let value = PossibleValue::new(w.name());
        match w {
            World::Nes => value
                .help("The real Super Mario Bros on the NES emulator (`--level smb-W-S`, `--rom`)"),
            _ => value,
        }
    }))
    .try_map(|name| name.parse::<World>())
}

/// Flags every command shares, so scripts drive every world the same way.
#[derive(Debug, Args)]
pub struct Common {
    /// Which world.
    #[arg(long, value_parser = world_arg(), default_value = "gridworld")]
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
    /// `--env nes`: the Super Mario Bros ROM (default: $SAP_SMB_ROM, else the
    /// one an installed gym-super-mario-bros ships, found through python3).
    #[arg(long)]
    pub rom: Option<PathBuf>,
}

/// What `sap collect` collects with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CollectPolicy {
    /// The world's exploration policy (`[explore]`).
    Explore,
    /// Near-optimal MPC with the engine and the true reward (the platformer).
    Privileged,
    /// A PPO agent trained on RND curiosity (`sap rl`), epsilon-greedy.
    Rnd,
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

pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

pub fn data_path(data: &Path) -> PathBuf {
    if data.is_dir() {
        data.join(DATA_FILE)
    } else {
        data.to_path_buf()
    }
}

/// `mario-multi-5-1`, ...) where no such file exists; the parser's problems
/// as `FILE:LINE:COL: message` lines.
pub fn read_level(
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

/// Method names given outside a config file (`--methods`, a grid's
/// `methods`), parsed into the world's `Method`; `what` says where they came from.
pub fn methods<M>(what: &str, names: Vec<String>) -> anyhow::Result<Vec<M>>
where
    M: TryFrom<String, Error = sap_models::error::Error>,
{
    names
        .into_iter()
        .map(|n| M::try_from(n).map_err(|e| anyhow::anyhow!("{what}: {e}")))
        .collect()
}
