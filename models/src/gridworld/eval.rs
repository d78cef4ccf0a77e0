//! Every method on the training layout and unseen ones, whole or in shards.

use super::ENV;
use super::agent::agent_for;
use super::config::GridworldExperiment;
use super::models::Models;
use crate::error::Result;
use crate::eval::{Split, by_pair, returns_of};
use crate::shard::{Layout, Shape, Shard};
use sap_envs::gridworld::{Gridworld, LayoutId};
use sap_envs::seed;
use std::sync::Arc;

/// The cells of an evaluation, and how their returns become its report:
/// every configured method on the training layout (if asked) and on
/// `test_layouts` unseen layouts; besides one row per layout, rows with level
/// `all-test` pool the unseen layouts.
pub fn eval_shape(exp: &GridworldExperiment) -> Result<Shape> {
    Ok(Shape {
        env: ENV.into(),
        methods: exp.eval.methods.iter().map(|m| m.to_string()).collect(),
        levels: eval_layouts(exp)
            .into_iter()
            .map(|(l, split)| (l.name(), split))
            .collect(),
        episodes: exp.eval.episodes,
        metric: "return".into(),
        layout: Layout::ByMethodPooled,
    })
}

fn eval_layouts(exp: &GridworldExperiment) -> Vec<(LayoutId, Split)> {
    let cfg = &exp.eval;
    let mut layouts: Vec<(LayoutId, Split)> = vec![];
    if cfg.train_layout {
        layouts.push((LayoutId::Train, Split::Train));
    }
    layouts.extend((1..=cfg.test_layouts as u32).map(|k| (LayoutId::Test(k), Split::Test)));
    layouts
}

/// The returns of the episodes `shard` takes, as `results[layout][method]`.
/// Episodes share start states across methods (seeded by layout and episode
/// index), so methods are compared on equal terms.
pub fn evaluate_shard(
    exp: &GridworldExperiment,
    models: &Models,
    seed: u64,
    shard: Shard,
    progress: &mut (dyn FnMut(&str, &str) + Send),
) -> Result<Vec<Vec<Vec<f32>>>> {
    exp.validate()?;
    let cfg = &exp.eval;
    let categories = Arc::new(sap_envs::gridworld::Categories::new(&exp.env));
    let layouts = eval_layouts(exp);
    let progress = std::sync::Mutex::new(progress);
    by_pair(&cfg.methods, &layouts, 2, |&method, &(layout, _), pair| {
        let episodes = shard.episodes(pair, cfg.episodes);
        if episodes.is_empty() {
            return Ok(vec![]);
        }
        let name = layout.name();
        if let Ok(mut p) = progress.lock() {
            p(method.name(), &name);
        }
        let mut env = Gridworld::with_categories(&exp.env, layout, categories.clone())?;
        let mut policy = agent_for(method, exp, &env, models)?;
        Ok(returns_of(
            &mut env,
            &mut policy,
            &episodes,
            seed::derive(seed, &format!("eval/{name}")),
        )?)
    })
}
