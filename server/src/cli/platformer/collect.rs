//! `sap collect` and `sap rl` on the Mario worlds: exploration data, and the PPO agent that can collect it.

use super::setup::{experiment, training_level};
use crate::args::CollectPolicy;
use crate::args::{Common, DATA_FILE, bar};
use crate::run::{RunRecord, create_out, git_revision, write_run};
use anyhow::{Result, bail};
use sap_datasets::Dataset;
use sap_envs::platformer::Status;
use sap_models::platformer as plat;
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::models::{Models, Net};
use sap_models::weights::WeightSource;
use serde_json::json;
use std::path::Path;
use tracing::info;

pub fn collect(common: &Common, policy: CollectPolicy, models: Option<&Path>) -> Result<()> {
    let exp = experiment(&common.config)?;
    let level = training_level(&common.level)?;
    let agent = match (policy, models) {
        (CollectPolicy::Rnd, Some(dir)) => {
            let m = Models::load(&WeightSource::Dir(dir.to_path_buf()), plat::ENV)
                .map_err(anyhow::Error::msg)?;
            let agent = m.score(Net::PpoRnd).cloned().ok_or_else(|| {
                anyhow::anyhow!("{}: no `{}` network (`sap rl`)", dir.display(), Net::PpoRnd)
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
