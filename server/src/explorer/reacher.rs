//! The blocked reacher in the explorer: the paper's configurations `A`-`D`
//! and uploaded obstacle layouts (JSON), seen from the side (y to the right,
//! z up) at one slice across the table. Score maps put the hand at every
//! voxel of that slice; a placed hand shows its 26 sub-region scores;
//! rollouts are drawn in the side view; `voxels` gives the 3D scene.

use super::catalog::{Built, Catalog};
use super::error::{ApiError, LayoutProblem};
use super::kept::Kept;
use super::store::Store;
use super::world::*;
use sap_envs::reacher::{ACTION_NAMES, CONFIGS, Reacher, SIDE_PX, parse_layout, signs};
use sap_models::reacher::config::{Method, ReacherExperiment};
use sap_models::reacher::models::Models;
use sap_models::reacher::rollout::{SideFrame, hand_region_scores, rollout, side_scores};
use sap_models::scorer::ScoringNet;

const WORLD: &str = sap_models::World::Reacher.name();

pub struct ReacherView {
    exp: ReacherExperiment,
    nets: Models,
    levels: Catalog<Reacher>,
    /// Each kept rollout's hand voxel per state.
    kept: Kept<[i32; 3]>,
}

impl std::fmt::Debug for ReacherView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReacherView").finish_non_exhaustive()
    }
}

fn built(env: Reacher, name: String) -> Built<Reacher> {
    let n = env.config().side;
    Built {
        env,
        name,
        width: n,
        height: n,
    }
}

fn names() -> Vec<String> {
    ACTION_NAMES.iter().map(|s| s.to_string()).collect()
}

/// A sub-region's place from the hand, in the action names' terms
/// (`+y` ahead, `-z` below; `+x-y` ahead on x and behind).
fn region_name(d: [i32; 3]) -> String {
    let part = |v: i32, axis: &str| match v.signum() {
        1 => format!("+{axis}"),
        -1 => format!("-{axis}"),
        _ => String::new(),
    };
    ["x", "y", "z"]
        .iter()
        .zip(d)
        .map(|(axis, v)| part(v, axis))
        .collect()
}

impl ReacherView {
    /// Configurations `A`-`D` and, from `store`, every earlier upload; the
    /// networks must fit the default world (the server's is the default).
    pub fn new(nets: Models, store: Option<Store>) -> anyhow::Result<Self> {
        let view = Self {
            exp: ReacherExperiment::default(),
            nets,
            levels: Catalog::new(WORLD, store),
            kept: Kept::default(),
        };
        for (name, _) in CONFIGS {
            let env = view.exp.world(name)?;
            view.levels
                .add(name, built(env, format!("configuration {name}")), SHIPPED)?;
        }
        view.levels.reload(|s| view.build(&s.text, &s.name));
        Ok(view)
    }

    fn build(&self, text: &str, name: &str) -> Result<Built<Reacher>, ApiError> {
        let layout = parse_layout(text, &self.exp.env).map_err(|problems| {
            ApiError::layout(
                problems
                    .into_iter()
                    .map(|p| LayoutProblem {
                        line: p.line,
                        col: p.col,
                        field: (p.line == 0).then_some(p.at),
                        message: p.message,
                    })
                    .collect(),
            )
        })?;
        let env = Reacher::new(&self.exp.env, layout).map_err(ApiError::invalid)?;
        Ok(built(env, name.to_string()))
    }

    fn scorer(&self, model: &str) -> Result<&ScoringNet, ApiError> {
        pick_model(model, self.nets.sap.as_ref(), None)
    }

    /// The side view a request names: at its slice, else at a kept
    /// rollout step's hand, else at the hand's start (the blocks never move,
    /// so a step's frame is its slice).
    fn frame(&self, env: &Reacher, req: &FrameRequest) -> Result<SideFrame, ApiError> {
        let n = env.config().side as i32;
        let hand = match &req.rollout {
            Some(at) => Some(self.kept.get(at, &req.level)?.states[at.step][0]),
            None => None,
        };
        match req.slice.or(hand) {
            Some(x) if !(0..n).contains(&x) => Err(ApiError::invalid(format!(
                "slice = {x} is outside 0..{n} (voxels across the table)"
            ))),
            Some(x) => Ok(SideFrame::new(env, x)),
            None => Ok(SideFrame::at_start(env)),
        }
    }
}

