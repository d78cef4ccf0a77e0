//! Every method on every level of a Mario backend, in shards or whole.

use super::ENV;
use super::agent::agent_for;
use super::config::PlatformerExperiment;
use super::models::Models;
use crate::error::Result;
use crate::eval::{Report, ReportRow, Split, by_pair, returns_of, summarise};
use crate::shard::{Layout, Shape, Shard, assemble};
use sap_datasets::platformer::Sight;
use sap_envs::level::Level;
use sap_envs::{MarioWorld, seed};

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
    let split_of = |name: &str| {
        if name == train_level {
            Split::Train
        } else {
            Split::Test
        }
    };
    Ok(Shape {
        env: worlds.env.into(),
        methods: exp.eval.methods.iter().map(|m| m.to_string()).collect(),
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
    let levels: Vec<usize> = (0..worlds.names.len()).collect();
    let progress = std::sync::Mutex::new(progress);
    by_pair(&exp.eval.methods, &levels, 2, |method, &l, pair| {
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
            p(&method.to_string(), name, episodes.len());
        }
        Ok(returns)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::config::Method;
    use crate::platformer::models::{Net, NetCheckpoint, Trained};
    use crate::platformer::net::{
        DynamicsCnnConfig, DynamicsCnnParams, ScoreCnnConfig, ScoreCnnParams,
    };

    #[test]
    fn mbhp_with_the_engine_runs_right_and_learned_nets_plan_valid_actions() {
        let mut exp = PlatformerExperiment::default();
        exp.eval.episodes = 1;
        exp.env.max_steps = 150;
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let new = |net: Net, p| NetCheckpoint::new(net.name(), ENV, "train", 0, (), (), p);
        let models = Models::default()
            .with(
                Net::Sap,
                Trained::Score(new(
                    Net::Sap,
                    ScoreCnnParams::init(&ScoreCnnConfig::default(), 4),
                )),
            )
            .and_then(|m| {
                m.with(
                    Net::Dynamics,
                    Trained::Dynamics(NetCheckpoint::new(
                        "dynamics",
                        ENV,
                        "train",
                        0,
                        (),
                        (),
                        DynamicsCnnParams::init(&DynamicsCnnConfig::default(), 5),
                    )),
                )
            })
            .expect("models");
        exp.eval.methods =
            Method::list(&["mbhp-perfect", "sap", "sap-h12", "explore"]).expect("methods");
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
        exp.eval.methods = Method::list(&["bc"]).expect("a method");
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
}
