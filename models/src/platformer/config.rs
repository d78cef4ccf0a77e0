//! The platformer experiment's config: one section per part of the
//! pipeline, each defaulting to the paper's values or, where the authors'
//! code differs from the text and measured better here, to theirs.

use super::darla::DarlaConfig;
use super::data;
use super::models::Net;
use super::net::DynamicsCnnConfig;
use super::policy::PerfectFrames;
use super::ppo::PpoConfig;
use super::rudder::RudderCnnConfig;
use crate::aggregate::{FitLoss, Intercept, MAX_ITERATIONS, TrainConfig, Trainer};
use crate::error::{Error, Result};
use crate::plan::{DiscountOver, PlannerConfig};
use crate::supervised::SupervisedConfig;
use sap_datasets::label::LabelConfig;
use sap_datasets::platformer::RunnerConfig;
use sap_envs::Invalid;
use sap_envs::level::Level;
use sap_envs::platformer::{Platformer, PlatformerConfig};
use serde::{Deserialize, Serialize};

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
    pub nospatial_net: NoSpatialConfig,
    pub ensemble: EnsembleConfig,
    /// The scoring CNN's aggregation fit: the Mario appendix's Adam at 3e-4
    /// and L1 weight 1e-4, with 1500 batches of 64 trajectories (the paper
    /// gives a batch of 256 and no count; see `mario_scorer_training`).
    pub scorer: TrainConfig,
    pub dynamics_net: DynamicsCnnConfig,
    pub dynamics: SupervisedConfig,
    pub dynamics_data: data::DynamicsDataConfig,
    pub bc: SupervisedConfig,
    /// RUDDER's network (`[rudder_net]`) and its training (`[rudder]`: the
    /// appendix's batch 256, lr 2e-4, weight decay 5e-3).
    pub rudder_net: RudderCnnConfig,
    pub rudder: SupervisedConfig,
    /// DARLA's networks (`[darla_net]`) and its three loops: the DAE
    /// (`[darla_dae]`: batch 64, lr 1e-3; its `samples` are the frames drawn),
    /// the VAE (`[darla_vae]`: batch 64, lr 1e-4) and the cloning head
    /// (`[darla_bc]`: behaviour cloning's batch of 256).
    pub darla_net: DarlaConfig,
    pub darla_dae: SupervisedConfig,
    pub darla_vae: SupervisedConfig,
    pub darla_bc: SupervisedConfig,
    /// PPO with RND (`sap rl`), trained by interacting with the level.
    pub ppo: PpoConfig,
    pub plan: PlannerConfig,
    pub eval: EvalConfig,
    pub probe: ProbeConfig,
}

impl Default for PlatformerExperiment {
    fn default() -> Self {
        Self {
            env: Default::default(),
            explore: Default::default(),
            label: Default::default(),
            view: Default::default(),
            nospatial_net: Default::default(),
            ensemble: Default::default(),
            scorer: mario_scorer_training(),
            // The authors' newest frame (the net's own default, the paper's
            // stack, is what checkpoints without the field were trained on).
            dynamics_net: DynamicsCnnConfig {
                frames: sap_envs::platformer::Frames::Newest,
                ..Default::default()
            },
            // The dynamics model: the appendix's batch of 64.
            dynamics: SupervisedConfig::sized(20_000, 64, 200_000),
            dynamics_data: Default::default(),
            // Behaviour cloning: the scorer's batch of 256.
            bc: SupervisedConfig::sized(6_000, 256, 150_000),
            rudder_net: RudderCnnConfig::default(),
            rudder: mario_rudder_training(),
            darla_net: DarlaConfig::default(),
            darla_dae: SupervisedConfig {
                lr: 1e-3,
                ..SupervisedConfig::sized(10_000, 64, 150_000)
            },
            darla_vae: SupervisedConfig {
                lr: 1e-4,
                ..SupervisedConfig::sized(20_000, 64, 150_000)
            },
            darla_bc: SupervisedConfig::sized(6_000, 256, 150_000),
            ppo: mario_ppo(),
            plan: mario_plan(),
            eval: Default::default(),
            probe: Default::default(),
        }
    }
}

