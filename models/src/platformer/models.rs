//! The networks one models folder holds, keyed by [`Net`]: what `sap train`
//! writes and every evaluation, probe and explorer view loads.

use super::darla::DarlaParams;
use super::net::{DynamicsCnnParams, ScoreCnnParams, ScoreEnsemble};
use super::rudder::RudderCnnParams;
pub use crate::checkpoint::{
    Checked, NET_FORMAT as FORMAT, NET_FORMAT_VERSION as FORMAT_VERSION, NetCheckpoint,
};
use crate::error::{CheckpointError, Error, Result};
use crate::weights::WeightSource;
use sap_datasets::{Dataset, DatasetHeader};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

impl Checked for ScoreCnnParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

impl Checked for ScoreEnsemble {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

impl Checked for DynamicsCnnParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}

/// A network a Mario models folder can hold; its file is `NAME.safetensors`
/// with NAME its [`Net::name`] (also the method that plans or acts with it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Net {
    Sap,
    Dynamics,
    SapNospatial,
    Bc,
    /// Behaviour cloning of near-optimal trajectories (the paper's privileged BC).
    BcPrivileged,
    /// RUDDER's CNN and LSTM.
    Rudder,
    /// DARLA's autoencoders and cloning head.
    Darla,
    /// The scorers that plan beside SAP's in `sap-ensemble`.
    SapEnsemble,
    /// PPO with RND's policy (`sap rl`, trained in the level, not from data).
    PpoRnd,
}

/// What a network's weights are, which says how its checkpoint reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Score,
    Ensemble,
    Dynamics,
    Rudder,
    Darla,
}

impl Net {
    /// Every network, in file order (SAP's own two first).
    pub const ALL: [Net; 9] = [
        Net::Sap,
        Net::Dynamics,
        Net::SapNospatial,
        Net::Bc,
        Net::BcPrivileged,
        Net::Rudder,
        Net::Darla,
        Net::SapEnsemble,
        Net::PpoRnd,
    ];

    /// The networks `sap train` fits from a dataset (PPO trains in the level: `sap rl`).
    pub const TRAINED: [Net; 8] = [
        Net::Sap,
        Net::Dynamics,
        Net::SapNospatial,
        Net::Bc,
        Net::BcPrivileged,
        Net::Rudder,
        Net::Darla,
        Net::SapEnsemble,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Net::Sap => "sap",
            Net::Dynamics => "dynamics",
            Net::SapNospatial => "sap-nospatial",
            Net::Bc => "bc",
            Net::BcPrivileged => "bc-privileged",
            Net::Rudder => "rudder",
            Net::Darla => "darla",
            Net::SapEnsemble => "sap-ensemble",
            Net::PpoRnd => "ppo-rnd",
        }
    }

    pub fn kind(self) -> Kind {
        match self {
            Net::Sap | Net::SapNospatial | Net::Bc | Net::BcPrivileged | Net::PpoRnd => Kind::Score,
            Net::SapEnsemble => Kind::Ensemble,
            Net::Dynamics => Kind::Dynamics,
            Net::Rudder => Kind::Rudder,
            Net::Darla => Kind::Darla,
        }
    }

    /// A network `sap train` fits, by name.
    pub fn trained(name: &str) -> Result<Net> {
        Error::pick_network(&Net::TRAINED, Net::name, name)
    }

    pub fn names(nets: &[Net]) -> Vec<&'static str> {
        nets.iter().map(|n| n.name()).collect()
    }
}

impl std::fmt::Display for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Net {
    type Err = Error;
    fn from_str(name: &str) -> Result<Net> {
        Error::pick_network(&Net::ALL, Net::name, name)
    }
}

/// One trained network's checkpoint, whatever its [`Kind`].
#[derive(Debug, Clone, PartialEq)]
pub enum Trained {
    Score(NetCheckpoint<ScoreCnnParams>),
    Ensemble(NetCheckpoint<ScoreEnsemble>),
    Dynamics(NetCheckpoint<DynamicsCnnParams>),
    Rudder(NetCheckpoint<RudderCnnParams>),
    Darla(NetCheckpoint<DarlaParams>),
}

