//! The platformer's experiment end to end: training every network from one
//! dataset, their checkpoints, and the evaluation of every method on levels.

use super::ENV;
use super::config::{Method, PlatformerExperiment, Score};
use super::data::{self, MarioSteps, ViewKind};
use super::policy::{Agent, ClonePolicy, DynamicsSource, PlatformerMpc, ScoreSource};
use super::train as fit;
use crate::aggregate::TrainReport;
pub use crate::checkpoint::{
    Checked, NET_FORMAT as FORMAT, NET_FORMAT_VERSION as FORMAT_VERSION, NetCheckpoint,
};
use crate::error::{CheckpointError, Error, Result};
use crate::eval::{Report, ReportRow, Split, by_pair, returns_of, summarise};
use crate::plan::PlannerConfig;
use crate::platformer::darla::DarlaParams;
use crate::platformer::net::{DynamicsCnnParams, ScoreCnnParams, ScoreEnsemble};
use crate::platformer::rl::RL;
use crate::platformer::rudder::{RudderCnnParams, RudderPolicy};
use crate::shard::{Layout, Shape, Shard, assemble};
use crate::supervised::SupervisedReport;
use crate::weights::WeightSource;
use sap_datasets::platformer::{Runner, Sight};
use sap_datasets::{Dataset, Trajectory};
use sap_envs::level::Level;
use sap_envs::platformer::PlatformerState;
use sap_envs::{MarioWorld, seed};
use serde::{Deserialize, Serialize};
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

/// The networks trained from one dataset, and that dataset's own distances
/// (the "exploration data" row of the training level).
#[derive(Debug, Clone, Default)]
pub struct Models {
    pub sap: Option<NetCheckpoint<ScoreCnnParams>>,
    pub sap_nospatial: Option<NetCheckpoint<ScoreCnnParams>>,
    /// The scorers that plan beside SAP's in `sap-ensemble`.
    pub sap_ensemble: Option<NetCheckpoint<ScoreEnsemble>>,
    pub dynamics: Option<NetCheckpoint<DynamicsCnnParams>>,
    pub bc: Option<NetCheckpoint<ScoreCnnParams>>,
    /// Behaviour cloning of near-optimal trajectories (the paper's privileged BC).
    pub bc_privileged: Option<NetCheckpoint<ScoreCnnParams>>,
    /// RUDDER's CNN and LSTM.
    pub rudder: Option<NetCheckpoint<RudderCnnParams>>,
    /// DARLA's autoencoders and cloning head.
    pub darla: Option<NetCheckpoint<DarlaParams>>,
    /// PPO with RND's policy (`sap rl`, trained in the level, not from data).
    pub rl: Option<NetCheckpoint<ScoreCnnParams>>,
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

/// Checkpoint file names in a models folder, in training order (SAP's own two first).
pub const NETS: [&str; 8] = [
    "sap",
    "dynamics",
    "sap-nospatial",
    "bc",
    PRIVILEGED_BC,
    RUDDER,
    DARLA,
    ENSEMBLE,
];

/// The order the two training workers take networks in: longest first at
/// the defaults (docs/performance.md), so the last job to finish is a short
/// one and neither core idles long; each job's seed is its own, so the
/// order changes no weights.
const TRAIN_ORDER: [&str; NETS.len()] = [
    RUDDER,
    "sap-nospatial",
    "bc",
    DARLA,
    ENSEMBLE,
    "dynamics",
    "sap",
    PRIVILEGED_BC,
];

/// The scorer ensemble's network name (and its method's).
pub const ENSEMBLE: &str = "sap-ensemble";

/// DARLA's network name (and its method's).
pub const DARLA: &str = "darla";

/// RUDDER's network name (and its method's).
pub const RUDDER: &str = "rudder";

/// The privileged behaviour cloning network's name (and its method's).
pub const PRIVILEGED_BC: &str = "bc-privileged";

/// The networks `sap train` trains on a dataset unless told: SAP's, its
/// ablation's and BC on exploration data, only privileged BC on near-optimal
/// data. RUDDER, DARLA and the ensemble train when named (`--nets`): each
/// takes longer than the rest.
pub fn default_nets(header: &sap_datasets::DatasetHeader) -> Vec<String> {
    NETS.iter()
        .filter(|&&n| n != RUDDER && n != DARLA && n != ENSEMBLE)
        .filter(|&&n| (n == PRIVILEGED_BC) == is_privileged(header))
        .map(|n| n.to_string())
        .collect()
}

/// Whether a dataset holds near-optimal trajectories (`sap collect --policy
/// privileged`) rather than exploration.
pub fn is_privileged(header: &sap_datasets::DatasetHeader) -> bool {
    header.policy.get("privileged").is_some()
}

impl Models {
    /// The level the networks were trained on (the first checkpoint's; empty
    /// without one): the training split of an evaluation.
    pub fn train_level(&self) -> String {
        [
            &self.sap,
            &self.sap_nospatial,
            &self.bc,
            &self.bc_privileged,
        ]
        .into_iter()
        .flatten()
        .map(|c| c.level.clone())
        .chain(self.sap_ensemble.iter().map(|c| c.level.clone()))
        .chain(self.dynamics.iter().map(|c| c.level.clone()))
        .chain(self.rudder.iter().map(|c| c.level.clone()))
        .chain(self.darla.iter().map(|c| c.level.clone()))
        .chain(self.rl.iter().map(|c| c.level.clone()))
        .next()
        .unwrap_or_default()
    }