impl WorldView for ReacherView {
    fn info(&self) -> WorldInfo {
        let env = &self.exp.env;
        let n = env.side as i32;
        WorldInfo {
            name: WORLD.into(),
            action_names: names(),
            methods: Method::ALL
                .iter()
                .filter(|&&m| self.nets.check(m).is_ok())
                .map(|m| m.name().to_string())
                .collect(),
            models: self.nets.sap.iter().map(|_| "sap".to_string()).collect(),
            objects: vec![],
            frame_side: n as usize,
            // The side view shows y and z: x's sign changes only the colour.
            arrows: (0..ACTION_NAMES.len())
                .map(|a| {
                    let s = signs(a);
                    [s[1] as f32, -s[2] as f32]
                })
                .collect(),
            episode_steps: env.max_steps,
            uploads: true,
            layout_help: format!(
                "JSON: {{\"name\": \"...\", \"blocks\": [{{\"min\": [x, y, z], \"max\": [x, y, z]}}, ...]}} in metres; the cube is {} m a side, the table top at z = {} m, the hand starts near {:?} and the goal plane is y = {} m",
                env.extent_m(),
                env.table_top_m,
                env.start_m,
                env.goal_y_m
            ),
            views: vec![],
            slice: Some([0, n - 1, env.voxel(env.start_m[0])]),
        }
    }

    fn levels(&self) -> Vec<LevelSummary> {
        self.levels.summaries()
    }

    fn level(&self, id: &str) -> Result<LevelDetail, ApiError> {
        let e = self.levels.entry(id)?;
        let side = (e.env.config().side as u32 * SIDE_PX) as i32;
        let [_, top, width, height] = SideFrame::at_start(&e.env).rect(&e.env);
        let text = serde_json::to_string_pretty(e.env.layout())
            .map_err(|err| ApiError::internal(err.to_string()))?;
        Ok(LevelDetail {
            summary: e.summary.clone(),
            rows: text.lines().map(String::from).collect(),
            png: format!("/api/levels/{id}/png?world={WORLD}"),
            pixel_width: side,
            pixel_height: side,
            max_camera: 0,
            screen: [width as i32, height as i32, top as i32],
        })
    }

    fn level_png(&self, id: &str) -> Result<Vec<u8>, ApiError> {
        self.levels.png(id, Reacher::render_side)
    }

    fn upload(&self, name: &str, text: &str) -> Result<LevelSummary, ApiError> {
        self.levels
            .upload(name, text, |name| self.build(text, name))
    }

    fn delete(&self, id: &str) -> Result<(), ApiError> {
        self.levels.remove(id)
    }

    /// The hand at every free voxel of the slice (`null` scores inside the
    /// table and blocks); `camera` has no meaning here.
    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError> {
        let net = self.scorer(&req.model)?;
        let e = self.levels.entry(&req.level)?;
        let frame = self.frame(&e.env, req)?;
        let mut scores = side_scores(net, &e.env, &frame);
        let a = ACTION_NAMES.len();
        let solid: Vec<bool> = (0..frame.height)
            .flat_map(|r| (0..frame.width).map(move |c| (c, r)))
            .map(|(c, r)| e.env.solid(frame.hand(c, r)))
            .collect();
        for (cell, _) in solid.iter().enumerate().filter(|(_, s)| **s) {
            scores[cell * a..(cell + 1) * a].fill(f32::NAN);
        }
        let mut map = score_map(
            &req.level,
            &req.model,
            (frame.width, frame.height),
            scores,
            0,
            frame.rect(&e.env),
            names(),
        );
        for (g, _) in map.greedy.iter_mut().zip(&solid).filter(|(_, s)| **s) {
            *g = NO_ACTION;
        }
        Ok(map)
    }