/// The scorer's training on this world (`[scorer]`; the Mario appendix):
/// Adam at 3e-4 without decay, L1 weight 1e-4. The paper gives no iteration
/// count for Mario, and a batch of 256 trajectories. In equal time on this
/// machine (12.5 minutes), 1500 batches of 64 fitted the 1-1 labels better
/// than 500 of 256 (RMSE 303 against 364) and only that scorer planned past
/// the first pipe of 1-1 (README, "SAP on the Mario-like world"), so the
/// default takes more, smaller steps; `batch = 256` gives the paper's.
pub fn mario_scorer_training() -> TrainConfig {
    TrainConfig {
        iterations: 1500,
        batch: 64,
        lr: 3e-4,
        lr_decay_at: MAX_ITERATIONS,
        lr_after: 3e-4,
        lr_later: vec![],
        l1_weight: 1e-4,
        loss: FitLoss::L2,
        intercept: Intercept::None,
        log_every: 50,
        holdout: 0.0,
        trainer: Trainer::Burn,
    }
}

/// RUDDER's training on this world (`[rudder]`): the appendix's Adam at 2e-4
/// with weight decay 5e-3, on batches of 32 trajectories rather than its 256.
/// Its LSTM runs as many steps as a batch's longest trajectory (up to 1000
/// here), so a batch of 256 long ones takes a minute on this machine and the
/// appendix's batch averages about 11 s per step against 0.6 s for 32; the
/// paper gives no step count, and 2000 steps of 32 take about 20 minutes.
pub fn mario_rudder_training() -> SupervisedConfig {
    SupervisedConfig {
        lr: 2e-4,
        weight_decay: 5e-3,
        log_every: 50,
        ..SupervisedConfig::sized(2_000, 32, 3_000)
    }
}

/// PPO with RND on this world (`[ppo]`): the authors' RND settings, with a
/// budget of 4e6 environment steps (the paper's RL baseline: 1e7), which
/// fits in about 90 minutes of training on this machine beside other work
/// (docs/results.md).
pub fn mario_ppo() -> PpoConfig {
    PpoConfig {
        steps: 4_000_000,
        ..PpoConfig::default()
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

impl PlatformerExperiment {
    /// The scoring CNN of a view kind under this config: SAP's on the
    /// sub-regions, the no-spatial ablation's (`[nospatial_net]`) on the whole view.
    pub fn score_net(&self, kind: data::ViewKind) -> super::net::ScoreCnnConfig {
        super::fit::score_cnn_config(kind, self.view, self.nospatial_net.hidden)
    }

    pub fn validate(&self) -> Result<()> {
        let section = Error::in_section::<()>;
        section("env", self.env.validate())?;
        section("explore", self.explore.validate())?;
        section("label", self.label.validate())?;
        section("ensemble", self.ensemble.validate())?;
        section("scorer", self.scorer.validate())?;
        section("dynamics_net", self.dynamics_net.validate())?;
        section("dynamics", self.dynamics.validate())?;
        section("dynamics_data", self.dynamics_data.validate())?;
        section("bc", self.bc.validate())?;
        section("rudder_net", self.rudder_net.validate())?;
        section("rudder", self.rudder.validate())?;
        section("darla_net", self.darla_net.validate())?;
        section("darla_dae", self.darla_dae.validate())?;
        section("darla_vae", self.darla_vae.validate())?;
        section("darla_bc", self.darla_bc.validate())?;
        section("ppo", self.ppo.validate())?;
        section("plan", self.plan.validate())?;
        section("nospatial_net", self.nospatial_net.validate())?;
        section("eval", self.eval.validate())?;
        section("probe", self.probe.validate())
    }

    pub fn world(&self, level: Level) -> Result<Platformer> {
        Ok(Platformer::new(level, self.env.clone())?)
    }
}
/// The evaluation's settings (`[eval]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    pub methods: Vec<Method>,
    /// Episodes per method and level (issue: at least 30).
    pub episodes: usize,
    /// What learned scorers see under `-perfect` dynamics: `"frozen"` (the
    /// decision's frame, re-cut where the engine moves the agent) or
    /// `"real"` (each imagined step's rendered frame, as the authors' code).
    pub perfect_frames: PerfectFrames,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            methods: Method::list(&["sap", "mbhp", "sap-nospatial", "bc", "explore"])
                .expect("known methods"),
            episodes: 30,
            perfect_frames: PerfectFrames::Frozen,
        }
    }
}

impl EvalConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        crate::eval::check_episodes(self.episodes)
    }
}
/// The no-spatial ablation's scorer (`[nospatial_net]`): the appendix's layers on
/// the whole 36x36 view, one score per action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoSpatialConfig {
    /// Units of its hidden layer: 128, SAP's own, gives it 168,125
    /// parameters against SAP's 25,184; 18 gives it SAP's count (24,905).
    pub hidden: usize,
}

