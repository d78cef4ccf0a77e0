//! The policy a method names, built from the networks it needs.

use super::config::{Method, PlatformerExperiment, Score};
use super::models::{Models, Net, missing};
use super::policy::{Agent, ClonePolicy, DynamicsSource, PlatformerMpc, ScoreSource};
use super::rudder::RudderPolicy;
use crate::error::{Error, Result};
use crate::plan::PlannerConfig;
use sap_datasets::platformer::Runner;
use sap_envs::MarioWorld;

/// The policy a method names, built from the trained networks it needs.
pub fn agent_for<E: MarioWorld>(
    method: &Method,
    exp: &PlatformerExperiment,
    env: &E,
    models: &Models,
) -> Result<Agent<E>> {
    let need = |net: Net| models.need_score(net).map(|c| c.params.clone());
    match method {
        Method::Explore => Ok(Agent::Explore(Runner::new(exp.explore.clone()))),
        Method::Clone { privileged } => {
            let net = if *privileged {
                Net::BcPrivileged
            } else {
                Net::Bc
            };
            Ok(Agent::Clone(Box::new(ClonePolicy::new(&need(net)?)?)))
        }
        Method::Rl => {
            let params = need(Net::PpoRnd)?;
            Ok(Agent::Clone(Box::new(ClonePolicy::new(&params)?)))
        }
        Method::Darla => {
            let net = models.darla().ok_or_else(|| missing(Net::Darla))?;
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
            let learned_dynamics = || models.need_dynamics().map(|d| d.params.clone());
            let scores = match *score {
                Score::Sap => ScoreSource::Learned(Box::new(need(Net::Sap)?)),
                Score::SapEnsemble => ScoreSource::Ensemble(models.ensemble_of()?),
                Score::SapNospatial => ScoreSource::Learned(Box::new(need(Net::SapNospatial)?)),
                Score::Mbhp => ScoreSource::Prior,
                Score::Oracle => ScoreSource::TrueReward,
                // RUDDER carries its LSTM's memory through the plan: its own MPC.
                Score::Rudder if *perfect => {
                    return Err(Error::unsupported(
                        "RUDDER plans with the learned dynamics only (no `rudder-perfect`)",
                    ));
                }
                Score::Rudder => {
                    let net = models.rudder().ok_or_else(|| missing(Net::Rudder))?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
        // Every name reads back as the method it names (the oracle always
        // plans with the engine: `oracle-perfect` is written `oracle`).
        let mut names: Vec<String> = ["bc", "bc-privileged", "darla", "ppo-rnd", "explore"]
            .map(String::from)
            .to_vec();
        for score in Score::ALL {
            for suffix in ["", "-perfect", "-h8", "-perfect-h12"] {
                names.push(format!("{}{suffix}", score.name()));
            }
        }
        for name in &names {
            let m = Method::parse(name).expect("parses");
            assert_eq!(Method::parse(&m.to_string()).expect("again"), m, "{name}");
            let canonical = name.replace("oracle-perfect", "oracle");
            assert_eq!(m.to_string(), canonical, "{name}");
        }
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
        for (name, says, unsupported) in [
            ("rudder-perfect", "learned dynamics only", true),
            ("rudder", "`rudder`", false),
            ("darla", "`darla`", false),
        ] {
            let method = Method::parse(name).expect("parses");
            let e = agent_for(&method, &exp, &env, &m).err();
            let text = e.as_ref().map(|e| e.to_string());
            assert!(
                text.as_deref().is_some_and(|e| e.contains(says)),
                "{name}: {text:?}"
            );
            // Asking a method for what it does not do, or for a network not loaded.
            let kind = matches!(e, Some(Error::Unsupported(_)));
            assert_eq!(kind, unsupported, "{name}: {e:?}");
            assert_eq!(matches!(e, Some(Error::MissingNetwork(_))), !unsupported);
        }
    }
}
