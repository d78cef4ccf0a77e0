//! The blocked-reacher experiment: exploration data on configuration A,
//! SAP's scorer on the hand's 26 voxel sub-regions, and zero-shot
//! evaluation on A-D by the steps taken to reach the goal. Planning uses the
//! shared MPC; `-perfect` methods plan with the world itself, the others with
//! the learned dynamics ([`dynamics`]).

pub mod dynamics;
pub mod explain;
pub mod rudder;

use crate::aggregate::{AggregationData, TrainConfig, TrainReport, fit_aggregation};
use crate::checkpoint::{Checked, NetCheckpoint, SAP_FILE, ScorerCheckpoint};
use crate::error::{CheckpointError, Error, Result};
use crate::eval::{MpcPolicy, Report, ReportRow, Split, by_level_and_method, summarise};
use crate::mlp::Mlp;
use crate::plan::{Dynamics, EnvDynamics, PlannerConfig, Scorer};
use crate::rollout::Explained;
use crate::rows::RowTableBuilder;
use crate::scorer::{ScoreLayout, ScorerConfig, ScoringNet, ViewScorer};
use crate::supervised::{SupervisedConfig, SupervisedReport};
use crate::weights::WeightSource;
use burn::prelude::*;
use dynamics::{FrozenVoxelDynamics, LearnedDynamics, VoxelDynamicsConfig};
use rudder::{FrozenRudder, RudderConfig, RudderPolicy};
use sap_datasets::explore::run_episode;
use sap_datasets::{
    BiasedRandomWalk, Dataset, DatasetHeader, ExploreConfig, Policy, Trajectory, UniformRandom,
    collect_dataset,
};
use sap_envs::reacher::{CONFIGS, Reacher, ReacherConfig, ReacherState, signs};
use sap_envs::{ContingentView, Env, seed};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const ENV: &str = "reacher";
/// The configuration the exploration data comes from.
pub const TRAIN_LEVEL: &str = "A";
/// What scores a plan: SAP's learned scorer, MBHP's hand-written distance
/// to the goal, or RUDDER's return decomposition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Planner {
    Sap,
    Mbhp,
    Rudder,
}

/// A method this world evaluates: a planner with the learned dynamics or
/// (`perfect`) the world's own, a random policy, or the exploration policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Plan { by: Planner, perfect: bool },
    Random,
    Explore,
}

impl Method {
    /// In report order.
    pub const ALL: [Method; 8] = [
        Method::Plan {
            by: Planner::Sap,
            perfect: false,
        },
        Method::Plan {
            by: Planner::Mbhp,
            perfect: false,
        },
        Method::Plan {
            by: Planner::Rudder,
            perfect: false,
        },
        Method::Plan {
            by: Planner::Sap,
            perfect: true,
        },
        Method::Plan {
            by: Planner::Mbhp,
            perfect: true,
        },
        Method::Plan {
            by: Planner::Rudder,
            perfect: true,
        },
        Method::Random,
        Method::Explore,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::Plan {
                by: Planner::Sap,
                perfect: false,
            } => "sap",
            Method::Plan {
                by: Planner::Mbhp,
                perfect: false,
            } => "mbhp",
            Method::Plan {
                by: Planner::Rudder,
                perfect: false,
            } => "rudder",
            Method::Plan {
                by: Planner::Sap,
                perfect: true,
            } => "sap-perfect",
            Method::Plan {
                by: Planner::Mbhp,
                perfect: true,
            } => "mbhp-perfect",
            Method::Plan {
                by: Planner::Rudder,
                perfect: true,
            } => "rudder-perfect",
            Method::Random => "random",
            Method::Explore => "explore",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Error::pick_method(&Self::ALL, Method::name, name)
    }
}
/// The networks `sap train --env reacher` trains, and their files' stems.
pub const NETS: [&str; 3] = ["sap", "dynamics", "rudder"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes per method and configuration (the issue asks for >= 50).
    pub episodes: usize,
    pub methods: Vec<String>,
    /// Configurations (`A`..`D`); the first is the training one.
    pub levels: Vec<String>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            episodes: 50,
            methods: Method::ALL[..6]
                .iter()
                .map(|m| m.name().to_string())
                .collect(),
            levels: CONFIGS.iter().map(|(n, _)| n.to_string()).collect(),
        }
    }
}