impl Trained {
    pub fn kind(&self) -> Kind {
        match self {
            Trained::Score(_) => Kind::Score,
            Trained::Ensemble(_) => Kind::Ensemble,
            Trained::Dynamics(_) => Kind::Dynamics,
            Trained::Rudder(_) => Kind::Rudder,
            Trained::Darla(_) => Kind::Darla,
        }
    }

    /// The level the network was trained on, and the run's seed.
    pub fn origin(&self) -> (&str, u64) {
        match self {
            Trained::Score(c) => (&c.level, c.seed),
            Trained::Ensemble(c) => (&c.level, c.seed),
            Trained::Dynamics(c) => (&c.level, c.seed),
            Trained::Rudder(c) => (&c.level, c.seed),
            Trained::Darla(c) => (&c.level, c.seed),
        }
    }

    /// What training measured (`run.json`'s per-network metrics).
    pub fn report(&self) -> &serde_json::Value {
        match self {
            Trained::Score(c) => &c.report,
            Trained::Ensemble(c) => &c.report,
            Trained::Dynamics(c) => &c.report,
            Trained::Rudder(c) => &c.report,
            Trained::Darla(c) => &c.report,
        }
    }

    fn save(&self, dir: &Path) -> Result<()> {
        match self {
            Trained::Score(c) => c.save(dir),
            Trained::Ensemble(c) => c.save(dir),
            Trained::Dynamics(c) => c.save(dir),
            Trained::Rudder(c) => c.save(dir),
            Trained::Darla(c) => c.save(dir),
        }
        .map(drop)
    }

    fn read(source: &WeightSource, env: &str, net: Net) -> Result<Option<Self>> {
        let n = net.name();
        Ok(match net.kind() {
            Kind::Score => NetCheckpoint::read(source, env, n)?.map(Trained::Score),
            Kind::Ensemble => NetCheckpoint::read(source, env, n)?.map(Trained::Ensemble),
            Kind::Dynamics => NetCheckpoint::read(source, env, n)?.map(Trained::Dynamics),
            Kind::Rudder => NetCheckpoint::read(source, env, n)?.map(Trained::Rudder),
            Kind::Darla => NetCheckpoint::read(source, env, n)?.map(Trained::Darla),
        })
    }
}

/// The networks trained from one dataset, keyed by [`Net`], and that
/// dataset's own distances (the "exploration data" row of the training level).
#[derive(Debug, Clone, Default)]
pub struct Models {
    nets: BTreeMap<Net, Trained>,
    pub exploration: Option<Exploration>,
}

/// The training data's level and per-trajectory distances (`exploration.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exploration {
    pub level: String,
    pub distances: Vec<f32>,
}

impl Exploration {
    pub fn of<S>(data: &Dataset<S>) -> Self {
        Self {
            level: data.header.level.clone(),
            distances: data
                .trajectories
                .iter()
                .map(|t| t.terminal_reward)
                .collect(),
        }
    }
}

/// The training data's summary in a models folder.
pub const EXPLORATION_FILE: &str = "exploration.json";

/// The networks `sap train` trains on a dataset unless told: SAP's, its
/// ablation's and BC on exploration data, only privileged BC on near-optimal
/// data. RUDDER, DARLA and the ensemble train when named (`--nets`): each
/// takes longer than the rest.
pub fn default_nets(header: &DatasetHeader) -> Vec<Net> {
    Net::TRAINED
        .into_iter()
        .filter(|n| !matches!(n, Net::Rudder | Net::Darla | Net::SapEnsemble))
        .filter(|&n| (n == Net::BcPrivileged) == is_privileged(header))
        .collect()
}

/// Whether a dataset holds near-optimal trajectories (`sap collect --policy
/// privileged`) rather than exploration.
pub fn is_privileged(header: &DatasetHeader) -> bool {
    header.policy.get("privileged").is_some()
}