    /// `x`, `y`: the hand's column (its y voxel) and row in the score map.
    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError> {
        let net = self.scorer(&req.frame.model)?;
        let e = self.levels.entry(&req.frame.level)?;
        let frame = self.frame(&e.env, &req.frame)?;
        let (w, h) = (frame.width as i32, frame.height as i32);
        if !(0..w).contains(&req.x) || !(0..h).contains(&req.y) {
            return Err(ApiError::invalid(format!(
                "the hand's column must be within 0..{w} and its row within 0..{h}"
            )));
        }
        let hand = frame.hand(req.x as usize, req.y as usize);
        if e.env.solid(hand) {
            return Err(ApiError::invalid(format!(
                "the hand cannot be at {hand:?}: that voxel is inside the table or a block"
            )));
        }
        let scores = hand_region_scores(net, &e.env, hand);
        let window = &e.env.config().window;
        let (b, half) = (window.block as i32, (window.side() / 2) as i32);
        let offsets = window.offsets();
        Ok(RegionScores {
            x: req.x,
            y: req.y,
            action_names: names(),
            totals: scores.iter().map(|r| r.iter().sum()).collect(),
            scores,
            // Each region's top-left in the map: its lowest y and highest z.
            corners: offsets
                .iter()
                .map(|d| {
                    let lo = |k: usize| hand[k] - half + (d[k] + 1) * b;
                    frame.cell(lo(1), lo(2) + b - 1)
                })
                .collect(),
            side: b as usize,
            names: offsets.into_iter().map(region_name).collect(),
        })
    }

    fn object_grid(&self, _object: &str, _model: &str) -> Result<ObjectGrid, ApiError> {
        Err(ApiError::not_found(
            "the reacher has no object grid: its only objects are blocks, scored in its score map",
        ))
    }

    fn voxels(&self, id: &str) -> Result<VoxelScene, ApiError> {
        let e = self.levels.entry(id)?;
        let c = e.env.config();
        Ok(VoxelScene {
            level: id.to_string(),
            side: c.side,
            voxel_m: c.voxel_m,
            table_top: e.env.table_voxel(),
            goal_y: e.env.goal_voxel(),
            start: c.start_m.map(|m| c.voxel(m)),
            blocks: e.env.blocks().iter().map(|b| [b.lo, b.hi]).collect(),
        })
    }

    fn rollout(
        &self,
        req: &RolloutRequest,
        limits: &Limits,
        stop: &dyn Fn() -> bool,
    ) -> Result<RolloutAnswer, ApiError> {
        req.without_attribution(WORLD)?;
        let e = self.levels.entry(&req.level)?;
        let mut exp = self.exp.clone();
        let (plan, keep, steps) = req.capped(limits, &exp.plan, exp.env.max_steps)?;
        exp.plan = plan;
        let mut env = (*e.env).clone();
        env.set_max_steps(steps).map_err(ApiError::invalid)?;
        let mut r = rollout(
            &exp,
            &self.nets,
            &mut env,
            &req.method,
            (req.seed, keep),
            stop,
        )?;
        r.level = e.summary.name.clone();
        let frame = SideFrame::at_start(&e.env);
        let scored = self.nets.sap.as_ref().map(|net| StepScores {
            model: "sap".into(),
            cells: r.voxels.iter().map(|v| frame.cell(v[1], v[2])).collect(),
            scores: r
                .steps
                .iter()
                .zip(&r.voxels)
                .map(|(step, &hand)| {
                    hand_region_scores(net, &e.env, hand)[step.action]
                        .iter()
                        .sum()
                })
                .collect(),
        });
        let id = self.kept.keep(&req.level, r.voxels.clone());
        Ok(RolloutAnswer::new(r, id, scored))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_are_named_by_their_direction() {
        assert_eq!(region_name([0, 1, 0]), "+y");
        assert_eq!(region_name([-1, 0, 1]), "-x+z");
        assert_eq!(region_name([1, -1, -1]), "+x-y-z");
    }
}
