//! The blocked-reacher experiment: exploration data on configuration A,
//! SAP's scorer on the hand's 26 voxel sub-regions, and zero-shot
//! evaluation on A-D by the steps taken to reach the goal. Planning uses the
//! shared MPC; `-perfect` methods plan with the world itself, the others with
//! the learned dynamics ([`dynamics`]). Laid out as every world is
//! (docs/architecture.md): [`config`], [`collect`], [`models`], [`train`],
//! [`agent`], [`eval`], [`rollout`]; and this world's own networks,
//! [`dynamics`] (the voxel dynamics) and [`rudder`] (RUDDER's features).

pub mod agent;
pub mod collect;
pub mod config;
pub mod dynamics;
pub mod eval;
pub mod models;
pub mod rollout;
pub mod rudder;
pub mod train;

pub const ENV: &str = crate::World::Reacher.name();
/// The configuration the exploration data comes from.
pub const TRAIN_LEVEL: &str = "A";

#[cfg(test)]
mod tests {
    use super::TRAIN_LEVEL;
    use super::agent::agent_for;
    use super::collect::collect_data;
    use super::config::{Method, ReacherExperiment};
    use super::eval::episode_steps;
    use super::models::Models;
    use super::train::train_scorer;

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
            let nets = Models {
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
