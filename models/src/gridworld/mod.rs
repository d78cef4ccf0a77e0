//! The hidden-reward gridworld end to end: collect exploration data on the
//! training layout, train SAP and its no-spatial ablation, evaluate them
//! zero-shot on unseen layouts against a random policy and an oracle that
//! plans with the hidden reward. Laid out as every world is
//! (docs/architecture.md): [`config`], [`collect`], [`models`], [`train`],
//! [`agent`], [`eval`], [`rollout`]; and [`probe`], what a scorer learned
//! against the hidden reward. Nothing here re-implements the world.

pub mod agent;
pub mod collect;
pub mod config;
pub mod eval;
pub mod models;
pub mod probe;
pub mod rollout;
pub mod train;

pub const ENV: &str = crate::World::Gridworld.name();

#[cfg(test)]
mod tests {
    use super::collect::{collect_data, dataset_world};
    use super::config::GridworldExperiment;
    use super::models::Models;
    use super::probe::{category_scores, layout_category_scores, spearman};
    use super::rollout::{cell_region_scores, placed, rollout, score_grid};
    use super::train::train_method;
    use crate::scorer::ViewScorer;
    use sap_envs::gridworld::{GridState, Gridworld, LayoutId};

    /// A small but real run: exploration data, SAP training, category ranking.
    #[test]
    fn sap_learns_the_hidden_reward_ranking() {
        let mut exp = GridworldExperiment::default();
        exp.explore.trajectories = 600;
        exp.scorer.iterations = 3000;
        exp.scorer.lr_decay_at = 2500;
        let data = collect_data(&exp, 1, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("the data's world");
        let ckpt = train_method(&data, &env, &exp.scorer_net, &exp.scorer, 1, &mut |_, _| {})
            .expect("trains");
        let net = ckpt.net();
        let rho = spearman(
            &category_scores(&net, &env),
            env.categories().hidden_rewards(),
        );
        assert!(rho >= 0.9, "category Spearman {rho}");
        let unseen = exp.world(LayoutId::Test(1)).expect("valid");
        let (learned, hidden) = layout_category_scores(&net, &unseen);
        let rho = spearman(&learned, &hidden);
        assert!(rho >= 0.9, "unseen-layout Spearman {rho}");

        // The explorer's score grid is the planner's scorer at every cell
        // (with nothing collected, and with every object collected: then no
        // cell's view shows one), and each cell's sub-region scores sum to it.
        let start = GridState::start(8, 0, 0);
        let cleared = GridState {
            consumed: vec![u64::MAX; start.consumed.len()],
            ..start.clone()
        };
        let mut scorer = ViewScorer::new(unseen.clone(), net.clone()).expect("fits");
        for base in [&start, &cleared] {
            let grid = score_grid(&net, &unseen, base);
            assert_eq!(grid.len(), 8 * 8 * 4);
            for (row, col) in [(0u16, 0u16), (3, 5), (7, 2)] {
                let s = placed(base, row, col);
                let mut out = [0.0f32; 4];
                crate::plan::Scorer::score(
                    &mut scorer,
                    &[s.clone(), s.clone(), s.clone(), s],
                    &[0, 1, 2, 3],
                    &mut out,
                );
                let regions = cell_region_scores(&net, &unseen, base, (row, col));
                for a in 0..4 {
                    let i = (usize::from(row) * 8 + usize::from(col)) * 4 + a;
                    assert!((grid[i] - out[a]).abs() < 1e-4, "{} vs {}", grid[i], out[a]);
                    assert_eq!(regions[a].len(), 9);
                    assert!((regions[a].iter().sum::<f32>() - grid[i]).abs() < 1e-4);
                }
            }
        }
        let empty = score_grid(&net, &unseen, &cleared);
        assert_ne!(
            score_grid(&net, &unseen, &start),
            empty,
            "collected objects leave the views"
        );
        // SAP's rollout on the unseen layout earns more than a random walk's.
        let models = Models {
            sap: Some(net),
            sap_nospatial: None,
        };
        let mut env = unseen.clone();
        let ret = |m: &str, env: &mut Gridworld| {
            (0..10)
                .map(|seed| {
                    rollout(&exp, &models, env, m, (seed, 1), &|| false)
                        .expect("runs")
                        .0
                        .result
                })
                .sum::<f32>()
        };
        let (sap, random) = (ret("sap", &mut env), ret("random", &mut env));
        assert!(
            sap > random + 2.0,
            "sap {sap} vs random {random} over 10 episodes"
        );
    }
}
