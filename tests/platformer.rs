//! The Mario-like world end to end: real layouts, the planner with the true
//! model, and the `sap play` / `sap collect` commands.

use sap_envs::Env;
use sap_envs::level;
use sap_envs::platformer::{Platformer, PlatformerConfig, Status};
use sap_envs::seed;
use sap_models::plan::{self, EnvDynamics, PlannerConfig, TrueReward};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub fn shared_level(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/levels")
        .join(rel)
}

/// A layout by path, or relative to `../shared/levels`.
fn load(rel: &str) -> level::Level {
    let path = if Path::new(rel).is_absolute() {
        PathBuf::from(rel)
    } else {
        shared_level(rel)
    };
    let text = std::fs::read_to_string(path).expect("level file is present");
    level::parse(&text, rel, None).expect("valid layout")
}

/// MPC with the world itself and its distance reward, the paper's planner
/// settings (128 sequences, horizon 10, discount 0.95), no sticky actions.
fn plan_through(rel: &str, seed_: u64) -> (Status, i32, usize) {
    let config = PlatformerConfig {
        sticky: 0.0,
        ..Default::default()
    };
    let mut env = Platformer::new(load(rel), config.clone()).expect("config");
    let layout = Arc::clone(env.layout());
    let model = || Platformer::with_layout(Arc::clone(&layout), config.clone());
    let mut dynamics = EnvDynamics::new(model());
    let mut scorer = TrueReward::new(model());
    let planner = PlannerConfig {
        horizon: 10,
        samples: 128,
        discount: 0.95,
    };
    let mut rng = seed::rng(seed_);
    env.reset(seed_);
    let mut steps = 0;
    loop {
        let state = env.state().expect("reset").clone();
        let p = plan::plan(&planner, 5, &mut scorer, &mut dynamics, &state, &mut rng);
        steps += 1;
        if env.advance(p.action).expect("alive").done() {
            break;
        }
    }
    let s = env.state().expect("state");
    (s.world.status, Platformer::x_pos(s), steps)
}

#[test]
fn planner_with_the_true_model_completes_vglc_1_1() {
    let (status, x, steps) = plan_through("vglc/Processed/mario-1-1.txt", 0);
    assert_eq!(
        status,
        Status::Flag,
        "stopped at x_pos {x} after {steps} steps"
    );
}

pub fn shipped_level(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../datasets/levels")
        .join(name)
}

#[test]
fn shipped_levels_have_three_themes_reachable_exits_and_are_plannable() {
    use sap_envs::platformer::{Layout, reach};
    let mut themes = vec![];
    for name in ["train.txt", "caves.txt", "keep.txt"] {
        let path = shipped_level(name);
        let text = std::fs::read_to_string(&path).expect("shipped level");
        let level = level::parse(&text, name, None).expect("valid");
        themes.push(level.theme);
        let config = PlatformerConfig {
            sticky: 0.0,
            ..Default::default()
        };
        let r = reach::exit_reachable(&Layout::new(level), &config, 200_000);
        assert!(r.reachable, "{name}: best x {}", r.best_x);
        // Random shooting with a 10-step horizon sometimes jumps too late;
        // most seeds must get through.
        let runs: Vec<_> = (1..=3)
            .map(|s| plan_through(path.to_str().expect("utf-8 path"), s))
            .collect();
        let flags = runs.iter().filter(|r| r.0 == Status::Flag).count();
        assert!(flags >= 2, "{name}: {runs:?}");
    }
    themes.dedup();
    assert_eq!(themes.len(), 3, "{themes:?}");
}
