//! SAP on the Mario-like world: the experiment's config sections and the
//! collection of exploration data here; the networks' training data
//! ([`data`]), their trainers ([`train`]), the planning and cloning policies
//! ([`policy`]), training and evaluation end to end with checkpoints
//! ([`experiment`]) and what the explorer shows of a scorer ([`visual`]).

use crate::cnn::DynamicsCnnConfig;
use crate::plan::{DiscountOver, PlannerConfig};
use sap_datasets::label::LabelConfig;
use sap_datasets::platformer::{Runner, RunnerConfig};
use sap_datasets::{Dataset, DatasetHeader, collect_dataset, collect_parallel};
use sap_envs::level::{self, Format, Level};
use sap_envs::nes::{NesConfig, NesMario, NesStep, Rom, Stage};
use sap_envs::platformer::{Platformer, PlatformerConfig, PlatformerState};
use sap_envs::seed;
use serde::{Deserialize, Serialize};
use serde_json::json;

pub mod data;
pub mod experiment;
pub mod policy;
pub mod rollout;
pub mod train;
pub mod visual;

pub const ENV: &str = "platformer";
/// The real game's name (`sap_envs::nes`), trained and evaluated by the same code.
pub const NES_ENV: &str = "nes";

/// Everything one platformer run needs. Each section defaults to the paper's
/// values, except the switches where the authors' code differs from the text
/// and measured better here (exploration, labels, view, dynamics input and
/// data, planner; docs/research-log.md); `--config paper` restores the text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlatformerExperiment {
    pub env: PlatformerConfig,
    pub explore: RunnerConfig,
    pub label: LabelConfig,
    pub view: data::ViewConfig,
    pub scorer: experiment::ScorerTrainConfig,
    pub dynamics_net: DynamicsCnnConfig,
    pub dynamics: train::DynamicsTrainConfig,
    pub dynamics_data: data::DynamicsDataConfig,
    pub bc: train::CloneTrainConfig,
    #[serde(default = "mario_plan", deserialize_with = "plan_over_mario_defaults")]
    pub plan: PlannerConfig,
    pub eval: experiment::EvalConfig,
}

impl Default for PlatformerExperiment {
    fn default() -> Self {
        Self {
            env: Default::default(),
            explore: Default::default(),
            label: Default::default(),
            view: Default::default(),
            scorer: Default::default(),
            // The authors' newest frame (the net's own default, the paper's
            // stack, is what checkpoints without the field were trained on).
            dynamics_net: DynamicsCnnConfig {
                frames: sap_envs::platformer::Frames::Newest,
                ..Default::default()
            },
            dynamics: Default::default(),
            dynamics_data: Default::default(),
            bc: Default::default(),
            plan: mario_plan(),
            eval: Default::default(),
        }
    }
}

/// The Mario appendix's MPC (128 random sequences, horizon 10, discount
/// 0.95) as the authors' code runs it, which measured better here: the
/// discount falls to 0.95 over the whole horizon and a sampled action repeats
/// the previous one with probability 0.2. [`mario_plan_paper`] is the text's.
pub fn mario_plan() -> PlannerConfig {
    PlannerConfig {
        repeat: 0.2,
        discount_over: DiscountOver::Horizon,
        ..mario_plan_paper()
    }
}

/// The Mario appendix's MPC as its text gives it: discount 0.95 per step,
/// independent actions.
pub fn mario_plan_paper() -> PlannerConfig {
    PlannerConfig {
        horizon: 10,
        samples: 128,
        discount: 0.95,
        survival_value: 0.0,
        repeat: 0.0,
        discount_over: DiscountOver::Step,
    }
}

/// A `[plan]` section read over [`mario_plan`]'s values, so a partial section
/// keeps the Mario defaults of the fields it leaves out (not the gridworld's).
fn plan_over_mario_defaults<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<PlannerConfig, D::Error> {
    use serde::de::Error;
    let given = serde_json::Value::deserialize(d)?;
    let mut merged = serde_json::to_value(mario_plan()).map_err(D::Error::custom)?;
    match (merged.as_object_mut(), given.as_object()) {
        (Some(m), Some(g)) => m.extend(g.clone()),
        _ => return Err(D::Error::custom("[plan] must be a table")),
    }
    serde_json::from_value(merged).map_err(D::Error::custom)
}