/// Everything one reacher run needs; defaults are the appendix's where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReacherExperiment {
    pub env: ReacherConfig,
    pub explore: ExploreConfig,
    /// Length of an exploration trajectory (the paper does not say).
    pub explore_steps: usize,
    /// How far along y the exploration's starts spread (metres; the
    /// paper does not say where its data starts). From the table's left
    /// only, the data hardly holds a hand low just behind a block, and the
    /// scorer's guesses there stalled SAP for hundreds of steps.
    pub explore_start_spread_m: f32,
    /// Appendix: one hidden layer of 128 units.
    pub scorer: ScorerConfig,
    /// Appendix: batch 128, entry weight 2e-5 (Adam at 1e-3, not 3e-4: see the default).
    pub train: TrainConfig,
    /// Appendix: three 3D convolutions of 16, 32, 64 channels, FC 64 encoders, FC 128.
    pub dynamics: VoxelDynamicsConfig,
    /// Appendix: Adam 3e-4, batch 64.
    pub dynamics_train: SupervisedConfig,
    /// The issue: an LSTM of 64 units.
    pub rudder: RudderConfig,
    pub rudder_train: SupervisedConfig,
    /// Appendix: horizon 8.
    pub plan: PlannerConfig,
    pub eval: EvalConfig,
}

impl Default for ReacherExperiment {
    fn default() -> Self {
        Self {
            env: ReacherConfig::default(),
            explore: ExploreConfig {
                trajectories: 8000,
                ..Default::default()
            },
            explore_steps: 200,
            explore_start_spread_m: 0.75,
            scorer: ScorerConfig {
                spatial: true,
                hidden: vec![128],
            },
            // The paper gives Adam at 3e-4 and no iteration count; 1e-3 and
            // then 1e-4 for the second half fits the labels far better in
            // the same time (see the README's reacher section).
            train: TrainConfig {
                iterations: 15000,
                batch: 128,
                lr: 1e-3,
                lr_decay_at: 7500,
                lr_after: 1e-4,
                lr_later: vec![],
                l1_weight: 2e-5,
                ..Default::default()
            },
            dynamics: VoxelDynamicsConfig::default(),
            // The appendix's batch of 64 (the iteration count is ours).
            dynamics_train: SupervisedConfig::sized(3_000, 64, 400_000),
            rudder: RudderConfig::default(),
            // Batches of whole trajectories (the counts are ours; the paper
            // gives none for RUDDER).
            rudder_train: SupervisedConfig::sized(400, 32, 100_000),
            plan: PlannerConfig {
                horizon: 8,
                samples: 256,
                discount: 1.0,
                survival_value: 0.0,
                repeat: 0.0,
                discount_over: Default::default(),
            },
            eval: EvalConfig::default(),
        }
    }
}

impl ReacherExperiment {
    pub fn validate(&self) -> Result<()> {
        let section = Error::in_section::<()>;
        section("env", self.env.validate())?;
        section("explore", self.explore.validate())?;
        section("train", crate::scorer::validate_training(&self.train))?;
        section("dynamics", self.dynamics.validate())?;
        section("dynamics_train", self.dynamics_train.validate())?;
        section("rudder", self.rudder.validate())?;
        section("rudder_train", self.rudder_train.validate())?;
        section("plan", self.plan.validate())?;
        if !(1..=self.env.max_steps).contains(&self.explore_steps) {
            return Err(Error::data(format!(
                "explore_steps = {} is outside 1..={}",
                self.explore_steps, self.env.max_steps
            )));
        }
        section(
            "explore_start_spread_m",
            self.explore_world_config().validate(),
        )?;
        if self.scorer.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(Error::config("scorer", "hidden widths must be in 1..=4096"));
        }
        let e = &self.eval;
        Error::in_section("eval", crate::eval::check_episodes(e.episodes))?;
        for m in &e.methods {
            Method::parse(m).map_err(|err| Error::config("eval", err.to_string()))?;
        }
        if let Some(l) = e
            .levels
            .iter()
            .find(|l| !CONFIGS.iter().any(|(n, _)| n == l))
        {
            return Err(Error::config(
                "eval",
                format!("unknown configuration `{l}` (A, B, C, D)"),
            ));
        }
        Ok(())
    }

    pub fn world(&self, level: &str) -> Result<Reacher> {
        Ok(Reacher::paper(&self.env, level)?)
    }

    /// The world the exploration data is collected in: [`Self::env`] with
    /// the exploration's trajectory length and spread starts.
    pub fn explore_world_config(&self) -> ReacherConfig {
        ReacherConfig {
            max_steps: self.explore_steps,
            start_spread_m: self.explore_start_spread_m,
            ..self.env.clone()
        }
    }
}