    /// Loads whichever of the [`NETS`] checkpoints `source` holds (trained in
    /// world `env`, the platformer or the NES); at least one.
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
        let m = Models {
            sap: NetCheckpoint::read(source, env, "sap")?,
            sap_nospatial: NetCheckpoint::read(source, env, "sap-nospatial")?,
            sap_ensemble: NetCheckpoint::read(source, env, ENSEMBLE)?,
            dynamics: NetCheckpoint::read(source, env, "dynamics")?,
            bc: NetCheckpoint::read(source, env, "bc")?,
            bc_privileged: NetCheckpoint::read(source, env, PRIVILEGED_BC)?,
            rudder: NetCheckpoint::read(source, env, RUDDER)?,
            darla: NetCheckpoint::read(source, env, DARLA)?,
            rl: NetCheckpoint::read(source, env, RL)?,
            exploration,
        };
        if m.sap.is_none()
            && m.sap_nospatial.is_none()
            && m.sap_ensemble.is_none()
            && m.dynamics.is_none()
            && m.bc.is_none()
            && m.bc_privileged.is_none()
            && m.rudder.is_none()
            && m.darla.is_none()
            && m.rl.is_none()
        {
            return Err(Error::data(format!(
                "{}: no {env} checkpoints ({NETS:?} or {RL:?}, as .safetensors or .json)",
                source.label()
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
    pub fn merge(self, other: Models) -> Result<Self> {
        fn one<T>(a: Option<T>, b: Option<T>, net: &str) -> Result<Option<T>> {
            match (a, b) {
                (Some(_), Some(_)) => Err(Error::data(format!(
                    "two model folders both hold a `{net}` network"
                ))),
                (a, b) => Ok(a.or(b)),
            }
        }
        Ok(Models {
            sap: one(self.sap, other.sap, "sap")?,
            sap_nospatial: one(self.sap_nospatial, other.sap_nospatial, "sap-nospatial")?,
            sap_ensemble: one(self.sap_ensemble, other.sap_ensemble, ENSEMBLE)?,
            dynamics: one(self.dynamics, other.dynamics, "dynamics")?,
            bc: one(self.bc, other.bc, "bc")?,
            bc_privileged: one(self.bc_privileged, other.bc_privileged, PRIVILEGED_BC)?,
            rudder: one(self.rudder, other.rudder, RUDDER)?,
            darla: one(self.darla, other.darla, DARLA)?,
            rl: one(self.rl, other.rl, RL)?,
            exploration: self.exploration.or(other.exploration),
        })
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
        if let Some(c) = &self.sap {
            c.save(dir)?;
        }
        if let Some(c) = &self.sap_nospatial {
            c.save(dir)?;
        }
        if let Some(c) = &self.sap_ensemble {
            c.save(dir)?;
        }
        if let Some(c) = &self.dynamics {
            c.save(dir)?;
        }
        if let Some(c) = &self.bc {
            c.save(dir)?;
        }
        if let Some(c) = &self.bc_privileged {
            c.save(dir)?;
        }
        if let Some(c) = &self.rudder {
            c.save(dir)?;
        }
        if let Some(c) = &self.darla {
            c.save(dir)?;
        }
        if let Some(c) = &self.rl {
            c.save(dir)?;
        }
        if let Some(e) = &self.exploration {
            let p = dir.join(EXPLORATION_FILE);
            let text = serde_json::to_string(e).map_err(Error::internal)?;
            std::fs::write(&p, text).map_err(Error::io(&p))?;
        }
        Ok(())
    }
}

fn checkpoint<S, P>(
    net: &str,
    data: &Dataset<S>,
    seed: u64,
    train: impl Serialize,
    report: impl Serialize,
    params: P,
) -> NetCheckpoint<P> {
    let env = data.header.env.as_str();
    NetCheckpoint::new(net, env, &data.header.level, seed, train, report, params)
}

/// Progress of a training run: `(network, iteration, total, running loss)`.
pub type TrainProgress<'a> = dyn FnMut(&str, usize, usize, f32) + Send + 'a;

/// Trains the networks named in `nets` (of [`NETS`]) on `data`, collected
/// in our engine (its world rebuilt from the data's header).
pub fn train_models(
    exp: &PlatformerExperiment,
    data: &Dataset<PlatformerState>,
    nets: &[String],
    seed: u64,
    progress: &mut TrainProgress,
) -> Result<Models> {
    let env = super::world::dataset_world(data)?;
    train_models_in(exp, &env, data, nets, seed, progress)
}

/// [`train_models`] on the stored steps of any Mario backend.
pub fn train_models_in<W: MarioSteps>(
    exp: &PlatformerExperiment,
    env: &W,
    data: &Dataset<W::Step>,
    nets: &[String],
    seed: u64,
    progress: &mut TrainProgress,
) -> Result<Models> {
    exp.validate()?;
    for n in nets {
        if !NETS.contains(&n.as_str()) {
            return Err(Error::UnknownNetwork {
                name: n.clone(),
                known: NETS.join(", "),
            });
        }
    }
    if data.header.env != W::ENV {
        return Err(Error::data(format!(
            "the data was collected in `{}`, not `{}`",
            data.header.env,
            W::ENV
        )));
    }
    let trajs: &[Trajectory<W::Step>] = &data.trajectories;
    let progress = std::sync::Mutex::new(progress);
    let report = |net: &str, i: usize, total: usize, l: f32| {
        if let Ok(mut p) = progress.lock() {
            p(net, i, total, l)
        }
    };
    // One job per network; two workers share them, as burn's CPU backend
    // trains these small networks on one core each.
    let job = |net: &str| -> Result<Trained> {
        let s = seed::derive(seed, net);
        match net {
            "sap" | "sap-nospatial" => {
                let kind = if net == "sap" {
                    ViewKind::Regions
                } else {
                    ViewKind::Whole
                };
                let agg = data::score_data(env, trajs, &exp.label, (kind, exp.view), s)?;
                let total = exp.scorer.iterations;
                let (params, r): (ScoreCnnParams, TrainReport) = fit::train_score_cnn(
                    &agg,
                    &exp.score_net(kind),
                    &exp.scorer,
                    s,
                    &mut |i, l| report(net, i, total, l),
                )?;
                Ok(Trained::Score(checkpoint(
                    net,
                    data,
                    seed,
                    &exp.scorer,
                    r,
                    params,
                )))
            }
            // SAP's cut labels (its seed), fitted from other seeds.
            ENSEMBLE => {
                let s = seed::derive(seed, "sap");
                let agg =
                    data::score_data(env, trajs, &exp.label, (ViewKind::Regions, exp.view), s)?;
                let extra = exp.ensemble.members - 1;
                let total = exp.scorer.iterations * extra;
                let mut members = Vec::with_capacity(extra);
                let mut reports = Vec::with_capacity(extra);
                for k in 1..=extra {
                    let done = (k - 1) * exp.scorer.iterations;
                    let (params, r) = fit::train_score_cnn(
                        &agg,
                        &exp.score_net(ViewKind::Regions),
                        &exp.scorer,
                        seed::derive(s, &format!("member/{k}")),
                        &mut |i, l| report(net, done + i, total, l),
                    )?;
                    members.push(params);
                    reports.push(r);
                }
                Ok(Trained::Ensemble(checkpoint(
                    net,
                    data,
                    seed,
                    &exp.scorer,
                    reports,
                    ScoreEnsemble { members },
                )))
            }
            "dynamics" => {
                let d = data::dynamics_data(
                    env,
                    trajs,
                    (&exp.dynamics_net, &exp.dynamics_data),
                    exp.dynamics.samples,
                    s,
                )?;
                let total = exp.dynamics.iterations;
                let (params, r): (DynamicsCnnParams, SupervisedReport) =
                    fit::train_dynamics(&d, &exp.dynamics_net, &exp.dynamics, s, &mut |i, l| {
                        report(net, i, total, l)
                    })?;
                Ok(Trained::Dynamics(checkpoint(
                    net,
                    data,
                    seed,
                    &exp.dynamics,
                    r,
                    params,
                )))
            }
            RUDDER => {
                let d = data::rudder_data(env, trajs, &exp.rudder_net, exp.rudder.samples);
                let total = exp.rudder.iterations;
                let (params, r) = super::rudder::train_rudder(
                    &d,
                    &exp.rudder_net,
                    &exp.rudder,
                    s,
                    &mut |i, l| report(net, i, total, l),
                )?;
                Ok(Trained::Rudder(checkpoint(
                    net,
                    data,
                    seed,
                    &exp.rudder,
                    r,
                    params,
                )))
            }
            DARLA => {
                let d = data::clone_data(env, trajs, exp.darla_dae.samples, s);
                let loops = [&exp.darla_dae, &exp.darla_vae, &exp.darla_bc];
                let total = loops.iter().map(|l| l.iterations).sum();
                let (params, r) =
                    super::darla::train_darla(&d, &exp.darla_net, loops, s, &mut |i, l| {
                        report(net, i, total, l)
                    })?;
                let train = serde_json::json!({
                    "dae": exp.darla_dae, "vae": exp.darla_vae, "bc": exp.darla_bc,
                });
                Ok(Trained::Darla(checkpoint(
                    net, data, seed, train, r, params,
                )))
            }
            _ => {
                if (net == PRIVILEGED_BC) != is_privileged(&data.header) {
                    return Err(Error::data(format!(
                        "`{PRIVILEGED_BC}` trains on near-optimal data (`sap collect --policy privileged`) and `bc` on exploration data; this is {}",
                        if is_privileged(&data.header) {
                            "near-optimal data"
                        } else {
                            "exploration data"
                        }
                    )));
                }
                let d = data::clone_data(env, trajs, exp.bc.samples, s);
                let total = exp.bc.iterations;
                let (params, r) =
                    fit::train_clone(&d, &exp.bc, s, &mut |i, l| report(net, i, total, l))?;
                Ok(Trained::Score(checkpoint(
                    net, data, seed, &exp.bc, r, params,
                )))
            }
        }
    };
    let todo: Vec<&str> = TRAIN_ORDER
        .into_iter()
        .filter(|n| nets.iter().any(|m| m == n))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(&net) = todo.get(k) else { break };
                    let r = job(net);
                    if let Ok(mut d) = done.lock() {
                        d.push((net, r));
                    }
                }
            });
        }
    });
    let mut m = Models {
        // Near-optimal data is not the exploration row of the training level.
        exploration: (!is_privileged(&data.header)).then(|| Exploration::of(data)),
        ..Default::default()
    };
    for (net, r) in done
        .into_inner()
        .map_err(|_| Error::internal("a training worker failed"))?
    {
        match (net, r?) {
            ("sap", Trained::Score(c)) => m.sap = Some(c),
            ("sap-nospatial", Trained::Score(c)) => m.sap_nospatial = Some(c),
            (_, Trained::Ensemble(c)) => m.sap_ensemble = Some(c),
            ("bc", Trained::Score(c)) => m.bc = Some(c),
            (PRIVILEGED_BC, Trained::Score(c)) => m.bc_privileged = Some(c),
            (_, Trained::Dynamics(c)) => m.dynamics = Some(c),
            (_, Trained::Rudder(c)) => m.rudder = Some(c),
            (_, Trained::Darla(c)) => m.darla = Some(c),
            _ => {}
        }
    }
    Ok(m)
}

