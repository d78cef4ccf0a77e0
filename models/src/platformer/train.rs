//! Every network of one dataset trained: a job per network (its own seed),
//! two workers taking them longest first, the checkpoints into [`Models`].

use super::config::PlatformerExperiment;
use super::data::{self, MarioSteps, ViewKind};
use super::fit;
use super::models::{Exploration, Models, Net, NetCheckpoint, Trained, is_privileged};
use super::net::ScoreEnsemble;
use crate::aggregate::TrainReport;
use crate::error::{Error, Result};
use crate::supervised::SupervisedReport;
use sap_datasets::{Dataset, Trajectory};
use sap_envs::platformer::PlatformerState;
use sap_envs::seed;
use serde::Serialize;

/// The order the two training workers take networks in: longest first at
/// the defaults (docs/performance.md), so the last job to finish is a short
/// one and neither core idles long; each job's seed is its own, so the
/// order changes no weights.
const TRAIN_ORDER: [Net; Net::TRAINED.len()] = [
    Net::Rudder,
    Net::SapNospatial,
    Net::Bc,
    Net::Darla,
    Net::SapEnsemble,
    Net::Dynamics,
    Net::Sap,
    Net::BcPrivileged,
];

fn checkpoint<S, P>(
    net: Net,
    data: &Dataset<S>,
    seed: u64,
    train: impl Serialize,
    report: impl Serialize,
    params: P,
) -> NetCheckpoint<P> {
    let env = data.header.env.as_str();
    NetCheckpoint::new(
        net.name(),
        env,
        &data.header.level,
        seed,
        train,
        report,
        params,
    )
}

/// Progress of a training run: `(network, iteration, total, running loss)`.
pub type TrainProgress<'a> = dyn FnMut(Net, usize, usize, f32) + Send + 'a;

/// Trains the networks `nets` on `data`, collected in our engine (its world
/// rebuilt from the data's header).
pub fn train_models(
    exp: &PlatformerExperiment,
    data: &Dataset<PlatformerState>,
    nets: &[Net],
    seed: u64,
    progress: &mut TrainProgress,
) -> Result<Models> {
    let env = super::collect::dataset_world(data)?;
    train_models_in(exp, &env, data, nets, seed, progress)
}