impl Default for NoSpatialConfig {
    fn default() -> Self {
        Self { hidden: 128 }
    }
}

impl NoSpatialConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=4096).contains(&self.hidden) {
            return Err(Invalid(format!(
                "hidden = {} is outside 1..=4096",
                self.hidden
            )));
        }
        Ok(())
    }
}

/// The scorer ensemble (`[ensemble]`, the `sap-ensemble` network and
/// method): SAP's scorer and `members - 1` more fitted to the same cut
/// labels from other seeds (initial weights, batches); the method plans with
/// the mean of their scores, which averages out what one fit learned by chance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnsembleConfig {
    /// Scorers in the mean, SAP's own included (the network holds the rest).
    pub members: usize,
}

impl Default for EnsembleConfig {
    fn default() -> Self {
        Self { members: 3 }
    }
}

/// Most scorers one ensemble averages: each costs a scorer's training and
/// multiplies the planner's scoring work.
pub const MAX_MEMBERS: usize = 16;

impl EnsembleConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(2..=MAX_MEMBERS).contains(&self.members) {
            return Err(Invalid(format!(
                "members = {} is outside 2..={MAX_MEMBERS}",
                self.members
            )));
        }
        Ok(())
    }
}

/// The score probes' settings (`[probe]`, `sap probe`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProbeConfig {
    /// Whose one-step scores are probed: `sap`, `sap-nospatial` (their
    /// scorers), `mbhp` (its rightward prior), `bc` and the other cloned
    /// policies (their logits).
    pub methods: Vec<Method>,
    /// The policies whose visited states are probed: `explore` (the
    /// exploration policy the data came from) and any planner (`sap`, ...).
    pub visitors: Vec<Method>,
    /// Episodes each visitor runs per level.
    pub episodes: usize,
    /// States drawn from each of those episodes (all of a shorter one).
    pub states_per_episode: usize,
    /// Agent steps each action is held from a drawn state.
    pub hold: usize,
    /// The region probe: at each drawn state, SAP's planner decides again
    /// with each sub-region's score left out in turn (nine decisions a state).
    pub regions: bool,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self {
            methods: Method::list(&["sap", "sap-nospatial", "bc", "mbhp"]).expect("known methods"),
            visitors: Method::list(&["explore", "sap"]).expect("known methods"),
            episodes: 4,
            states_per_episode: 100,
            hold: 8,
            regions: true,
        }
    }
}

/// Bounds that keep one probe run's work finite.
pub const MAX_PROBE_STATES: usize = 10_000;
pub const MAX_HOLD: usize = 100;

impl ProbeConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        for m in &self.methods {
            m.check_one_step().map_err(|e| Invalid(e.to_string()))?;
        }
        if self.methods.is_empty() || self.visitors.is_empty() {
            return Err(Invalid("methods and visitors are not empty".into()));
        }
        let states = self.visitors.len() * self.episodes * self.states_per_episode;
        if states == 0 || states > MAX_PROBE_STATES {
            return Err(Invalid(format!(
                "visitors x episodes x states_per_episode = {states} is outside 1..={MAX_PROBE_STATES}"
            )));
        }
        if !(1..=MAX_HOLD).contains(&self.hold) {
            return Err(Invalid(format!(
                "hold = {} is outside 1..={MAX_HOLD}",
                self.hold
            )));
        }
        Ok(())
    }
}

/// A method name parsed: `sap`, `sap-nospatial` or `mbhp` planned with the
/// learned dynamics, `-perfect` for the engine's, `-hN` for horizon `N`; or
/// `bc` (cloning the exploration data), `bc-privileged` (cloning
/// near-optimal trajectories, `sap collect --policy privileged`), `darla`,
/// `ppo-rnd` (`sap rl`), `explore`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Method {
    Mpc {
        score: Score,
        perfect: bool,
        horizon: Option<usize>,
    },
    Clone {
        privileged: bool,
    },
    /// Behaviour cloning on DARLA's latent.
    Darla,
    /// PPO with RND curiosity and the final sparse reward (`sap rl`).
    Rl,
    Explore,
}