impl Models {
    /// These networks with `trained` as `net`; refuses weights of another kind.
    pub fn with(mut self, net: Net, trained: Trained) -> Result<Self> {
        self.insert(net, trained)?;
        Ok(self)
    }

    /// Puts `trained` in as `net` (replacing one held); refuses weights of another kind.
    pub fn insert(&mut self, net: Net, trained: Trained) -> Result<()> {
        if trained.kind() != net.kind() {
            return Err(Error::internal(format!(
                "`{net}` holds {:?} weights, not {:?}",
                net.kind(),
                trained.kind()
            )));
        }
        self.nets.insert(net, trained);
        Ok(())
    }

    pub fn get(&self, net: Net) -> Option<&Trained> {
        self.nets.get(&net)
    }

    pub fn has(&self, net: Net) -> bool {
        self.nets.contains_key(&net)
    }

    /// The networks held, in [`Net::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (Net, &Trained)> {
        self.nets.iter().map(|(n, t)| (*n, t))
    }

    /// A scoring or cloning network (`sap`, `sap-nospatial`, `bc`, `bc-privileged`, `ppo-rnd`).
    pub fn score(&self, net: Net) -> Option<&NetCheckpoint<ScoreCnnParams>> {
        match self.nets.get(&net) {
            Some(Trained::Score(c)) => Some(c),
            _ => None,
        }
    }

    pub fn ensemble(&self) -> Option<&NetCheckpoint<ScoreEnsemble>> {
        match self.nets.get(&Net::SapEnsemble) {
            Some(Trained::Ensemble(c)) => Some(c),
            _ => None,
        }
    }

    pub fn dynamics(&self) -> Option<&NetCheckpoint<DynamicsCnnParams>> {
        match self.nets.get(&Net::Dynamics) {
            Some(Trained::Dynamics(c)) => Some(c),
            _ => None,
        }
    }

    pub fn rudder(&self) -> Option<&NetCheckpoint<RudderCnnParams>> {
        match self.nets.get(&Net::Rudder) {
            Some(Trained::Rudder(c)) => Some(c),
            _ => None,
        }
    }

    pub fn darla(&self) -> Option<&NetCheckpoint<DarlaParams>> {
        match self.nets.get(&Net::Darla) {
            Some(Trained::Darla(c)) => Some(c),
            _ => None,
        }
    }

    /// [`Models::score`], or the error that says which network is missing.
    pub fn need_score(&self, net: Net) -> Result<&NetCheckpoint<ScoreCnnParams>> {
        self.score(net).ok_or_else(|| missing(net))
    }

    /// [`Models::dynamics`], or the error that says it is missing.
    pub fn need_dynamics(&self) -> Result<&NetCheckpoint<DynamicsCnnParams>> {
        self.dynamics().ok_or_else(|| missing(Net::Dynamics))
    }

    /// The level the networks were trained on (the first checkpoint's, the
    /// scorers and cloners before the rest; empty without one): the training
    /// split of an evaluation.
    pub fn train_level(&self) -> String {
        use Net::*;
        [
            Sap,
            SapNospatial,
            Bc,
            BcPrivileged,
            SapEnsemble,
            Dynamics,
            Rudder,
            Darla,
            PpoRnd,
        ]
        .into_iter()
        .find_map(|n| self.get(n))
        .map(|t| t.origin().0.to_string())
        .unwrap_or_default()
    }

    /// Loads whichever networks `source` holds (trained in world `env`, the
    /// platformer or the NES); at least one.
    pub fn load(source: &WeightSource, env: &str) -> Result<Self> {
        let exploration =
            match source.file(EXPLORATION_FILE)? {
                Some(f) => Some(serde_json::from_slice(&f.bytes).map_err(|e| {
                    CheckpointError::Invalid {
                        path: f.label.into(),
                        detail: e.to_string(),
                    }
                })?),
                None => None,
            };
        let mut m = Models {
            exploration,
            ..Default::default()
        };
        for net in Net::ALL {
            if let Some(t) = Trained::read(source, env, net)? {
                m.nets.insert(net, t);
            }
        }
        if m.nets.is_empty() {
            return Err(Error::data(format!(
                "{}: no {env} checkpoints ({}, as .safetensors or .json)",
                source.label(),
                Net::names(&Net::ALL).join(", ")
            )));
        }
        Ok(m)
    }

    /// The networks of several sources together (see [`Models::merge`]).
    pub fn load_all(sources: &[WeightSource], env: &str) -> Result<Self> {
        sources.iter().try_fold(Models::default(), |m, source| {
            m.merge(Models::load(source, env)?)
        })
    }

    /// These networks with `other`'s beside them (several `sap train`
    /// folders evaluated together); a network both hold is refused, as it
    /// would be ambiguous. The exploration record is the first one found.
    pub fn merge(mut self, other: Models) -> Result<Self> {
        for (net, t) in other.nets {
            if self.nets.contains_key(&net) {
                return Err(Error::data(format!(
                    "two model folders both hold a `{net}` network"
                )));
            }
            self.nets.insert(net, t);
        }
        self.exploration = self.exploration.or(other.exploration);
        Ok(self)
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
        for t in self.nets.values() {
            t.save(dir)?;
        }
        if let Some(e) = &self.exploration {
            let p = dir.join(EXPLORATION_FILE);
            let text = serde_json::to_string(e).map_err(Error::internal)?;
            std::fs::write(&p, text).map_err(Error::io(&p))?;
        }
        Ok(())
    }

    /// SAP's scorer and the ensemble's other members, which must have been
    /// fitted to the same data (level and seed) and view.
    pub fn ensemble_of(&self) -> Result<Vec<ScoreCnnParams>> {
        let sap = self.need_score(Net::Sap)?;
        let rest = self.ensemble().ok_or_else(|| missing(Net::SapEnsemble))?;
        if (&sap.level, sap.seed) != (&rest.level, rest.seed) {
            return Err(Error::data(format!(
                "`{}` was trained on {} at seed {}, `sap` on {} at seed {}: not one ensemble",
                Net::SapEnsemble,
                rest.level,
                rest.seed,
                sap.level,
                sap.seed
            )));
        }
        let mut all = vec![sap.params.clone()];
        all.extend(rest.params.members.iter().cloned());
        ScoreEnsemble {
            members: all.clone(),
        }
        .validate()?;
        Ok(all)
    }
}