/// [`train_models`] on the stored steps of any Mario backend.
pub fn train_models_in<W: MarioSteps>(
    exp: &PlatformerExperiment,
    env: &W,
    data: &Dataset<W::Step>,
    nets: &[Net],
    seed: u64,
    progress: &mut TrainProgress,
) -> Result<Models> {
    exp.validate()?;
    if let Some(n) = nets.iter().find(|n| !Net::TRAINED.contains(n)) {
        return Err(Error::UnknownNetwork {
            name: n.name().into(),
            known: Net::names(&Net::TRAINED).join(", "),
        });
    }
    if data.header.env != W::ENV {
        return Err(Error::data(format!(
            "the data was collected in `{}`, not `{}`",
            data.header.env,
            W::ENV
        )));
    }
    let privileged = is_privileged(&data.header);
    if let Some(&n) = nets.iter().find(|&&n| {
        matches!(n, Net::Bc | Net::BcPrivileged) && (n == Net::BcPrivileged) != privileged
    }) {
        return Err(Error::data(format!(
            "`{}` trains on near-optimal data (`sap collect --policy privileged`) and `bc` on exploration data; `{n}` was given {}",
            Net::BcPrivileged,
            if privileged {
                "near-optimal data"
            } else {
                "exploration data"
            }
        )));
    }
    let trajs: &[Trajectory<W::Step>] = &data.trajectories;
    let progress = std::sync::Mutex::new(progress);
    let report = |net: Net, i: usize, total: usize, l: f32| {
        if let Ok(mut p) = progress.lock() {
            p(net, i, total, l)
        }
    };
    // One job per network; two workers share them, as burn's CPU backend
    // trains these small networks on one core each.
    let job = |net: Net| -> Result<Trained> {
        let s = seed::derive(seed, net.name());
        match net {
            Net::Sap | Net::SapNospatial => {
                let kind = if net == Net::Sap {
                    ViewKind::Regions
                } else {
                    ViewKind::Whole
                };
                let agg = data::score_data(env, trajs, &exp.label, (kind, exp.view), s)?;
                let total = exp.scorer.iterations;
                let (params, r): (_, TrainReport) = fit::train_score_cnn(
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
            Net::SapEnsemble => {
                let s = seed::derive(seed, Net::Sap.name());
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
            Net::Dynamics => {
                let d = data::dynamics_data(
                    env,
                    trajs,
                    (&exp.dynamics_net, &exp.dynamics_data),
                    exp.dynamics.samples,
                    s,
                )?;
                let total = exp.dynamics.iterations;
                let (params, r): (_, SupervisedReport) =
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
            Net::Rudder => {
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
            Net::Darla => {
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
            Net::PpoRnd => Err(Error::internal("`ppo-rnd` trains in the level (`sap rl`)")),
            Net::Bc | Net::BcPrivileged => {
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
    let todo: Vec<Net> = TRAIN_ORDER
        .into_iter()
        .filter(|n| nets.contains(n))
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
    let mut m = Models::default();
    // Near-optimal data is not the exploration row of the training level.
    m.exploration = (!privileged).then(|| Exploration::of(data));
    for (net, r) in done
        .into_inner()
        .map_err(|_| Error::internal("a training worker failed"))?
    {
        m.insert(net, r?)?;
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::ENV;
    use crate::platformer::config::Method;
    use crate::platformer::eval::evaluate;
    use crate::platformer::models::default_nets;
    use crate::weights::WeightSource;
    use sap_datasets::platformer::RunnerConfig;

    #[test]
    fn the_training_order_holds_every_network_once() {
        let mut order = TRAIN_ORDER.to_vec();
        let mut nets = Net::TRAINED.to_vec();
        order.sort_unstable();
        nets.sort_unstable();
        assert_eq!(order, nets);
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
        assert_eq!(default_nets(&good.header), [Net::BcPrivileged]);
        let e = train_models(&exp, &good, &[Net::Bc], 0, &mut |_, _, _, _| {}).expect_err("not bc");
        assert!(e.to_string().contains("near-optimal"), "{e}");
        let e = train_models(
            &exp,
            &explored,
            &[Net::BcPrivileged],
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
        assert!(m.has(Net::BcPrivileged) && !m.has(Net::Bc) && m.exploration.is_none());
        let dir = tempfile::tempdir().expect("tmp");
        m.save(dir.path()).expect("saves");
        let back = Models::load(&WeightSource::Dir(dir.path().to_path_buf()), ENV).expect("loads");
        let cloned = back.get(Net::BcPrivileged).expect("held").clone();
        let Trained::Score(mut as_bc) = cloned else {
            panic!("a cloning network")
        };
        as_bc.net = Net::Bc.name().into();
        let both = Models::default()
            .with(Net::Bc, Trained::Score(as_bc))
            .and_then(|m| m.merge(back.clone()))
            .expect("merges");
        assert!(both.has(Net::Bc) && both.has(Net::BcPrivileged));
        assert!(
            back.clone().merge(back.clone()).is_err(),
            "one network twice is ambiguous"
        );
        exp.eval.methods = vec![Method::Clone { privileged: true }];
        let report = evaluate(&exp, &back, &[level()], "train", None, 1, &mut |_, _, _| {})
            .expect("evaluates");
        assert!(report.find(Net::BcPrivileged.name(), "train").is_some());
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
        assert_eq!(default_nets(&data.header).len(), Net::TRAINED.len() - 4);
        let nets: Vec<Net> = Net::TRAINED
            .into_iter()
            .filter(|&n| n != Net::BcPrivileged)
            .collect();
        let m = train_models(&exp, &data, &nets, 2, &mut |_, _, _, _| calls += 1).expect("trains");
        assert!(calls >= 4);
        let dir = tempfile::tempdir().expect("tmp");
        m.save(dir.path()).expect("saves");
        let back = Models::load(&WeightSource::Dir(dir.path().to_path_buf()), ENV).expect("loads");
        // Weights round-trip exactly (reports hold f64 timings, which JSON
        // need not reproduce to the last bit).
        for net in [Net::Sap, Net::Bc] {
            let params = |m: &Models| m.score(net).map(|c| c.params.clone());
            assert_eq!(params(&back), params(&m), "{net}");
        }
        // The ensemble: `members - 1` scorers beside SAP's, each its own fit
        // of the same labels, read back exactly; planning takes all three.
        let extra = &back.ensemble().expect("ensemble").params.members;
        assert_eq!(extra, &m.ensemble().expect("ensemble").params.members);
        assert_eq!(extra.len(), exp.ensemble.members - 1);
        let sap = &m.score(Net::Sap).expect("sap").params;
        assert!(extra.iter().all(|p| p.config == sap.config && p != sap));
        assert_ne!(extra[0], extra[1]);
        assert_eq!(back.ensemble_of().expect("an ensemble").len(), 3);
        exp.eval.methods = Method::list(&["sap-ensemble"]).expect("a method");
        let train = sap_datasets::levels::shipped("train").expect("shipped");
        let report = evaluate(&exp, &back, &[train], "train", None, 1, &mut |_, _, _| {})
            .expect("evaluates");
        assert!(report.find("sap-ensemble", "train").is_some());
        let other =
            train_models(&exp, &data, &[Net::Sap], 3, &mut |_, _, _, _| {}).expect("trains");
        let ensemble = back.get(Net::SapEnsemble).expect("ensemble").clone();
        let mixed = other.with(Net::SapEnsemble, ensemble).expect("kind");
        let e = mixed.ensemble_of().expect_err("another seed's SAP");
        assert!(e.to_string().contains("not one ensemble"), "{e}");
        assert_eq!(
            back.dynamics().map(|c| &c.params),
            m.dynamics().map(|c| &c.params)
        );
        assert_eq!(
            back.exploration
                .as_ref()
                .expect("distances")
                .distances
                .len(),
            12
        );
        assert_eq!(
            back.score(Net::SapNospatial)
                .expect("nospatial")
                .params
                .config
                .side,
            36
        );
        let e = train_models(&exp, &data, &[Net::PpoRnd], 2, &mut |_, _, _, _| {})
            .expect_err("not trained from data");
        assert!(e.to_string().contains("unknown network"), "{e}");
        assert!("magic".parse::<Net>().is_err() && Net::trained("ppo-rnd").is_err());
        assert!(Models::load(&WeightSource::Dir(dir.path().join("nothing")), ENV).is_err());
    }
}
