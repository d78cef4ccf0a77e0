//! The reacher run's sections and their defaults, and the method names
//! parsed into [`Method`].

use super::dynamics::VoxelDynamicsConfig;
use super::rudder::RudderConfig;
use crate::aggregate::TrainConfig;
use crate::error::{Error, Result};
use crate::plan::PlannerConfig;
use crate::scorer::ScorerConfig;
use crate::supervised::SupervisedConfig;
use sap_datasets::ExploreConfig;
use sap_envs::reacher::{CONFIGS, Reacher, ReacherConfig};
use serde::{Deserialize, Serialize};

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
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

method_by_name!(Method, name);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes per method and configuration (the issue asks for >= 50).
    pub episodes: usize,
    pub methods: Vec<Method>,
    /// Configurations (`A`..`D`); the first is the training one.
    pub levels: Vec<String>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            episodes: 50,
            methods: Method::ALL[..6].to_vec(),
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
    /// SAP's scorer network; appendix: one hidden layer of 128 units.
    pub scorer_net: ScorerConfig,
    /// The scorer's aggregation fit; appendix: batch 128, entry weight 2e-5
    /// (Adam at 1e-3, not 3e-4: see the default).
    pub scorer: TrainConfig,
    /// Appendix: three 3D convolutions of 16, 32, 64 channels, FC 64 encoders, FC 128.
    pub dynamics_net: VoxelDynamicsConfig,
    /// The dynamics model's fit; appendix: Adam 3e-4, batch 64.
    pub dynamics: SupervisedConfig,
    /// The issue: an LSTM of 64 units.
    pub rudder_net: RudderConfig,
    /// RUDDER's fit.
    pub rudder: SupervisedConfig,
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
            scorer_net: ScorerConfig {
                spatial: true,
                hidden: vec![128],
            },
            // The paper gives Adam at 3e-4 and no iteration count; 1e-3 and
            // then 1e-4 for the second half fits the labels far better in
            // the same time (see the README's reacher section).
            scorer: TrainConfig {
                iterations: 15000,
                batch: 128,
                lr: 1e-3,
                lr_decay_at: 7500,
                lr_after: 1e-4,
                lr_later: vec![],
                l1_weight: 2e-5,
                ..Default::default()
            },
            dynamics_net: VoxelDynamicsConfig::default(),
            // The appendix's batch of 64 (the iteration count is ours).
            dynamics: SupervisedConfig::sized(3_000, 64, 400_000),
            rudder_net: RudderConfig::default(),
            // Batches of whole trajectories (the counts are ours; the paper
            // gives none for RUDDER).
            rudder: SupervisedConfig::sized(400, 32, 100_000),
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
        section("scorer", crate::scorer::validate_training(&self.scorer))?;
        section("dynamics_net", self.dynamics_net.validate())?;
        section("dynamics", self.dynamics.validate())?;
        section("rudder_net", self.rudder_net.validate())?;
        section("rudder", self.rudder.validate())?;
        section("plan", self.plan.validate())?;
        if !(1..=self.env.max_steps).contains(&self.explore_steps) {
            return Err(Error::config(
                "explore_steps",
                format!(
                    "{} is outside 1..={} ([env] max_steps)",
                    self.explore_steps, self.env.max_steps
                ),
            ));
        }
        section(
            "explore_start_spread_m",
            self.explore_world_config().validate(),
        )?;
        if self.scorer_net.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(Error::config(
                "scorer_net",
                "hidden widths must be in 1..=4096",
            ));
        }
        let e = &self.eval;
        Error::in_section("eval", crate::eval::check_episodes(e.episodes))?;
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
}