/// The error for a method whose network is not loaded.
pub fn missing(net: Net) -> Error {
    Error::MissingNetwork(net.name().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::ENV;
    use crate::platformer::net::ScoreCnnConfig;

    #[test]
    fn checkpoints_round_trip_and_refuse_the_wrong_kind_or_bad_weights() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 1);
        let c = NetCheckpoint::new("sap", ENV, "train", 3, "cfg", "report", p.clone());
        let text = serde_json::to_string(&c).expect("json");
        assert_eq!(
            NetCheckpoint::<ScoreCnnParams>::parse(&text, ENV, "sap").expect("parses"),
            c
        );
        let e = NetCheckpoint::<ScoreCnnParams>::parse(&text, ENV, "bc").expect_err("kind");
        assert!(e.to_string().contains("a `sap` network"), "{e}");
        let mut bad = c.clone();
        bad.params.out.weight[0] = f32::NAN;
        let text = serde_json::to_string(&bad)
            .expect("json")
            .replace("NaN", "1e999");
        assert!(NetCheckpoint::<ScoreCnnParams>::parse(&text, ENV, "sap").is_err());
        let mut short = c;
        short.params.fc.weight.pop();
        let e = NetCheckpoint::<ScoreCnnParams>::parse(
            &serde_json::to_string(&short).expect("json"),
            ENV,
            "sap",
        )
        .expect_err("shape");
        assert!(e.to_string().contains("bad weights"), "{e}");
        assert!(NetCheckpoint::<ScoreCnnParams>::parse("{}", ENV, "sap").is_err());
        assert!(NetCheckpoint::<ScoreCnnParams>::parse("not json", ENV, "sap").is_err());
    }
}
