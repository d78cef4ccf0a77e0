//! Every method on every configuration, by the steps taken to the goal.

use super::agent::agent_for;
use super::config::ReacherExperiment;
use super::models::Models;
use super::{ENV, TRAIN_LEVEL};
use crate::error::{Error, Result};
use crate::eval::{Report, ReportRow, Split, by_level_and_method, summarise};
use sap_datasets::Policy;
use sap_datasets::explore::run_episode;
use sap_envs::reacher::Reacher;
use sap_envs::seed;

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
    nets: &Models,
    seed: u64,
    progress: &(dyn Fn(&str, &str, &[f32]) + Sync),
) -> Result<Report> {
    exp.validate()?;
    let methods = &exp.eval.methods;
    for &m in methods {
        nets.check(m)?;
    }
    let results = by_level_and_method(methods, &exp.eval.levels, 2, |&method, level| {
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
