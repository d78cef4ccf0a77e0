//! What the explorer shows of the reacher: one-step scores over a side-view
//! slice of the table, the 26 sub-region scores of a placed hand, and
//! recorded rollouts whose plans are drawn in the side view.

use super::agent::agent_for;
use super::config::{Method, ReacherExperiment};
use super::models::Models;
use crate::error::Result;
use crate::eval::MpcPolicy;
use crate::rollout::{Decision, Explained, Rollout, imagine, record};
use crate::scorer::ScoringNet;
use sap_datasets::{BiasedRandomWalk, UniformRandom};
use sap_envs::ContingentView;
use sap_envs::reacher::{Reacher, ReacherState, SIDE_PX};

/// Hand positions scored per network call: bounds a score map's memory
/// (each view is 15^3 floats) without losing the batching.
const CHUNK: usize = 1024;
/// How far below the table top and above the highest block a frame reaches, voxels.
const BELOW_TABLE: i32 = 10;
const ABOVE_BLOCKS: i32 = 30;
/// A frame shows at least this many voxels above the table.
const MIN_ABOVE_TABLE: i32 = 70;

/// A side view's rectangle of hand positions: every `y` of the cube, `z`
/// from just below the table to well above the highest block, at one `x`
/// (the slice across the table). Column `c`, row `r` is the hand at
/// `y = c`, `z = top - 1 - r` (rows top down, as in the picture).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SideFrame {
    pub x: i32,
    pub width: usize,
    /// The first voxel row above the frame.
    pub top: i32,
    pub height: usize,
}

impl SideFrame {
    /// The frame of `env` at slice `x` (clamped into the cube).
    pub fn new(env: &Reacher, x: i32) -> Self {
        let n = env.config().side as i32;
        let table = env.table_voxel();
        let highest = env.blocks().iter().map(|b| b.hi[2]).max().unwrap_or(table);
        let bottom = (table - BELOW_TABLE).max(0);
        let top = (table + MIN_ABOVE_TABLE).max(highest + ABOVE_BLOCKS).min(n);
        Self {
            x: x.clamp(0, n - 1),
            width: n as usize,
            top,
            height: (top - bottom) as usize,
        }
    }

    /// The slice through the hand's start: the default view.
    pub fn at_start(env: &Reacher) -> Self {
        Self::new(env, env.config().voxel(env.config().start_m[0]))
    }

    /// The hand at column `c`, row `r`.
    pub fn hand(&self, c: usize, r: usize) -> [i32; 3] {
        [self.x, c as i32, self.top - 1 - r as i32]
    }

    /// The frame's column and row of a voxel's `(y, z)`.
    pub fn cell(&self, y: i32, z: i32) -> [i32; 2] {
        [y, self.top - 1 - z]
    }

    /// The frame in side-view picture pixels: left, top, width, height.
    pub fn rect(&self, env: &Reacher) -> [f32; 4] {
        let (n, px) = (env.config().side as f32, SIDE_PX as f32);
        [
            0.0,
            (n - self.top as f32) * px,
            self.width as f32 * px,
            self.height as f32 * px,
        ]
    }
}

fn at(hand: [i32; 3]) -> ReacherState {
    let hand = hand.map(|v| v as i16);
    ReacherState {
        hand,
        start: hand,
        moves: [[0; 3]; 3],
        step: 0,
    }
}

/// One-step scores of every action with the hand at every position of
/// `frame`: `[row][column][action]` (a fraction of a second for the
/// default world's 200 x 80).
pub fn side_scores(net: &ScoringNet, env: &Reacher, frame: &SideFrame) -> Vec<f32> {
    let v = env.view_shape().len();
    let cells: Vec<[i32; 3]> = (0..frame.height)
        .flat_map(|r| (0..frame.width).map(move |c| frame.hand(c, r)))
        .collect();
    let mut views = vec![0.0; CHUNK * v];
    let mut scores = Vec::with_capacity(cells.len() * net.layout.actions);
    for chunk in cells.chunks(CHUNK) {
        for (hand, view) in chunk.iter().zip(views.chunks_mut(v)) {
            env.write_view(&at(*hand), view);
        }
        scores.extend(net.step_scores(&views[..chunk.len() * v]));
    }
    scores
}

/// Per action, each of the 26 sub-regions' scores with the hand at `hand`
/// (`[action][region]`, regions in the window's order).
pub fn hand_region_scores(net: &ScoringNet, env: &Reacher, hand: [i32; 3]) -> Vec<Vec<f32>> {
    let mut view = vec![0.0; env.view_shape().len()];
    env.write_view(&at(hand), &mut view);
    net.by_action(&view)
}

fn locate(env: &Reacher, s: &ReacherState) -> [f32; 2] {
    env.side_point(s.hand.map(i32::from))
}

impl Explained<Reacher> for MpcPolicy<ReacherState> {
    /// The imagined paths come from the planner's own dynamics, as it planned.
    fn explain(&mut self, env: &Reacher, state: &ReacherState, keep: usize) -> Option<Decision> {
        let plan = self.last.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            imagine(self.dynamics.as_mut(), state, actions, |s| locate(env, s))
        }))
    }
}

impl Explained<Reacher> for UniformRandom {
    fn explain(&mut self, _: &Reacher, _: &ReacherState, _: usize) -> Option<Decision> {
        None
    }
}