/// Collects the exploration data on configuration A, `explore_steps` per trajectory.
pub fn collect_data(
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<ReacherState>> {
    exp.validate()?;
    let config = exp.explore_world_config();
    let mut env = Reacher::paper(&config, TRAIN_LEVEL)?;
    let mut policy = BiasedRandomWalk::new(exp.explore.clone());
    let header = DatasetHeader {
        env: ENV.into(),
        level: TRAIN_LEVEL.into(),
        env_config: serde_json::to_value(&config).map_err(Error::internal)?,
        policy: serde_json::to_value(&exp.explore).map_err(Error::internal)?,
        seed,
    };
    Ok(collect_dataset(
        &mut env,
        &mut policy,
        exp.explore.trajectories,
        header,
        progress,
    )?)
}

/// The aggregation problem of a scorer of `layout` on `trajectories`: the
/// views are 0/1 voxels, so their sub-regions are kept as bytes and only
/// the distinct ones (most are empty space or solid table) at all.
pub fn aggregation(
    env: &Reacher,
    trajectories: &[Trajectory<ReacherState>],
    layout: &ScoreLayout,
) -> AggregationData<u8> {
    let mut table = RowTableBuilder::<u8>::new(layout.row_dim());
    let mut view = vec![0.0; layout.view.len()];
    let mut bytes = vec![0u8; layout.view.len()];
    let (mut step_actions, mut offsets) = (vec![], vec![0]);
    for t in trajectories {
        for (state, &a) in t.states.iter().zip(&t.actions) {
            env.write_view(state, &mut view);
            // A byte reads back as byte / 255 (`RowValue for u8`): solid is 255.
            for (b, v) in bytes.iter_mut().zip(&view) {
                *b = if *v > 0.5 { 255 } else { 0 };
            }
            for row in bytes.chunks(layout.row_dim()) {
                table.push(row);
            }
            step_actions.push(a);
        }
        offsets.push(step_actions.len());
    }
    AggregationData {
        table: table.finish(),
        rows_per_step: layout.rows_per_step(),
        actions: layout.actions,
        step_actions,
        offsets,
        labels: trajectories.iter().map(|t| t.terminal_reward).collect(),
        pad: None,
    }
}

/// Trains SAP's scorer (or, with `spatial = false`, the no-spatial one) on
/// data collected in `env`.
pub fn train_scorer(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoringNet, TrainReport)> {
    let layout = ScoreLayout {
        view: env.view_shape(),
        actions: env.spec().action_count(),
        spatial: exp.scorer.spatial,
    };
    let agg = aggregation(env, &data.trajectories, &layout);
    let model = Mlp::init(
        &layout.dims(&exp.scorer.hidden),
        seed::derive(seed, "reacher/scorer/init"),
        &Device::flex().autodiff(),
    );
    let (mlp, scale, report) = fit_aggregation(model, &agg, &exp.train, seed, progress)?;
    Ok((
        ScoringNet::new(exp.scorer.clone(), layout, scale, mlp),
        report,
    ))
}

/// MBHP's prior: each step scores the y component of its action (+-0.5).
#[derive(Debug, Clone, Copy)]
pub struct TowardsGoal;

impl Scorer<ReacherState> for TowardsGoal {
    fn score(&mut self, _states: &[ReacherState], actions: &[usize], out: &mut [f32]) {
        for (o, &a) in out.iter_mut().zip(actions) {
            *o = 0.5 * signs(a)[1] as f32;
        }
    }
}

/// Network `net` from `source` in its planning form, if present.
fn frozen<P, F>(
    source: &WeightSource,
    net: &str,
    freeze: impl FnOnce(&P) -> Result<F>,
) -> Result<Option<Arc<F>>>
where
    P: Serialize + serde::de::DeserializeOwned + Checked,
{
    let Some(ckpt) = NetCheckpoint::<P>::read(source, ENV, net)? else {
        return Ok(None);
    };
    Ok(Some(Arc::new(freeze(&ckpt.params)?)))
}

/// The trained networks a reacher evaluation can use.
#[derive(Debug, Clone, Default)]
pub struct ReacherNets {
    pub sap: Option<ScoringNet>,
    pub dynamics: Option<Arc<FrozenVoxelDynamics>>,
    pub rudder: Option<Arc<FrozenRudder>>,
}

/// The dynamics model's checkpoint in a models folder.
pub const DYNAMICS_FILE: &str = "dynamics";
/// RUDDER's LSTM.
pub const RUDDER_FILE: &str = "rudder";

impl ReacherNets {
    /// The networks in `source` that it holds (any may be absent); SAP's
    /// scorer must have been trained in `exp`'s world.
    pub fn load(source: &WeightSource, exp: &ReacherExperiment) -> Result<Self> {
        let mut nets = ReacherNets::default();
        if let Some(ckpt) = ScorerCheckpoint::read(source, SAP_FILE)? {
            let refuse = |detail: String| CheckpointError::Invalid {
                path: format!("{}/{SAP_FILE}", source.label()).into(),
                detail,
            };
            let config: ReacherConfig = serde_json::from_value(ckpt.env_config.clone())
                .map_err(|e| refuse(format!("env_config: {e}")))?;
            if ckpt.env != ENV || config != exp.env {
                Err(refuse(
                    "trained for another world than this run's [env]".into(),
                ))?;
            }
            nets.sap = Some(ckpt.net());
        }
        nets.dynamics = frozen(source, DYNAMICS_FILE, FrozenVoxelDynamics::new)?;
        nets.rudder = frozen(source, RUDDER_FILE, FrozenRudder::new)?;
        Ok(nets)
    }

    /// Whether `method` can run with these networks (`Err` names what is missing).
    pub fn check(&self, method: Method) -> Result<()> {
        let Method::Plan { by, perfect } = method else {
            return Ok(());
        };
        if by == Planner::Sap && self.sap.is_none() {
            return Err(Error::MissingNetwork("sap".into()));
        }
        if by == Planner::Rudder && self.rudder.is_none() {
            return Err(Error::MissingNetwork("rudder".into()));
        }
        if !perfect && self.dynamics.is_none() {
            return Err(Error::MissingNetwork("dynamics".into()));
        }
        Ok(())
    }
}

/// The agent of `method` in `env`.
pub fn agent_for(
    method: Method,
    exp: &ReacherExperiment,
    env: &Reacher,
    nets: &ReacherNets,
) -> Result<Box<dyn Explained<Reacher>>> {
    nets.check(method)?;
    // Planning never stops at the goal plane: plans that cross it early
    // would be cut short and lose the scores of their later steps.
    let world = env.without_goal();
    let dynamics = |perfect: bool| -> Result<Box<dyn Dynamics<ReacherState>>> {
        Ok(match (perfect, &nets.dynamics) {
            (true, _) => Box::new(EnvDynamics::new(world.clone())),
            (false, Some(net)) => Box::new(LearnedDynamics::new(world.clone(), net.clone())?),
            (false, None) => return Err(Error::MissingNetwork("dynamics".into())),
        })
    };
    let mpc = |scorer: Box<dyn Scorer<ReacherState>>,
               perfect: bool|
     -> Result<Box<dyn Explained<Reacher>>> {
        Ok(Box::new(MpcPolicy::new(
            exp.plan.clone(),
            scorer,
            dynamics(perfect)?,
        )))
    };
    let sap = || -> Result<Box<dyn Scorer<ReacherState>>> {
        let net = nets
            .sap
            .as_ref()
            .ok_or_else(|| Error::MissingNetwork("sap".into()))?;
        Ok(Box::new(ViewScorer::new(env.clone(), net.clone())?))
    };
    let rudder = |perfect: bool| -> Result<Box<dyn Explained<Reacher>>> {
        let net = nets
            .rudder
            .clone()
            .ok_or_else(|| Error::MissingNetwork("rudder".into()))?;
        Ok(Box::new(RudderPolicy::new(
            exp.plan.clone(),
            env,
            net,
            dynamics(perfect)?,
        )?))
    };
    match method {
        Method::Plan {
            by: Planner::Sap,
            perfect,
        } => mpc(sap()?, perfect),
        Method::Plan {
            by: Planner::Mbhp,
            perfect,
        } => mpc(Box::new(TowardsGoal), perfect),
        Method::Plan {
            by: Planner::Rudder,
            perfect,
        } => rudder(perfect),
        Method::Random => Ok(Box::new(UniformRandom)),
        Method::Explore => Ok(Box::new(BiasedRandomWalk::new(exp.explore.clone()))),
    }
}

/// Steps each episode took to reach the goal (the time limit when it did not).
pub fn episode_steps(
    env: &mut Reacher,
    policy: &mut dyn Policy<Reacher>,
    episodes: usize,
    seed: u64,
) -> Result<Vec<f32>> {
    (0..episodes)
        .map(|i| {
            run_episode(env, policy, seed::nth(seed, i as u64))
                .map(|t| t.len() as f32)
                .map_err(Error::from)
        })
        .collect()
}

/// Evaluates every configured method on every configured level (the same
/// start states for every method: episodes are seeded by level and index),
/// two (method, level) jobs at a time; `progress` hears each finished row's
/// steps (rows take minutes, and the report comes when all are done).
pub fn evaluate(
    exp: &ReacherExperiment,
    nets: &ReacherNets,
    seed: u64,
    progress: &(dyn Fn(&str, &str, &[f32]) + Sync),
) -> Result<Report> {
    exp.validate()?;
    let methods = exp
        .eval
        .methods
        .iter()
        .map(|m| Method::parse(m))
        .collect::<Result<Vec<_>>>()?;
    for &m in &methods {
        nets.check(m)?;
    }
    let results = by_level_and_method(&methods, &exp.eval.levels, 2, |&method, level| {
        let mut env = exp.world(level)?;
        let mut policy = agent_for(method, exp, &env, nets)?;
        let steps = episode_steps(
            &mut env,
            policy.as_mut(),
            exp.eval.episodes,
            seed::derive(seed, &format!("eval/{level}")),
        )?;
        progress(method.name(), level, &steps);
        Ok(steps)
    })?;
    let mut report = Report::default();
    for (m, method) in methods.iter().enumerate() {
        for (level, steps) in exp.eval.levels.iter().zip(&results) {
            let split = if level == TRAIN_LEVEL {
                Split::Train
            } else {
                Split::Test
            };
            report.rows.push(ReportRow::new(
                ENV,
                method.name(),
                level,
                split,
                "steps",
                summarise(&steps[m]),
            ));
        }
    }
    Ok(report)
}

/// Trains RUDDER's LSTM on `data` (collected in `env`).
pub fn train_rudder(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(rudder::RudderParams, SupervisedReport)> {
    let sequences = rudder::sequences(env, &data.trajectories);
    rudder::train_rudder(&sequences, &exp.rudder, &exp.rudder_train, seed, progress)
}

/// Trains the dynamics model on `data` (collected in `env`).
pub fn train_dynamics(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(dynamics::VoxelDynamicsParams, SupervisedReport)> {
    dynamics::train_dynamics(
        env,
        &dynamics::transitions(&data.trajectories),
        &exp.dynamics,
        &exp.dynamics_train,
        seed,
        progress,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_section_and_field() {
        let mut e = ReacherExperiment::default();
        e.eval.levels.push("E".into());
        assert!(
            e.validate()
                .expect_err("bad level")
                .to_string()
                .contains("`E`")
        );
        let e = ReacherExperiment {
            explore_steps: 0,
            ..Default::default()
        };
        assert!(
            e.validate()
                .expect_err("zero")
                .to_string()
                .contains("explore_steps")
        );
        let e = ReacherExperiment {
            explore_start_spread_m: 0.9,
            ..Default::default()
        };
        let err = e.validate().expect_err("starts beyond the goal");
        assert!(
            err.to_string().contains("[explore_start_spread_m]")
                && err.to_string().contains("goal"),
            "{err}"
        );
    }

    /// The default run at a glance: exploration on A, SAP's scorer, and with
    /// the world as dynamics SAP reaches the goal in fewer steps than MBHP's
    /// prior, on A and on the unseen C (6 episodes each, the same starts).
    #[test]
    fn sap_reaches_the_goal_in_fewer_steps_than_mbhp() {
        let mut exp = ReacherExperiment::default();
        exp.plan.samples = 128;
        let data = collect_data(&exp, 3, &mut |_| {}).expect("collects");
        assert!(
            data.trajectories.iter().any(|t| t.terminated),
            "some runs reach the goal"
        );
        let env = exp.world(TRAIN_LEVEL).expect("A");
        let (net, report) = train_scorer(&data, &env, &exp, 3, &mut |_, _| {}).expect("trains");
        let mean = |method: &str, level: &str| {
            let mut env = exp.world(level).expect("level");
            let nets = ReacherNets {
                sap: Some(net.clone()),
                ..Default::default()
            };
            let method = Method::parse(method).expect("a method");
            let mut p = agent_for(method, &exp, &env, &nets).expect("agent");
            let s = episode_steps(&mut env, p.as_mut(), 6, 9).expect("runs");
            s.iter().sum::<f32>() / s.len() as f32
        };
        for level in ["A", "C"] {
            let (sap, mbhp) = (mean("sap-perfect", level), mean("mbhp-perfect", level));
            eprintln!(
                "reacher {level}: sap-perfect {sap} steps, mbhp-perfect {mbhp} (fit RMSE {})",
                report.fit_rmse
            );
            assert!(sap < mbhp, "steps on {level}: sap {sap}, mbhp {mbhp}");
        }
    }
}
