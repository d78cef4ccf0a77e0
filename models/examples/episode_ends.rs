//! Where and how a Mario method's episodes end: for each seed, the distance,
//! the steps, the final position (level pixels) and how many decisions chose
//! a plan that the model said would end the episode (an end it saw coming but
//! could not plan around), and how often each action was chosen. The README's
//! "where SAP loses" and "standing still at the start" diagnoses came from
//!
//! ```sh
//! cargo run --release -p sap-models --example episode_ends -- runs/m11/models \
//!   datasets/levels/vglc/processed/mario-3-1.txt sap-perfect 8
//! ```
//!
//! An optional fifth argument is a `--config` file for the experiment (its `[plan]`, say).

use sap_envs::platformer::ACTION_NAMES;
use sap_envs::{Env, MarioWorld};
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::models::{Models, Net};
use sap_models::platformer::planner::FrozenScorer;
use sap_models::platformer::rollout::rollout;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (models, level, method, episodes, config) = match args.as_slice() {
        [m, l, a, e] => (m, l, a, e, None),
        [m, l, a, e, c] => (m, l, a, e, Some(c)),
        _ => {
            return Err(
                "usage: episode_ends MODELS LEVEL_FILE METHOD EPISODES [CONFIG.toml]".into(),
            );
        }
    };
    let source = sap_models::weights::WeightSource::Dir(models.into());
    let models = Models::load(&source, sap_models::platformer::ENV)?;
    let path = Path::new(level);
    let name = path
        .file_stem()
        .map_or("level".into(), |s| s.to_string_lossy());
    let level = sap_envs::level::parse(&std::fs::read_to_string(path)?, &name, None)
        .map_err(|e| format!("{e:?}"))?;
    let exp: PlatformerExperiment = match config {
        Some(c) => toml::from_str(&std::fs::read_to_string(c)?)?,
        None => PlatformerExperiment::default(),
    };
    let mut env = exp.world(level)?;
    let mut chosen = [0usize; ACTION_NAMES.len()];
    let mut distances = vec![];
    for seed in 0..episodes.parse::<u64>()? {
        let (r, _) = rollout(&exp, &models, &mut env, method, (seed, 1, false), &|| false)?;
        for s in &r.steps {
            chosen[s.action] += 1;
        }
        distances.push(r.result);
        let foreseen = r
            .steps
            .iter()
            .filter_map(|s| s.decision.as_ref())
            .filter(|d| d.candidates[0].done.iter().any(|&p| p > 0.5))
            .count();
        println!(
            "seed {seed}: distance {:.0}, {} steps, {}, end at ({:.0}, {:.0}), {foreseen} decisions \
             planned an end",
            r.result,
            r.steps.len(),
            if r.terminated {
                "ended in the level"
            } else {
                "time limit"
            },
            r.end[0],
            r.end[1],
        );
    }
    if let Some(sap) = models.score(Net::Sap) {
        // What the scorer pays for each action where every episode starts.
        env.reset(0);
        let start = env.state().ok_or("no state after reset")?.clone();
        let (x, y) = MarioWorld::obs_position(&env, &start);
        let mut scorer = FrozenScorer::new(&sap.params);
        scorer.set_frame(&env.observe(&start).data);
        let regions = scorer.region_scores(x, y, ACTION_NAMES.len());
        let at_start: Vec<String> = ACTION_NAMES
            .iter()
            .zip(&regions)
            .map(|(a, r)| format!("{a} {:.1}", r.iter().sum::<f32>()))
            .collect();
        println!(
            "SAP's one-step scores at the start: {}",
            at_start.join(", ")
        );
    }
    let total = chosen.iter().sum::<usize>().max(1) as f64;
    let shares: Vec<String> = ACTION_NAMES
        .iter()
        .zip(chosen)
        .map(|(a, n)| format!("{a} {:.1}%", 100.0 * n as f64 / total))
        .collect();
    println!("actions chosen: {}", shares.join(", "));
    let mean = distances.iter().map(|&d| d as f64).sum::<f64>() / distances.len().max(1) as f64;
    println!("mean distance: {mean:.1}");
    Ok(())
}
