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

/// Writes `config.toml`, then `run.json` into `dir`, each atomically: a run
/// folder with `run.json` is a finished run (what `sap grid`'s jobs check).
pub fn write_run<C: Serialize, M: Serialize>(dir: &Path, record: &RunRecord<C, M>) -> Result<()> {
    let toml = toml::to_string(record.config).context("config does not serialise as TOML")?;
    write_atomic(&dir.join("config.toml"), toml.as_bytes())?;
    let json = serde_json::to_string_pretty(record)? + "\n";
    write_atomic(&dir.join("run.json"), json.as_bytes())
}

/// Writes `bytes` to `path` through a temporary file in the same folder, so
/// a killed run leaves the old file or none, never half of one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{}.tmp", name.unwrap_or_default()));
    std::fs::write(&tmp, bytes).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))
}

/// Configs shipped in `sap` (`models/presets/`), taken by `--config NAME`.
pub const PRESETS: [(&str, &str); 3] = [
    ("authors", include_str!("../../models/presets/authors.toml")),
    ("paper", include_str!("../../models/presets/paper.toml")),
    (
        "rnd-explorer",
        include_str!("../../models/presets/rnd-explorer.toml"),
    ),
];

/// Reads TOML config files laid over this world's defaults in order (a later
/// file's values win), each a file or, where no such file exists, a shipped
/// preset by name; errors are one line: `FILE:LINE:COL: message`.
pub fn read_config<C: serde::de::DeserializeOwned + serde::Serialize + Default>(
    paths: &[PathBuf],
) -> Result<C> {
    let texts = paths
        .iter()
        .map(|p| config_text(p))
        .collect::<Result<Vec<_>>>()?;
    config_from_texts(paths, &texts)
}

/// As [`read_config`], from the files' texts (`paths` name them in errors).
pub fn config_from_texts<C: serde::de::DeserializeOwned + serde::Serialize + Default>(
    paths: &[PathBuf],
    texts: &[String],
) -> Result<C> {
    if paths.is_empty() {
        return Ok(C::default());
    }
    // Laid over this world's defaults: a section given in part keeps the
    // world's values for the rest (not its type's generic defaults).
    let mut merged = toml::Table::try_from(C::default())?;
    for (path, text) in paths.iter().zip(texts) {
        let user: toml::Table = toml::from_str(text).map_err(|e| located(path, text, &e))?;
        overlay(&mut merged, user);
    }
    merged
        .try_into()
        .map_err(|e: toml::de::Error| {
            // Each file alone again, for the line and column of a bad value.
            for (path, text) in paths.iter().zip(texts) {
                if let Err(own) = toml::from_str::<C>(text)
                    && own.span().is_some()
                {
                    return located(path, text, &own);
                }
            }
            anyhow::anyhow!("{}: {}", config_name(paths), e.message().trim())
        })
        .map_err(renamed_hint)
}

/// Sections renamed so that a word means one thing in every world (a
/// network's shape is `[NAME_net]`, its training `[NAME]`): an old name, the new.
const RENAMED: [(&str, &str); 4] = [
    ("train", "scorer"),
    ("dynamics_train", "dynamics"),
    ("rudder_train", "rudder"),
    ("nospatial", "nospatial_net"),
];

/// `e`, saying where a renamed section went when that is what it refused.
fn renamed_hint(e: anyhow::Error) -> anyhow::Error {
    let text = e.to_string();
    match RENAMED
        .iter()
        .find(|(old, _)| text.contains(&format!("unknown field `{old}`")))
    {
        Some((old, new)) => anyhow::anyhow!(
            "{text} (`[{old}]` is now `[{new}]`: a network's shape is `[NAME_net]`, its training `[NAME]`)"
        ),
        None => e,
    }
}

/// How errors name a run's configs: the files, or the defaults.
pub fn config_name(paths: &[PathBuf]) -> String {
    if paths.is_empty() {
        return "default config".into();
    }
    let names: Vec<_> = paths.iter().map(|p| p.display().to_string()).collect();
    names.join(" + ")
}

