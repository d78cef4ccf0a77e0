//! `sap probe`: whether the Mario methods' one-step scores rank actions as
//! the true world does (`sap_models::platformer::probe`), per level.

use super::platformer::{Targets, env_name, experiment, models_of, targets};
use super::report;
use crate::args::{Common, bar};
use crate::run::{RunRecord, create_out, git_revision, write_atomic, write_run};
use anyhow::{Context as _, Result, bail};
use sap_models::platformer::collect::nes_world;
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::eval::Worlds;
use sap_models::platformer::probe::{
    LevelProbe, Probe, probe, region_report, report as probe_report,
};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The probed states a probe run keeps (every action's outcome, every
/// method's scores), from which its reports are derived.
const DETAILS: &str = "probe.json";

/// Writes `OUT/probe.json` (every probed state: what each action did and
/// each method's scores), and per probe `OUT/death/` and `OUT/progress/`,
/// each an evaluation-shaped folder (`report.json`, `report.md`, `run.json`)
/// that `sap report seeds` and the explorer's report panel read.
pub fn command(
    common: &Common,
    models_dirs: &[PathBuf],
    methods: Option<Vec<String>>,
) -> Result<()> {
    let mut exp = experiment(&common.config)?;
    if let Some(m) = methods {
        exp.probe.methods = crate::args::methods("flags: --methods", m)?;
    }
    exp.validate().map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    let env = env_name(common.env);
    let (models, labels) = models_of(common, models_dirs)?;
    let train_level = models.train_level();
    let targets = targets(common)?;
    let out = create_out(&common.out)?;
    let pb = bar(0, "probe");
    pb.set_message("sampling and probing states");
    let workers = 2;
    let levels: Vec<LevelProbe> = match &targets {
        Targets::Engine(levels) => {
            let names: Vec<String> = levels.iter().map(|l| l.name.clone()).collect();
            let make = |l: usize| exp.world(levels[l].clone());
            let worlds = Worlds {
                env,
                names: &names,
                make: &make,
            };
            probe(&exp, &models, &worlds, &train_level, common.seed, workers)
        }
        Targets::Nes(names, stages, rom) => {
            let make = |l: usize| nes_world(&exp, rom, stages[l]);
            let worlds = Worlds {
                env,
                names,
                make: &make,
            };
            probe(&exp, &models, &worlds, &train_level, common.seed, workers)
        }
    }
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    let details =
        json!({ "env": env, "models": labels, "train_level": train_level, "levels": levels });
    write_atomic(
        &out.join(DETAILS),
        (serde_json::to_string(&details)? + "\n").as_bytes(),
    )?;
    let run = ProbeRun {
        env,
        seed: common.seed,
        exp: &exp,
        labels: &labels,
        train_level: &train_level,
    };
    write_reports(&out, &run, &levels)
}

/// What every report of one probe run names.
struct ProbeRun<'a> {
    env: &'a str,
    seed: u64,
    exp: &'a PlatformerExperiment,
    labels: &'a str,
    train_level: &'a str,
}