enum Trained {
    Score(NetCheckpoint<ScoreCnnParams>),
    Ensemble(NetCheckpoint<ScoreEnsemble>),
    Dynamics(NetCheckpoint<DynamicsCnnParams>),
    Rudder(NetCheckpoint<RudderCnnParams>),
    Darla(NetCheckpoint<DarlaParams>),
}

/// The policy a method names, built from the trained networks it needs.
pub fn agent_for<E: MarioWorld>(
    method: &Method,
    exp: &PlatformerExperiment,
    env: &E,
    models: &Models,
) -> Result<Agent<E>> {
    let need = |c: &Option<NetCheckpoint<ScoreCnnParams>>, n: &str| {
        c.as_ref()
            .map(|c| c.params.clone())
            .ok_or_else(|| Error::MissingNetwork(n.to_string()))
    };
    match method {
        Method::Explore => Ok(Agent::Explore(Runner::new(exp.explore.clone()))),
        Method::Clone { privileged } => {
            let (net, name) = if *privileged {
                (&models.bc_privileged, PRIVILEGED_BC)
            } else {
                (&models.bc, "bc")
            };
            Ok(Agent::Clone(Box::new(ClonePolicy::new(&need(net, name)?)?)))
        }
        Method::Rl => {
            let params = need(&models.rl, RL)?;
            Ok(Agent::Clone(Box::new(ClonePolicy::new(&params)?)))
        }
        Method::Darla => {
            let net = models
                .darla
                .as_ref()
                .ok_or_else(|| Error::MissingNetwork(DARLA.into()))?;
            Ok(Agent::Clone(Box::new(ClonePolicy::darla(&net.params)?)))
        }
        Method::Mpc {
            score,
            perfect,
            horizon,
        } => {
            let config = PlannerConfig {
                horizon: horizon.unwrap_or(exp.plan.horizon),
                ..exp.plan.clone()
            };
            let learned_dynamics = || {
                models
                    .dynamics
                    .as_ref()
                    .map(|d| d.params.clone())
                    .ok_or_else(|| Error::MissingNetwork("dynamics".into()))
            };
            let scores = match *score {
                Score::Sap => ScoreSource::Learned(Box::new(need(&models.sap, "sap")?)),
                Score::SapEnsemble => ScoreSource::Ensemble(ensemble_of(models)?),
                Score::SapNospatial => {
                    ScoreSource::Learned(Box::new(need(&models.sap_nospatial, "sap-nospatial")?))
                }
                Score::Mbhp => ScoreSource::Prior,
                Score::Oracle => ScoreSource::TrueReward,
                // RUDDER carries its LSTM's memory through the plan: its own MPC.
                Score::Rudder if *perfect => {
                    return Err(Error::data(
                        "RUDDER plans with the learned dynamics only (no `rudder-perfect`)",
                    ));
                }
                Score::Rudder => {
                    let net = models
                        .rudder
                        .as_ref()
                        .ok_or_else(|| Error::MissingNetwork(RUDDER.into()))?;
                    return Ok(Agent::Rudder(Box::new(RudderPolicy::new(
                        config,
                        &net.params,
                        &learned_dynamics()?,
                    )?)));
                }
            };
            let dynamics = if *perfect {
                DynamicsSource::Perfect(exp.eval.perfect_frames)
            } else {
                DynamicsSource::Learned(Box::new(learned_dynamics()?))
            };
            // A plan longer than the dynamics model's step one-hot reads its
            // last step for the steps beyond (see `planner::history_inputs`).
            Ok(Agent::Mpc(Box::new(PlatformerMpc::new(
                config, &scores, &dynamics, env,
            )?)))
        }
    }
}