/// A config file's text, or a shipped preset's where no such file exists (a
/// folder of that name, say a run's, does not hide the preset).
fn config_text(path: &Path) -> Result<String> {
    let preset = PRESETS
        .iter()
        .find(|(name, _)| !path.is_file() && path.to_str() == Some(name));
    match preset {
        Some((_, text)) => Ok(text.to_string()),
        None => std::fs::read_to_string(path).with_context(|| {
            let names: Vec<_> = PRESETS.iter().map(|p| p.0).collect();
            format!(
                "{}: cannot read config (nor is it one of the shipped presets: {})",
                path.display(),
                names.join(", ")
            )
        }),
    }
}

/// A TOML error as `FILE:LINE:COL: message`.
pub fn located(path: &Path, text: &str, e: &toml::de::Error) -> anyhow::Error {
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
    use sap_models::reacher::config::ReacherExperiment;

    fn read(text: &str) -> Result<ReacherExperiment> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("c.toml");
        std::fs::write(&path, text)?;
        read_config(&[path])
    }

    /// A section given in part keeps the world's defaults for the rest: the
    /// reacher's entry weight (the paper's 2e-5) is not the generic 0.
    #[test]
    fn a_partial_section_keeps_the_worlds_defaults() {
        let exp = read("[scorer]\niterations = 10\n\n[env.window]\nskip_centre = false\n")
            .expect("valid");
        let default = ReacherExperiment::default();
        assert_eq!(exp.scorer.iterations, 10);
        assert_eq!(exp.scorer.l1_weight, default.scorer.l1_weight);
        assert!(default.scorer.l1_weight > 0.0);
        assert_eq!(exp.scorer.lr_after, default.scorer.lr_after);
        assert!(!exp.env.window.skip_centre);
        assert_eq!(exp.env.window.block, default.env.window.block);
        assert_eq!(exp.explore, default.explore);
        // The platformer's planner and scorer training are its own, not the types'.
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("p.toml");
        std::fs::write(&path, "[plan]\nhorizon = 8\n\n[scorer]\nbatch = 32\n").expect("w");
        let p: sap_models::platformer::config::PlatformerExperiment =
            read_config(&[path]).expect("valid");
        let mario = sap_models::platformer::config::PlatformerExperiment::default();
        assert_eq!(p.plan.horizon, 8);
        assert_eq!(
            (p.plan.samples, p.plan.repeat),
            (mario.plan.samples, mario.plan.repeat)
        );
        assert_eq!(p.scorer.batch, 32);
        assert_eq!(p.scorer.iterations, mario.scorer.iterations);
        assert_ne!(
            p.scorer.iterations,
            sap_models::aggregate::TrainConfig::default().iterations
        );
    }

    #[test]
    fn config_errors_name_the_line_and_unknown_fields() {
        let err = read("[scorer]\niterations = \"many\"\n").expect_err("a string");
        assert!(err.to_string().contains(":2:"), "{err}");
        let err = read("[scorer]\nsteps = 3\n").expect_err("unknown");
        assert!(err.to_string().contains("steps"), "{err}");
        let err = read("[dynamics_train]\niterations = 3\n").expect_err("renamed");
        assert!(err.to_string().contains("is now `[dynamics]`"), "{err}");
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("p.toml");
        std::fs::write(&path, "[nospatial]\nhidden = 18\n").expect("write");
        let err = read_config::<sap_models::platformer::config::PlatformerExperiment>(&[path])
            .expect_err("renamed");
        assert!(
            err.to_string().contains("is now `[nospatial_net]`"),
            "{err}"
        );
    }

    /// `--config authors` is the shipped preset: every switch of the
    /// authors' code, over the platformer's defaults.
    #[test]
    fn the_authors_preset_reads_by_name_and_sets_its_switches() {
        use sap_datasets::label::CutAt;
        use sap_models::plan::DiscountOver;
        use sap_models::platformer::config::PlatformerExperiment;
        let exp: PlatformerExperiment = read_config(&["authors".into()]).expect("preset");
        exp.validate().expect("valid");
        let default = PlatformerExperiment::default();
        assert_eq!(exp.label.cut_at, CutAt::End);
        assert!(exp.label.keep_last);
        assert_eq!(exp.label.pad_to, 512);
        assert_eq!(
            (exp.explore.epsilon_high, exp.explore.epsilon_low),
            (1.0, 1.0)
        );
        assert_eq!(exp.scorer.lr_at(6000), 1e-5);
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
        let err = read_config::<PlatformerExperiment>(&["nowhere".into()]).expect_err("missing");
        assert!(
            err.to_string()
                .contains("shipped presets: authors, paper, rnd-explorer"),
            "{err}"
        );
    }

    /// `--config` may be given more than once: later files win, field by
    /// field, and a bad value is located in its own file.
    #[test]
    fn configs_layer_in_order() {
        use sap_models::platformer::config::PlatformerExperiment;
        let dir = tempfile::tempdir().expect("dir");
        let more = dir.path().join("more.toml");
        std::fs::write(&more, "[explore]\ntrajectories = 2000\nepsilon_low = 0.1\n").expect("w");
        let exp: PlatformerExperiment =
            read_config(&["paper".into(), more.clone()]).expect("layers");
        assert_eq!(exp.explore.trajectories, 2000);
        assert_eq!(exp.explore.epsilon_low, 0.1, "the later file wins");
        assert_eq!(exp.explore.epsilon_high, 0.4, "the preset's value stays");
        let first: PlatformerExperiment = read_config(&[more.clone(), "paper".into()]).expect("l");
        assert_eq!(
            first.explore.epsilon_low, 0.2,
            "the preset, given last, wins"
        );
        assert_eq!(first.explore.trajectories, 2000);
        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, "[explore]\n\ntrajectories = \"many\"\n").expect("w");
        let err = read_config::<PlatformerExperiment>(&[more, bad]).expect_err("bad value");
        assert!(err.to_string().contains("bad.toml:3:"), "{err}");
    }

    /// `--config paper` turns every switch where the defaults follow the
    /// authors' code back to the paper's text.
    #[test]
    fn the_paper_preset_restores_the_texts_pipeline() {
        use sap_datasets::label::LabelConfig;
        use sap_models::platformer::config::{PlatformerExperiment, mario_plan_paper};
        use sap_models::platformer::data::ViewConfig;
        let exp: PlatformerExperiment = read_config(&["paper".into()]).expect("preset");
        exp.validate().expect("valid");
        let default = PlatformerExperiment::default();
        assert_eq!(exp.label, LabelConfig::PAPER);
        assert_eq!(exp.view, ViewConfig::PAPER);
        assert_eq!(exp.plan, mario_plan_paper());
        assert_eq!(
            (exp.explore.epsilon_high, exp.explore.epsilon_low),
            (0.4, 0.2)
        );
        assert_eq!(
            exp.dynamics_net,
            sap_models::platformer::net::DynamicsCnnConfig::default()
        );
        assert_eq!(exp.dynamics_data.done_copies, 1);
        // Each of those differs from the defaults; the rest is the same.
        assert_ne!(exp.label, default.label);
        assert_ne!(exp.view, default.view);
        assert_ne!(exp.plan, default.plan);
        assert_ne!(exp.explore, default.explore);
        assert_ne!(exp.dynamics_net, default.dynamics_net);
        assert_ne!(exp.dynamics_data, default.dynamics_data);
        assert_eq!(
            (&exp.env, &exp.scorer, &exp.dynamics, &exp.bc, &exp.eval),
            (
                &default.env,
                &default.scorer,
                &default.dynamics,
                &default.bc,
                &default.eval
            )
        );
    }
}