/// The per-probe folders (`death/`, `progress/`, `death-moving/`,
/// `regions/`) and `run.json` of a probe run's folder, from its states.
fn write_reports(out: &Path, run: &ProbeRun, levels: &[LevelProbe]) -> Result<()> {
    let (env, labels, train_level, exp) = (run.env, run.labels, run.train_level, run.exp);
    let c = &exp.probe;
    let record = |dir: &Path, metrics: serde_json::Value| {
        write_run(
            dir,
            &RunRecord {
                command: "probe",
                env,
                seed: run.seed,
                git_revision: git_revision(),
                config: exp,
                metrics,
            },
        )
    };
    let states = c.visitors.len() * c.episodes * c.states_per_episode;
    for p in Probe::ALL {
        let r = probe_report(env, levels, &c.methods, p);
        let dir = create_out(&out.join(p.name()))?;
        let notes = format!(
            "World `{env}`, seed {}, models: {labels} (trained on `{train_level}`). From {states} states \
             per level ({} episodes of each of {} x {} states each), every action held {} agent steps \
             without sticky actions. Each cell is the mean over states of the share of counted action \
             pairs the method's one-step score ranks right ({}), ties one half, so 0.5 is chance; n \
             is the states with a counted pair; the interval is Student-t over states.",
            run.seed,
            c.episodes,
            c.visitors
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            c.states_per_episode,
            c.hold,
            match p {
                Probe::Death => "pairs where exactly one dies: the survivor should score higher",
                Probe::Progress => "pairs where both live: the one that gains more should",
                Probe::DeathMoving =>
                    "pairs of moving actions (NOOP left out) where exactly one dies: the survivor should score higher",
            },
        );
        report::write_report(&dir, &r, &format!("The {} probe", p.name()), &notes)?;
        record(
            &dir,
            json!({ "models": labels, "probe": p.name(), "rows": r.rows.len() }),
        )?;
    }
    let regions = region_report(env, levels);
    if !regions.rows.is_empty() {
        let dir = create_out(&out.join("regions"))?;
        let notes = format!(
            "World `{env}`, seed {}, models: {labels} (trained on `{train_level}`). At each of the \
             {states} probed states per level, SAP's planner decides, then decides again with one \
             sub-region's score left out of every imagined step (the same sequences and tie-breaks). \
             Each cell (`region-K`: the scorer's sub-region K) is the share of states where the \
             chosen action changes; the interval is Student-t over states.",
            run.seed,
        );
        report::write_report(&dir, &regions, "The region probe", &notes)?;
        record(
            &dir,
            json!({ "models": labels, "probe": "regions", "rows": regions.rows.len() }),
        )?;
    }
    record(out, json!({ "models": labels, "levels": levels.len() }))
}

/// `sap report probe DIR`: a finished probe run's reports again, from the
/// states its `probe.json` holds (a probe added later, a changed report),
/// without running any world again.
pub fn rederive(dir: &Path) -> Result<()> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).with_context(|| {
            format!(
                "{}: no {name} (not a finished `sap probe` run)",
                dir.display()
            )
        })
    };
    #[derive(serde::Deserialize)]
    struct Details {
        env: String,
        models: String,
        train_level: String,
        levels: Vec<LevelProbe>,
    }
    let d: Details = serde_json::from_str(&read(DETAILS)?)
        .with_context(|| format!("{}: {DETAILS} is not a probe's states", dir.display()))?;
    for l in &d.levels {
        for (k, st) in l.states.iter().enumerate() {
            if let Some((m, _)) = st.scores.iter().find(|(_, v)| v.len() != st.outcomes.len()) {
                bail!(
                    "{}: {DETAILS}: `{}` state {k}: `{m}` scores {} actions of {}",
                    dir.display(),
                    l.level,
                    st.scores[m].len(),
                    st.outcomes.len()
                );
            }
        }
    }
    let record: serde_json::Value = serde_json::from_str(&read("run.json")?)
        .with_context(|| format!("{}: run.json is not a run record", dir.display()))?;
    if record["command"] != "probe" {
        bail!("{}: run.json is not a `sap probe` run's", dir.display());
    }
    let seed = record["seed"]
        .as_u64()
        .with_context(|| format!("{}: run.json names no seed", dir.display()))?;
    let exp: PlatformerExperiment = toml::from_str(&read("config.toml")?)
        .with_context(|| format!("{}: config.toml is not a Mario config", dir.display()))?;
    let env = match d.env.as_str() {
        "platformer" => "platformer",
        "nes" => "nes",
        other => bail!("{}: a probe of `{other}`, not a Mario world", dir.display()),
    };
    let run = ProbeRun {
        env,
        seed,
        exp: &exp,
        labels: &d.models,
        train_level: &d.train_level,
    };
    write_reports(dir, &run, &d.levels)?;
    tracing::info!(levels = d.levels.len(), "probe reports written again");
    Ok(())
}