/// SAP's scorer and the ensemble's other members, which must have been fitted
/// to the same data (level and seed) and view.
pub fn ensemble_of(models: &Models) -> Result<Vec<ScoreCnnParams>> {
    let missing = |n: &str| Error::MissingNetwork(n.to_string());
    let sap = models.sap.as_ref().ok_or_else(|| missing("sap"))?;
    let rest = models
        .sap_ensemble
        .as_ref()
        .ok_or_else(|| missing(ENSEMBLE))?;
    if (&sap.level, sap.seed) != (&rest.level, rest.seed) {
        return Err(Error::data(format!(
            "`{ENSEMBLE}` was trained on {} at seed {}, `sap` on {} at seed {}: not one ensemble",
            rest.level, rest.seed, sap.level, sap.seed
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

/// Evaluates every method on every level, `episodes` each with paired
/// seeds; the level named `train_level` is the training split. The
/// exploration data's own mean distance is a row on the training level.
pub fn evaluate(
    exp: &PlatformerExperiment,
    models: &Models,
    levels: &[Level],
    train_level: &str,
    data_distance: Option<&[f32]>,
    seed: u64,
    progress: &mut (dyn FnMut(&str, &str, usize) + Send),
) -> Result<Report> {
    let names: Vec<String> = levels.iter().map(|l| l.name.clone()).collect();
    let worlds = Worlds {
        env: ENV,
        names: &names,
        make: &|l| exp.world(levels[l].clone()),
    };
    evaluate_in(
        exp,
        models,
        &worlds,
        train_level,
        data_distance,
        seed,
        progress,
    )
}

/// The levels an evaluation runs on, in any Mario backend: `make(i)` builds
/// a fresh world of level `names[i]` (one per job, as jobs run in parallel).
#[allow(missing_debug_implementations)]
pub struct Worlds<'a, E> {
    /// The backend's name in the report.
    pub env: &'a str,
    pub names: &'a [String],
    pub make: &'a (dyn Fn(usize) -> Result<E> + Sync),
}

/// [`evaluate`] on the worlds of any Mario backend.
pub fn evaluate_in<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    worlds: &Worlds<E>,
    train_level: &str,
    data_distance: Option<&[f32]>,
    seed: u64,
    progress: &mut (dyn FnMut(&str, &str, usize) + Send),
) -> Result<Report> {
    let shape = eval_shape(exp, worlds, train_level)?;
    let results = evaluate_shard(exp, models, worlds, seed, Shard::WHOLE, progress)?;
    let mut report = assemble(&shape, &results);
    // The data's row follows the training level's methods.
    if let Some(d) = data_distance
        && let Some(l) = shape.levels.iter().position(|(_, s)| *s == Split::Train)
    {
        report.rows.insert(
            (l + 1) * shape.methods.len(),
            ReportRow::new(
                worlds.env,
                "exploration-data",
                &shape.levels[l].0,
                Split::Train,
                "distance",
                summarise(d),
            ),
        );
    }
    Ok(report)
}

/// The cells of an evaluation of `worlds` and how they become its report.
pub fn eval_shape<E>(
    exp: &PlatformerExperiment,
    worlds: &Worlds<E>,
    train_level: &str,
) -> Result<Shape> {
    for m in &exp.eval.methods {
        Method::parse(m)?;
    }
    let split_of = |name: &str| {
        if name == train_level {
            Split::Train
        } else {
            Split::Test
        }
    };
    Ok(Shape {
        env: worlds.env.into(),
        methods: exp.eval.methods.clone(),
        levels: worlds
            .names
            .iter()
            .map(|n| (n.clone(), split_of(n)))
            .collect(),
        episodes: exp.eval.episodes,
        metric: "distance".into(),
        layout: Layout::ByLevel,
    })
}

/// The distances of the episodes `shard` takes, as `results[level][method]`.
pub fn evaluate_shard<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    worlds: &Worlds<E>,
    seed: u64,
    shard: Shard,
    progress: &mut (dyn FnMut(&str, &str, usize) + Send),
) -> Result<Vec<Vec<Vec<f32>>>> {
    exp.validate()?;
    let methods = exp
        .eval
        .methods
        .iter()
        .map(|m| Ok((m.as_str(), Method::parse(m)?)))
        .collect::<Result<Vec<_>>>()?;
    let levels: Vec<usize> = (0..worlds.names.len()).collect();
    let progress = std::sync::Mutex::new(progress);
    by_pair(&methods, &levels, 2, |(m, method), &l, pair| {
        let episodes = shard.episodes(pair, exp.eval.episodes);
        if episodes.is_empty() {
            return Ok(vec![]);
        }
        let name = &worlds.names[l];
        let mut env = (worlds.make)(l)?;
        let mut policy = agent_for(method, exp, &env, models)?;
        let returns = returns_of(
            &mut env,
            &mut policy,
            &episodes,
            seed::derive(seed, &format!("eval/{name}")),
        )?;
        if let Ok(mut p) = progress.lock() {
            p(m, name, episodes.len());
        }
        Ok(returns)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::net::{DynamicsCnnConfig, ScoreCnnConfig};
    use sap_datasets::platformer::RunnerConfig;

    #[test]
    fn the_training_order_holds_every_network_once() {
        let mut order = TRAIN_ORDER.to_vec();
        let mut nets = NETS.to_vec();
        order.sort_unstable();
        nets.sort_unstable();
        assert_eq!(order, nets);
    }

    #[test]
    fn method_names_parse_into_scorer_dynamics_and_horizon() {
        assert_eq!(
            Method::parse("sap").expect("ok"),
            Method::Mpc {
                score: Score::Sap,
                perfect: false,
                horizon: None
            }
        );
        assert_eq!(
            Method::parse("mbhp-perfect-h8").expect("ok"),
            Method::Mpc {
                score: Score::Mbhp,
                perfect: true,
                horizon: Some(8)
            }
        );
        assert_eq!(
            Method::parse("sap-nospatial-h12").expect("ok"),
            Method::Mpc {
                score: Score::SapNospatial,
                perfect: false,
                horizon: Some(12)
            }
        );
        assert_eq!(
            Method::parse("bc").expect("ok"),
            Method::Clone { privileged: false }
        );
        assert_eq!(
            Method::parse("bc-privileged").expect("ok"),
            Method::Clone { privileged: true }
        );
        assert_eq!(
            Method::parse("rudder-h8").expect("ok"),
            Method::Mpc {
                score: Score::Rudder,
                perfect: false,
                horizon: Some(8)
            }
        );
        assert_eq!(Method::parse("darla").expect("ok"), Method::Darla);
        for bad in [
            "",
            "sap-",
            "sap-h",
            "magic",
            "sap-perfect-perfect",
            "bc-h8",
            "darla-h8",
        ] {
            assert!(Method::parse(bad).is_err(), "{bad}");
        }
        // RUDDER plans with the learned dynamics only, and needs its network.
        let exp = PlatformerExperiment::default();
        let env = exp
            .world(sap_datasets::levels::shipped("train").expect("shipped"))
            .expect("world");
        let m = Models::default();
        for (name, says) in [
            ("rudder-perfect", "learned dynamics only"),
            ("rudder", "`rudder`"),
            ("darla", "`darla`"),
        ] {
            let method = Method::parse(name).expect("parses");
            let e = agent_for(&method, &exp, &env, &m)
                .err()
                .map(|e| e.to_string());
            assert!(
                e.as_deref().is_some_and(|e| e.contains(says)),
                "{name}: {e:?}"
            );
        }
    }

    fn no_data() -> Dataset<PlatformerState> {
        Dataset {
            header: sap_datasets::DatasetHeader {
                env: ENV.into(),
                level: "train".into(),
                env_config: serde_json::Value::Null,
                policy: serde_json::Value::Null,
                seed: 0,
            },
            trajectories: vec![],
        }
    }

    #[test]
    fn checkpoints_round_trip_and_refuse_the_wrong_kind_or_bad_weights() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 1);
        let data = no_data();
        let c = checkpoint("sap", &data, 3, "cfg", "report", p.clone());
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

    #[test]
    fn mbhp_with_the_engine_runs_right_and_learned_nets_plan_valid_actions() {
        let mut exp = PlatformerExperiment::default();
        exp.eval.episodes = 1;
        exp.env.max_steps = 150;
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let models = Models {
            sap: Some(checkpoint(
                "sap",
                &no_data(),
                0,
                (),
                (),
                ScoreCnnParams::init(&ScoreCnnConfig::default(), 4),
            )),
            dynamics: Some(checkpoint(
                "dynamics",
                &no_data(),
                0,
                (),
                (),
                DynamicsCnnParams::init(&DynamicsCnnConfig::default(), 5),
            )),
            ..Default::default()
        };
        exp.eval.methods = vec![
            "mbhp-perfect".into(),
            "sap".into(),
            "sap-h12".into(),
            "explore".into(),
        ];
        let report = evaluate(
            &exp,
            &models,
            std::slice::from_ref(&level),
            "train",
            Some(&[10.0, 20.0]),
            1,
            &mut |_, _, _| {},
        )
        .expect("evaluates");
        let mbhp = report.find("mbhp-perfect", "train").expect("row");
        assert!(
            mbhp.mean > 300.0,
            "MBHP with the engine runs right: {}",
            mbhp.mean
        );
        assert!(report.find("sap", "train").is_some());
        // Longer than the dynamics model's 10 steps: its last step one-hot is reused.
        assert!(report.find("sap-h12", "train").is_some());
        assert_eq!(
            report.find("exploration-data", "train").expect("row").mean,
            15.0
        );
        // Paired seeds: the same evaluation gives the same numbers.
        let again = evaluate(&exp, &models, &[level], "train", None, 1, &mut |_, _, _| {})
            .expect("evaluates");
        assert_eq!(
            again.find("sap", "train").expect("row").mean,
            report.find("sap", "train").expect("row").mean
        );
        // A method without its network is a clear error.
        exp.eval.methods = vec!["bc".into()];
        let e = evaluate(
            &exp,
            &models,
            &[sap_datasets::levels::shipped("train").expect("l")],
            "train",
            None,
            1,
            &mut |_, _, _| {},
        )
        .expect_err("no bc");
        assert!(e.to_string().contains("no trained `bc`"), "{e}");
    }

    /// Privileged data: MPC with the engine and the true reward goes much
    /// further than the exploration policy; privileged BC trains on it (and
    /// only on it), loads beside another folder's networks, and plays.
    #[test]
    fn privileged_data_is_near_optimal_and_clones_into_its_own_network() {
        let mut exp = PlatformerExperiment::default();
        exp.explore.trajectories = 3;
        exp.env.max_steps = 400;
        exp.bc.iterations = 3;
        exp.bc.samples = 100;
        let level = || sap_datasets::levels::shipped("train").expect("shipped");
        let good = crate::platformer::collect::privileged_data(&exp, level(), 1, &mut |_| {})
            .expect("collects");
        let explored = crate::platformer::collect::collect_data(&exp, level(), 1, &mut |_| {})
            .expect("collects");
        let mean = |d: &Dataset<_>| {
            d.trajectories
                .iter()
                .map(|t| t.terminal_reward)
                .sum::<f32>()
                / d.trajectories.len() as f32
        };
        assert!(
            mean(&good) > 1.5 * mean(&explored).max(1.0),
            "privileged {} vs exploration {}",
            mean(&good),
            mean(&explored)
        );
        assert!(is_privileged(&good.header) && !is_privileged(&explored.header));
        assert_eq!(default_nets(&good.header), [PRIVILEGED_BC]);
        let e =
            train_models(&exp, &good, &["bc".into()], 0, &mut |_, _, _, _| {}).expect_err("not bc");
        assert!(e.to_string().contains("near-optimal"), "{e}");
        let e = train_models(
            &exp,
            &explored,
            &[PRIVILEGED_BC.into()],
            0,
            &mut |_, _, _, _| {},
        )
        .expect_err("not on exploration data");
        assert!(e.to_string().contains("exploration data"), "{e}");
        let m = train_models(
            &exp,
            &good,
            &default_nets(&good.header),
            0,
            &mut |_, _, _, _| {},
        )
        .expect("trains");
        assert!(m.bc_privileged.is_some() && m.bc.is_none() && m.exploration.is_none());
        let dir = tempfile::tempdir().expect("tmp");
        m.save(dir.path()).expect("saves");
        let back = Models::load(&WeightSource::Dir(dir.path().to_path_buf()), ENV).expect("loads");
        let both = Models {
            bc: back.bc_privileged.clone(),
            ..Default::default()
        }
        .merge(back.clone())
        .expect("merges");
        assert!(both.bc.is_some() && both.bc_privileged.is_some());
        assert!(
            back.clone().merge(back.clone()).is_err(),
            "one network twice is ambiguous"
        );
        exp.eval.methods = vec![PRIVILEGED_BC.into()];
        let report = evaluate(&exp, &back, &[level()], "train", None, 1, &mut |_, _, _| {})
            .expect("evaluates");
        assert!(report.find(PRIVILEGED_BC, "train").is_some());
    }

    #[test]
    fn a_short_training_run_produces_every_network() {
        let mut exp = PlatformerExperiment {
            explore: RunnerConfig {
                trajectories: 12,
                ..Default::default()
            },
            ..Default::default()
        };
        exp.scorer.iterations = 3;
        exp.scorer.batch = 4;
        exp.dynamics.iterations = 3;
        exp.dynamics.samples = 200;
        exp.bc.iterations = 3;
        exp.bc.samples = 200;
        exp.rudder.iterations = 3;
        exp.rudder.batch = 4;
        exp.darla_dae.iterations = 3;
        exp.darla_dae.samples = 200;
        exp.darla_vae.iterations = 3;
        exp.darla_bc.iterations = 3;
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = crate::platformer::collect::collect_data(&exp, level, 1, &mut |_| {})
            .expect("collects");
        let mut calls = 0;
        assert_eq!(default_nets(&data.header).len(), NETS.len() - 4);
        let nets: Vec<String> = NETS
            .iter()
            .filter(|&&n| n != PRIVILEGED_BC)
            .map(|n| n.to_string())
            .collect();
        let m = train_models(&exp, &data, &nets, 2, &mut |_, _, _, _| calls += 1).expect("trains");
        assert!(calls >= 4);
        let dir = tempfile::tempdir().expect("tmp");
        m.save(dir.path()).expect("saves");
        let back = Models::load(&WeightSource::Dir(dir.path().to_path_buf()), ENV).expect("loads");
        // Weights round-trip exactly (reports hold f64 timings, which JSON
        // need not reproduce to the last bit).
        let params =
            |c: &Option<NetCheckpoint<ScoreCnnParams>>| c.as_ref().map(|c| c.params.clone());
        assert_eq!(params(&back.sap), params(&m.sap));
        assert_eq!(params(&back.bc), params(&m.bc));
        // The ensemble: `members - 1` scorers beside SAP's, each its own fit
        // of the same labels, read back exactly; planning takes all three.
        let extra = &back.sap_ensemble.as_ref().expect("ensemble").params.members;
        assert_eq!(
            extra,
            &m.sap_ensemble.as_ref().expect("ensemble").params.members
        );
        assert_eq!(extra.len(), exp.ensemble.members - 1);
        let sap = &m.sap.as_ref().expect("sap").params;
        assert!(extra.iter().all(|p| p.config == sap.config && p != sap));
        assert_ne!(extra[0], extra[1]);
        assert_eq!(ensemble_of(&back).expect("an ensemble").len(), 3);
        exp.eval.methods = vec!["sap-ensemble".into()];
        let train = sap_datasets::levels::shipped("train").expect("shipped");
        let report = evaluate(&exp, &back, &[train], "train", None, 1, &mut |_, _, _| {})
            .expect("evaluates");
        assert!(report.find("sap-ensemble", "train").is_some());
        let other =
            train_models(&exp, &data, &["sap".into()], 3, &mut |_, _, _, _| {}).expect("trains");
        let mixed = Models {
            sap_ensemble: back.sap_ensemble.clone(),
            ..other
        };
        let e = ensemble_of(&mixed).expect_err("another seed's SAP");
        assert!(e.to_string().contains("not one ensemble"), "{e}");
        assert_eq!(
            back.dynamics.map(|c| c.params),
            m.dynamics.as_ref().map(|c| c.params.clone())
        );
        assert_eq!(back.exploration.expect("distances").distances.len(), 12);
        assert_eq!(
            back.sap_nospatial.expect("nospatial").params.config.side,
            36
        );
        let e = train_models(&exp, &data, &["magic".into()], 2, &mut |_, _, _, _| {})
            .expect_err("bad net");
        assert!(e.to_string().contains("unknown network"), "{e}");
        assert!(Models::load(&WeightSource::Dir(dir.path().join("nothing")), ENV).is_err());
    }
}