impl Explained<Reacher> for BiasedRandomWalk {
    fn explain(&mut self, _: &Reacher, _: &ReacherState, _: usize) -> Option<Decision> {
        None
    }
}

/// Runs `method` for one episode of `env` from `seed` (as evaluation does),
/// keeping up to `keep` candidates per decision; positions in side-view
/// pixels. The result is the progress along y in metres (the terminal reward).
pub fn rollout(
    exp: &ReacherExperiment,
    nets: &Models,
    env: &mut Reacher,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<Rollout> {
    let mut agent = agent_for(Method::parse(method)?, exp, env, nets)?;
    let picture = env.clone();
    let (steps, end, t) = record(env, agent.as_mut(), (seed, keep), stop, &|s| {
        (locate(&picture, s), 0)
    })?;
    Ok(Rollout {
        method: method.to_string(),
        level: env.layout().name.clone(),
        seed,
        steps,
        end,
        result: t.terminal_reward,
        metric: "progress".into(),
        terminated: t.terminated,
        ending: if t.terminated {
            "reached the goal"
        } else {
            "time limit"
        }
        .into(),
        voxels: t.states.iter().map(|s| s.hand.map(i32::from)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::PlannerConfig;
    use crate::scorer::{ScoreLayout, ScorerConfig};
    use sap_envs::Env;

    fn net(env: &Reacher) -> ScoringNet {
        let layout = ScoreLayout {
            view: env.view_shape(),
            actions: env.spec().action_count(),
            spatial: true,
        };
        let mlp = crate::mlp::Mlp::init(&layout.dims(&[16]), 5, &burn::prelude::Device::flex());
        ScoringNet::new(ScorerConfig::default(), layout, 1.0, mlp)
    }

    /// The frame covers the table's top and the blocks, its picture
    /// rectangle sits where the side view draws those voxels, and every
    /// cell's score is the planner's score of that hand.
    #[test]
    fn side_scores_are_the_planners_scores_of_each_hand() {
        let env = Reacher::paper(&Default::default(), "C").expect("C");
        let frame = SideFrame::at_start(&env);
        assert_eq!(frame.x, 100);
        let table = env.table_voxel();
        assert!(frame.top > env.blocks()[0].hi[2] && frame.top - (frame.height as i32) < table);
        let [_, top, w, h] = frame.rect(&env);
        let [_, y] = env.side_point(frame.hand(0, 0));
        assert!(y > top && y < top + SIDE_PX as f32, "{y} vs {top}");
        assert_eq!((w, h), (400.0, 2.0 * frame.height as f32));
        assert_eq!(frame.cell(7, frame.top - 1 - 3), [7, 3]);
        let net = net(&env);
        let scores = side_scores(&net, &env, &frame);
        assert_eq!(scores.len(), frame.width * frame.height * 8);
        let mut scorer = crate::scorer::ViewScorer::new(env.clone(), net.clone()).expect("fits");
        for (c, r) in [(0, 0), (35, 40), (199, frame.height - 1)] {
            let state = at(frame.hand(c, r));
            let mut one = [0.0; 8];
            crate::plan::Scorer::score(
                &mut scorer,
                &vec![state; 8],
                &[0, 1, 2, 3, 4, 5, 6, 7],
                &mut one,
            );
            let i = (r * frame.width + c) * 8;
            for a in 0..8 {
                assert!(
                    (scores[i + a] - one[a]).abs() < 1e-5,
                    "cell {c},{r} action {a}"
                );
            }
            let regions = hand_region_scores(&net, &env, frame.hand(c, r));
            assert_eq!(regions.len(), 8);
            assert_eq!(regions[0].len(), 26);
            for a in 0..8 {
                let sum: f32 = regions[a].iter().sum();
                assert!((sum - one[a]).abs() < 1e-4, "regions sum to the step score");
            }
        }
    }

    /// A recorded MPC rollout reaches the goal with the world as dynamics and
    /// MBHP's prior, and each chosen plan's first imagined position is where
    /// the hand went next.
    #[test]
    fn rollouts_show_the_plans_the_hand_followed() {
        let exp = ReacherExperiment {
            plan: PlannerConfig {
                samples: 32,
                ..ReacherExperiment::default().plan
            },
            ..Default::default()
        };
        let mut env = exp.world("B").expect("B");
        let r = rollout(
            &exp,
            &Models::default(),
            &mut env,
            "mbhp-perfect",
            (4, 3),
            &|| false,
        )
        .expect("runs");
        assert!(r.terminated, "reaches the goal in {} steps", r.steps.len());
        assert!((r.result - 0.9).abs() < 0.06, "progress {}", r.result);
        assert_eq!(r.voxels.len(), r.steps.len() + 1);
        assert_eq!(env.side_point(r.voxels[1]), [r.steps[1].x, r.steps[1].y]);
        for (now, next) in r.steps.iter().zip(r.steps.iter().skip(1)) {
            let d = now.decision.as_ref().expect("a planning method explains");
            assert_eq!(d.candidates.len(), 3);
            assert_eq!(d.candidates[0].path[0], [next.x, next.y]);
        }
        let random = rollout(
            &exp,
            &Models::default(),
            &mut env,
            "random",
            (4, 3),
            &|| false,
        )
        .expect("runs");
        assert!(random.steps.iter().all(|s| s.decision.is_none()));
    }
}
