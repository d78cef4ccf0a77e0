//! The gridworld run's sections and their defaults, and the method names
//! parsed into [`Method`].

use crate::aggregate::TrainConfig;
use crate::error::{Error, Result};
use crate::plan::PlannerConfig;
use crate::scorer::ScorerConfig;
use sap_datasets::ExploreConfig;
use sap_envs::gridworld::{Gridworld, GridworldConfig, LayoutId};
use serde::{Deserialize, Serialize};

/// A method this world evaluates: SAP and its no-spatial ablation planned
/// with the world's dynamics, a random policy, the oracle that plans with
/// the hidden reward, and the exploration policy itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Method {
    Sap,
    SapNospatial,
    Random,
    Oracle,
    Explore,
}

impl Method {
    /// In report order.
    pub const ALL: [Method; 5] = [
        Method::Sap,
        Method::SapNospatial,
        Method::Random,
        Method::Oracle,
        Method::Explore,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::Sap => "sap",
            Method::SapNospatial => "sap-nospatial",
            Method::Random => "random",
            Method::Oracle => "oracle",
            Method::Explore => "explore",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Error::pick_method(&Self::ALL, Method::name, name)
    }
}

method_by_name!(Method, name);

/// Evaluation knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Number of unseen layouts (`test-1` ..).
    pub test_layouts: usize,
    /// Episodes per method and layout.
    pub episodes: usize,
    /// Methods to evaluate (see [`Method`]).
    pub methods: Vec<Method>,
    /// Also evaluate on the training layout.
    pub train_layout: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            test_layouts: 5,
            episodes: 20,
            methods: Method::ALL[..4].to_vec(),
            train_layout: true,
        }
    }
}

pub const MAX_TEST_LAYOUTS: usize = 1000;

/// Everything one gridworld run needs; each section defaults to the paper's values.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridworldExperiment {
    pub env: GridworldConfig,
    pub explore: ExploreConfig,
    /// SAP's scorer network (`spatial = false`: the no-spatial ablation's).
    pub scorer_net: ScorerConfig,
    /// The scorer's aggregation fit.
    pub scorer: TrainConfig,
    pub plan: PlannerConfig,
    pub eval: EvalConfig,
}

impl GridworldExperiment {
    pub fn validate(&self) -> Result<()> {
        let section = Error::in_section::<()>;
        section("env", self.env.validate())?;
        section("explore", self.explore.validate())?;
        section("scorer", crate::scorer::validate_training(&self.scorer))?;
        section("plan", self.plan.validate())?;
        if self.scorer_net.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(Error::config(
                "scorer_net",
                "hidden widths must be in 1..=4096",
            ));
        }
        let e = &self.eval;
        if !(1..=MAX_TEST_LAYOUTS).contains(&e.test_layouts) {
            return Err(Error::config(
                "eval",
                format!(
                    "test_layouts = {} is outside 1..={MAX_TEST_LAYOUTS}",
                    e.test_layouts
                ),
            ));
        }
        Error::in_section("eval", crate::eval::check_episodes(e.episodes))?;
        Ok(())
    }

    pub fn world(&self, layout: LayoutId) -> Result<Gridworld> {
        Ok(Gridworld::new(&self.env, layout)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn experiment_validation_names_section_and_field() {
        let e = toml::from_str::<GridworldExperiment>("[eval]\nmethods = [\"sap\", \"magic\"]")
            .expect_err("bad method");
        assert!(e.to_string().contains("unknown method `magic`"), "{e}");
        let e = GridworldExperiment {
            plan: PlannerConfig {
                horizon: 0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(
            e.validate()
                .expect_err("bad horizon")
                .to_string()
                .starts_with("[plan] horizon")
        );
    }
}