/// What a plan is scored by: SAP's scorer, its no-spatial ablation,
/// MBHP's prior (+1 per rightward action), or the oracle's true reward (the
/// distance each step gains, through the engine: an upper bound, and what
/// privileged data is collected with).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Score {
    Sap,
    /// The mean of SAP's scorer and the `sap-ensemble` network's.
    SapEnsemble,
    SapNospatial,
    Mbhp,
    Oracle,
    /// RUDDER's redistributed reward (its own MPC, learned dynamics only).
    Rudder,
}

impl Score {
    pub const ALL: [Score; 6] = [
        Score::Sap,
        Score::SapEnsemble,
        Score::SapNospatial,
        Score::Mbhp,
        Score::Oracle,
        Score::Rudder,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Score::Sap => "sap",
            Score::SapEnsemble => "sap-ensemble",
            Score::SapNospatial => "sap-nospatial",
            Score::Mbhp => "mbhp",
            Score::Oracle => "oracle",
            Score::Rudder => "rudder",
        }
    }
}

impl Method {
    /// Whether the method has a one-step score the probes can rank (`sap
    /// probe`); refuses one without (the oracle, RUDDER, exploration, a
    /// horizon or perfect-dynamics variant).
    pub fn check_one_step(&self) -> Result<()> {
        match self {
            Method::Mpc {
                score: Score::Sap | Score::SapEnsemble | Score::SapNospatial | Score::Mbhp,
                perfect: false,
                horizon: None,
            }
            | Method::Clone { .. }
            | Method::Rl
            | Method::Darla => Ok(()),
            _ => Err(Error::unsupported(format!(
                "`{self}` has no one-step score to probe (sap, sap-ensemble, sap-nospatial, mbhp, bc, bc-privileged, darla, ppo-rnd)"
            ))),
        }
    }

    /// Several names parsed.
    pub fn list(names: &[&str]) -> Result<Vec<Self>> {
        names.iter().map(|n| Method::parse(n)).collect()
    }

    pub fn parse(name: &str) -> Result<Self> {
        // The methods that act with one network are named after it.
        match name.parse::<Net>() {
            Ok(Net::Bc) => return Ok(Method::Clone { privileged: false }),
            Ok(Net::BcPrivileged) => return Ok(Method::Clone { privileged: true }),
            Ok(Net::Darla) => return Ok(Method::Darla),
            Ok(Net::PpoRnd) => return Ok(Method::Rl),
            _ if name == "explore" => return Ok(Method::Explore),
            _ => {}
        }
        let mut rest = name;
        let mut horizon = None;
        if let Some(i) = rest.rfind("-h")
            && let Ok(h) = rest[i + 2..].parse::<usize>()
        {
            horizon = Some(h);
            rest = &rest[..i];
        }
        let (base, perfect) = match rest.strip_suffix("-perfect") {
            Some(b) => (b, true),
            // The oracle's reward is the engine's: it plans with the engine.
            None => (rest, rest == "oracle"),
        };
        let score = Score::ALL
            .into_iter()
            .find(|s| s.name() == base)
            .ok_or_else(|| Error::Method {
                name: name.into(),
                known:
                    "sap, sap-ensemble, sap-nospatial, mbhp with optional -perfect and -hN; rudder with optional -hN; oracle; bc; bc-privileged; darla; ppo-rnd; explore"
                        .into(),
            })?;
        Ok(Method::Mpc {
            score,
            perfect,
            horizon,
        })
    }
}

/// The method's name, as [`Method::parse`] reads it.
impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::Mpc {
                score,
                perfect,
                horizon,
            } => {
                f.write_str(score.name())?;
                // The oracle always plans with the engine.
                if *perfect && *score != Score::Oracle {
                    f.write_str("-perfect")?;
                }
                match horizon {
                    Some(h) => write!(f, "-h{h}"),
                    None => Ok(()),
                }
            }
            Method::Clone { privileged: false } => f.write_str(Net::Bc.name()),
            Method::Clone { privileged: true } => f.write_str(Net::BcPrivileged.name()),
            Method::Darla => f.write_str(Net::Darla.name()),
            Method::Rl => f.write_str(Net::PpoRnd.name()),
            Method::Explore => f.write_str("explore"),
        }
    }
}

method_by_name!(Method);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_network_shapes_are_config_errors() {
        let mut e = PlatformerExperiment::default();
        e.dynamics_net.horizon = 0;
        assert!(
            e.validate()
                .expect_err("horizon")
                .to_string()
                .starts_with("[dynamics_net] horizon")
        );
        e.dynamics_net.horizon = 10;
        e.dynamics_net.history = 7;
        assert!(e.validate().is_err());
    }
}
