//! Run folders: every command writes what produced its outputs.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// `run.json`: the command, seed, git revision, effective config and metrics.
#[derive(Debug, Serialize)]
pub struct RunRecord<'a, C: Serialize, M: Serialize> {
    pub command: &'a str,
    pub env: &'a str,
    pub seed: u64,
    pub git_revision: String,
    pub config: &'a C,
    pub metrics: M,
}

/// The git revision this binary was built from (`-dirty` if the tree had
/// uncommitted changes), or `unknown` (see `build.rs`).
pub const GIT_REVISION: &str = env!("SAP_GIT_REVISION");

/// What `sap --version` prints after the name.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (",
    env!("SAP_GIT_REVISION"),
    ")"
);

pub fn git_revision() -> String {
    GIT_REVISION.to_string()
}

pub fn create_out(dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create output folder", dir.display()))?;
    Ok(dir.to_path_buf())
}

/// Writes `run.json` and `config.toml` into `dir`.
pub fn write_run<C: Serialize, M: Serialize>(dir: &Path, record: &RunRecord<C, M>) -> Result<()> {
    let json = serde_json::to_string_pretty(record)?;
    std::fs::write(dir.join("run.json"), json + "\n")
        .with_context(|| format!("{}: cannot write run.json", dir.display()))?;
    let toml = toml::to_string(record.config).context("config does not serialise as TOML")?;
    std::fs::write(dir.join("config.toml"), toml)
        .with_context(|| format!("{}: cannot write config.toml", dir.display()))?;
    Ok(())
}

/// Configs shipped in `sap` (`models/presets/`), taken by `--config NAME`.
pub const PRESETS: [(&str, &str); 1] =
    [("authors", include_str!("../../models/presets/authors.toml"))];

/// Reads a TOML config file, or a shipped preset by name where no such file
/// exists; errors are one line: `FILE:LINE:COL: message`.
pub fn read_config<C: serde::de::DeserializeOwned + serde::Serialize + Default>(
    path: Option<&Path>,
) -> Result<C> {
    let Some(path) = path else {
        return Ok(C::default());
    };
    let preset = PRESETS
        .iter()
        .find(|(name, _)| !path.exists() && path.to_str() == Some(name));
    let text = match preset {
        Some((_, text)) => text.to_string(),
        None => std::fs::read_to_string(path).with_context(|| {
            let names: Vec<_> = PRESETS.iter().map(|p| p.0).collect();
            format!(
                "{}: cannot read config (nor is it a shipped preset: {})",
                path.display(),
                names.join(", ")
            )
        })?,
    };
    let located = |e: toml::de::Error| {
        let (line, col) = e
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                (line, col)
            })
            .unwrap_or((1, 1));
        anyhow::anyhow!(
            "{}:{line}:{col}: {}",
            path.display(),
            e.message().trim().replace('\n', " ")
        )
    };
    // Laid over this world's defaults: a section given in part keeps the
    // world's values for the rest (not its type's generic defaults).
    let user: toml::Table = toml::from_str(&text).map_err(located)?;
    let mut merged = toml::Table::try_from(C::default())?;
    overlay(&mut merged, user);
    merged.try_into().map_err(|e: toml::de::Error| {
        // The file alone again, for the line and column of a bad value.
        match toml::from_str::<C>(&text) {
            Err(own) if own.span().is_some() => located(own),
            _ => anyhow::anyhow!("{}: {}", path.display(), e.message().trim()),
        }
    })
}

/// `top`'s values over `base`'s, tables merged key by key.
fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_models::reacher::ReacherExperiment;

    fn read(text: &str) -> Result<ReacherExperiment> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("c.toml");
        std::fs::write(&path, text)?;
        read_config(Some(&path))
    }

    /// A section given in part keeps the world's defaults for the rest: the
    /// reacher's entry weight (the paper's 2e-5) is not the generic 0.
    #[test]
    fn a_partial_section_keeps_the_worlds_defaults() {
        let exp =
            read("[train]\niterations = 10\n\n[env.window]\nskip_centre = false\n").expect("valid");
        let default = ReacherExperiment::default();
        assert_eq!(exp.train.iterations, 10);
        assert_eq!(exp.train.l1_weight, default.train.l1_weight);
        assert!(default.train.l1_weight > 0.0);
        assert_eq!(exp.train.lr_after, default.train.lr_after);
        assert!(!exp.env.window.skip_centre);
        assert_eq!(exp.env.window.block, default.env.window.block);
        assert_eq!(exp.explore, default.explore);
    }

    #[test]
    fn config_errors_name_the_line_and_unknown_fields() {
        let err = read("[train]\niterations = \"many\"\n").expect_err("a string");
        assert!(err.to_string().contains(":2:"), "{err}");
        let err = read("[train]\nsteps = 3\n").expect_err("unknown");
        assert!(err.to_string().contains("steps"), "{err}");
    }

    /// `--config authors` is the shipped preset: every switch of the
    /// authors' code, over the platformer's defaults.
    #[test]
    fn the_authors_preset_reads_by_name_and_sets_its_switches() {
        use sap_datasets::label::CutAt;
        use sap_models::plan::DiscountOver;
        use sap_models::platformer::PlatformerExperiment;
        let exp: PlatformerExperiment = read_config(Some(Path::new("authors"))).expect("preset");
        exp.validate().expect("valid");
        let default = PlatformerExperiment::default();
        assert_eq!(exp.label.cut_at, CutAt::End);
        assert!(exp.label.keep_last);
        assert_eq!(exp.label.pad_to, 512);
        assert_eq!(
            (exp.explore.epsilon_high, exp.explore.epsilon_low),
            (1.0, 1.0)
        );
        assert_eq!(exp.scorer.train_config().lr_at(6000), 1e-5);
        assert_eq!(exp.plan.discount_over, DiscountOver::Horizon);
        assert_eq!(exp.plan.repeat, 0.2);
        use sap_envs::platformer::{Frames, RegionLayout};
        assert_eq!(
            (exp.view.frames, exp.view.layout),
            (Frames::Newest, RegionLayout::Canvas)
        );
        assert_eq!(exp.dynamics_net.frames, Frames::Newest);
        assert_eq!(exp.dynamics_data.done_copies, 2);
        assert_eq!(
            exp.eval.perfect_frames,
            sap_models::platformer::policy::PerfectFrames::Real
        );
        // What it does not set keeps the platformer's defaults.
        assert_eq!(exp.plan.horizon, default.plan.horizon);
        assert_eq!(exp.env, default.env);
        let err =
            read_config::<PlatformerExperiment>(Some(Path::new("nowhere"))).expect_err("missing");
        assert!(err.to_string().contains("shipped preset: authors"), "{err}");
    }
}