impl PlatformerExperiment {
    pub fn validate(&self) -> Result<(), String> {
        let section = |name: &str, r: Result<(), String>| r.map_err(|e| format!("[{name}] {e}"));
        section("env", self.env.validate())?;
        section("explore", self.explore.validate())?;
        section("label", self.label.validate())?;
        section("scorer", self.scorer.train_config().validate())?;
        section("dynamics_net", self.dynamics_net.validate())?;
        section("dynamics", self.dynamics.validate())?;
        section("dynamics_data", self.dynamics_data.validate())?;
        section("bc", self.bc.validate())?;
        section("plan", self.plan.validate())?;
        section("eval", self.eval.validate())
    }

    pub fn world(&self, level: Level) -> Result<Platformer, String> {
        Platformer::new(level, self.env.clone())
    }
}

/// Collects the exploration data on `level`. The header keeps the level's
/// canonical text, so the dataset rebuilds its world without the file.
pub fn collect_data(
    exp: &PlatformerExperiment,
    level: Level,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<PlatformerState>, String> {
    exp.validate()?;
    let name = level.name.clone();
    let layout = level.to_canonical();
    let mut env = exp.world(level)?;
    let mut policy = Runner::new(exp.explore.clone());
    let header = DatasetHeader {
        env: ENV.into(),
        level: name,
        env_config: json!({ "env": exp.env, "layout": layout }),
        policy: serde_json::to_value(&exp.explore).map_err(|e| e.to_string())?,
        seed,
    };
    let n = exp.explore.trajectories;
    collect_dataset(&mut env, &mut policy, n, header, progress)
}

/// The real game's world for `stage` under the `[env]` section's agent-step
/// wrappers (frames per step, sticky actions, time limit); the rest of
/// `[env]` is our engine's physics and does not apply to the NES.
pub fn nes_world(exp: &PlatformerExperiment, rom: &Rom, stage: Stage) -> Result<NesMario, String> {
    let config = NesConfig {
        frames_per_step: exp.env.frames_per_step,
        sticky: exp.env.sticky,
        max_steps: exp.env.max_steps,
    };
    NesMario::new(rom, stage, config).map_err(|e| e.to_string())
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
) -> Result<Dataset<NesStep>, String> {
    exp.validate()?;
    let world = nes_world(exp, rom, stage)?;
    let header = DatasetHeader {
        env: NES_ENV.into(),
        level: stage.name(),
        env_config: json!({ "env": world.config() }),
        policy: serde_json::to_value(&exp.explore).map_err(|e| e.to_string())?,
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

/// Rebuilds the world a dataset was collected in, from its header.
pub fn dataset_world(data: &Dataset<PlatformerState>) -> Result<Platformer, String> {
    let c = &data.header.env_config;
    let config: PlatformerConfig = serde_json::from_value(c["env"].clone())
        .map_err(|e| format!("dataset header: env config: {e}"))?;
    let text = c["layout"]
        .as_str()
        .ok_or("dataset header: no level layout")?;
    let level = level::parse(text, &data.header.level, Some(Format::Canonical))
        .map_err(|p| format!("dataset header: level layout: {}", p[0]))?;
    Platformer::new(level, config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sap_envs::Env;

    #[test]
    fn bad_network_shapes_are_config_errors() {
        let mut e = PlatformerExperiment::default();
        e.dynamics_net.horizon = 0;
        assert!(
            e.validate()
                .expect_err("horizon")
                .starts_with("[dynamics_net] horizon")
        );
        e.dynamics_net.horizon = 10;
        e.dynamics_net.history = 7;
        assert!(e.validate().is_err());
    }

    #[test]
    fn a_partial_plan_section_keeps_the_mario_defaults() {
        let e: PlatformerExperiment = toml_like(r#"{"plan": {"horizon": 8}}"#);
        assert_eq!(
            e.plan,
            PlannerConfig {
                horizon: 8,
                ..mario_plan()
            }
        );
        let bad = serde_json::from_str::<PlatformerExperiment>(r#"{"plan": {"horizn": 8}}"#);
        assert!(
            bad.expect_err("unknown field")
                .to_string()
                .contains("horizn")
        );
    }

    fn toml_like(json: &str) -> PlatformerExperiment {
        serde_json::from_str(json).expect("parses")
    }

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
