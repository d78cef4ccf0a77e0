//! Exploration data on the platformer, collected in our engine or on the
//! real game, and the worlds the pipeline builds for it: the real game's
//! stage under `[env]`'s wrappers, and the world a dataset was collected in,
//! rebuilt from its header.

use super::agent::agent_for;
use super::config::PlatformerExperiment;
use super::{ENV, NES_ENV};
use crate::error::{Error, Result};
use sap_datasets::platformer::Runner;
#[cfg(test)]
use sap_datasets::platformer::RunnerConfig;
use sap_datasets::{Dataset, DatasetHeader, collect_dataset, collect_parallel};
use sap_envs::level::Level;
use sap_envs::level::{self as levels, Format};
use sap_envs::nes::{NesConfig, NesMario, NesStep, Rom, Stage};
use sap_envs::platformer::{Platformer, PlatformerConfig, PlatformerState};
use sap_envs::seed;
use serde_json::json;

/// Collects the exploration data on `level`. The header keeps the level's
/// canonical text, so the dataset rebuilds its world without the file.
pub fn collect_data(
    exp: &PlatformerExperiment,
    level: Level,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<PlatformerState>> {
    let policy = serde_json::to_value(&exp.explore).map_err(Error::internal)?;
    collect_on(exp, level, (seed, policy), progress, |_| {
        Ok(Runner::new(exp.explore.clone()))
    })
}

/// Near-optimal trajectories of `level` for privileged behaviour cloning:
/// the `oracle`, MPC with the engine itself as the dynamics and the true
/// reward (the distance each step gains) as the score, acting in the world
/// with its sticky actions on; `exp.explore.trajectories` episodes. The
/// header names the planner.
pub fn privileged_data(
    exp: &PlatformerExperiment,
    level: Level,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<PlatformerState>> {
    use super::config::{Method, Score};
    let planner = Method::Mpc {
        score: Score::Oracle,
        perfect: true,
        horizon: None,
    };
    let policy = json!({ "privileged": "oracle", "plan": exp.plan });
    collect_on(exp, level, (seed, policy), progress, |env| {
        agent_for(&planner, exp, env, &Default::default())
    })
}

/// The paper's exploration data: a PPO agent trained on RND curiosity alone
/// and stopped early (`sap rl` with `[ppo] ext_coef = 0`), acting
/// epsilon-greedily under the `[explore]` schedule (the paper: 0.4, then 0.2),
/// for `exp.explore.trajectories` episodes. The header names the agent.
pub fn rnd_data(
    exp: &PlatformerExperiment,
    level: Level,
    seed: u64,
    agent: &crate::checkpoint::NetCheckpoint<crate::platformer::net::ScoreCnnParams>,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<PlatformerState>> {
    let policy = json!({
        "rnd": { "level": agent.level, "seed": agent.seed, "train": agent.train },
        "explore": exp.explore,
    });
    collect_on(exp, level, (seed, policy), progress, |_| {
        super::rl::EpsilonGreedy::new(&agent.params, exp.explore.clone())
    })
}

/// `exp.explore.trajectories` episodes of the policy `make` builds, in
/// `level`'s world; `policy` is what the header says of it.
fn collect_on<P: sap_datasets::Policy<Platformer>>(
    exp: &PlatformerExperiment,
    level: Level,
    (seed, policy): (u64, serde_json::Value),
    progress: &mut dyn FnMut(usize),
    make: impl FnOnce(&Platformer) -> Result<P>,
) -> Result<Dataset<PlatformerState>> {
    exp.validate()?;
    let name = level.name.clone();
    let layout = level.to_canonical();
    let mut env = exp.world(level)?;
    let mut agent = make(&env)?;
    let header = DatasetHeader {
        env: ENV.into(),
        level: name,
        env_config: json!({ "env": exp.env, "layout": layout }),
        policy,
        seed,
    };
    let n = exp.explore.trajectories;
    Ok(collect_dataset(&mut env, &mut agent, n, header, progress)?)
}

/// Collects the exploration data on a stage of the real game, on all cores
/// (the emulator steps ~150 agent steps a second per core), keeping each
/// step as a compact [`NesStep`]. The same seed gives the same data however
/// many cores share the work.
pub fn collect_nes(
    exp: &PlatformerExperiment,
    rom: &Rom,
    stage: Stage,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<NesStep>> {
    exp.validate()?;
    let world = nes_world(exp, rom, stage)?;
    let header = DatasetHeader {
        env: NES_ENV.into(),
        level: stage.name(),
        env_config: json!({ "env": world.config() }),
        policy: serde_json::to_value(&exp.explore).map_err(Error::internal)?,
        seed,
    };
    let make = || Ok((world.clone(), Runner::new(exp.explore.clone())));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let trajectories = collect_parallel(
        &make,
        exp.explore.trajectories,
        seed::derive(seed, "explore"),
        threads,
        &NesStep::of,
        progress,
    )?;
    Ok(Dataset {
        header,
        trajectories,
    })
}

/// The real game's world for `stage` under the `[env]` section's agent-step
/// wrappers (frames per step, sticky actions, time limit); the rest of
/// `[env]` is our engine's physics and does not apply to the NES.
pub fn nes_world(exp: &PlatformerExperiment, rom: &Rom, stage: Stage) -> Result<NesMario> {
    let config = NesConfig {
        frames_per_step: exp.env.frames_per_step,
        sticky: exp.env.sticky,
        max_steps: exp.env.max_steps,
    };
    Ok(NesMario::new(rom, stage, config)?)
}

/// Rebuilds the world a dataset was collected in, from its header.
pub fn dataset_world(data: &Dataset<PlatformerState>) -> Result<Platformer> {
    let c = &data.header.env_config;
    let config: PlatformerConfig = serde_json::from_value(c["env"].clone())
        .map_err(|e| Error::data(format!("dataset header: env config: {e}")))?;
    let text = c["layout"]
        .as_str()
        .ok_or_else(|| Error::data("dataset header: no level layout"))?;
    let level = levels::parse(text, &data.header.level, Some(Format::Canonical))
        .map_err(|p| Error::data(format!("dataset header: level layout: {}", p[0])))?;
    Ok(Platformer::new(level, config)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::Env;

    #[test]
    fn collected_data_replays_in_the_world_its_header_rebuilds() {
        let exp = PlatformerExperiment {
            explore: RunnerConfig {
                trajectories: 4,
                ..Default::default()
            },
            ..Default::default()
        };
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = collect_data(&exp, level, 5, &mut |_| {}).expect("collects");
        let bytes = data.to_bytes().expect("encodes");
        let back =
            Dataset::<PlatformerState>::from_bytes(&bytes, "mem".as_ref(), ENV).expect("decodes");
        assert_eq!(back, data);
        let mut env = dataset_world(&back).expect("world");
        // Every stored step replays exactly from the stored state before it.
        for t in &back.trajectories {
            for (i, &a) in t.actions.iter().enumerate() {
                env.set_state(&t.states[i]).expect("own state");
                env.advance(usize::from(a)).expect("steps");
                assert_eq!(env.state(), Some(&t.states[i + 1]));
            }
        }
    }
}
