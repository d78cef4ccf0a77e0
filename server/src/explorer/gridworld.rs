//! The hidden-reward gridworld in the explorer: the training layout, the
//! unseen `test-K` layouts evaluation uses, and uploaded ones (a glyph per
//! cell); score maps per cell, the agent's nine sub-regions and recorded MPC
//! rollouts, through the models crate's own functions.

use super::catalog::{Built, Catalog, problems};
use super::error::ApiError;
use super::kept::Kept;
use super::store::Store;
use super::world::*;
use sap_envs::ContingentView as _;
use sap_envs::gridworld::GridState;
use sap_envs::gridworld::{
    ACTION_NAMES, Categories, GLYPHS, Gridworld, LayoutId, MOVES, RENDER_CELL, parse_layout,
};
use sap_models::gridworld::config::{GridworldExperiment, Method};
use sap_models::gridworld::models::Models;
use sap_models::gridworld::probe::{category_scores, spearman};
use sap_models::gridworld::rollout::{cell_region_scores, rollout, score_grid};
use sap_models::scorer::ScoringNet;
use std::sync::Arc;

const WORLD: &str = sap_models::World::Gridworld.name();

pub struct GridworldView {
    exp: GridworldExperiment,
    categories: Arc<Categories>,
    models: Models,
    levels: Catalog<Gridworld>,
    kept: Kept<GridState>,
}

impl std::fmt::Debug for GridworldView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GridworldView").finish_non_exhaustive()
    }
}

fn built(env: Gridworld, name: String) -> Built<Gridworld> {
    let n = env.config().size;
    Built {
        env,
        name,
        width: n,
        height: n,
    }
}

impl GridworldView {
    /// The training layout, the evaluation's unseen ones and, from `store`,
    /// every earlier upload; `models` must fit the default world.
    pub fn new(models: Models, store: Option<Store>) -> anyhow::Result<Self> {
        let exp = GridworldExperiment::default();
        let categories = Arc::new(Categories::new(&exp.env));
        let view = Self {
            levels: Catalog::new(WORLD, store),
            exp,
            categories,
            models,
            kept: Kept::default(),
        };
        let shipped = std::iter::once(LayoutId::Train)
            .chain((1..=view.exp.eval.test_layouts as u32).map(LayoutId::Test));
        for layout in shipped {
            let env = Gridworld::with_categories(&view.exp.env, layout, view.categories.clone())?;
            view.levels
                .add(&layout.name(), built(env, layout.name()), SHIPPED)?;
        }
        view.levels.reload(|s| view.build(&s.text, &s.name));
        Ok(view)
    }

    fn build(&self, text: &str, name: &str) -> Result<Built<Gridworld>, ApiError> {
        let layout = parse_layout(text, self.exp.env.categories).map_err(problems)?;
        let env = layout
            .world(&self.exp.env, self.categories.clone())
            .map_err(ApiError::invalid)?;
        Ok(built(env, name.to_string()))
    }

    fn scorer(&self, model: &str) -> Result<&ScoringNet, ApiError> {
        pick_model(
            model,
            self.models.sap.as_ref(),
            self.models.sap_nospatial.as_ref(),
        )
    }

    /// What the frame shows besides the agent: the level at its start, or
    /// at a kept rollout's step (the objects collected by then gone).
    fn base(&self, req: &FrameRequest, env: &Gridworld) -> Result<GridState, ApiError> {
        match &req.rollout {
            Some(at) => Ok(self.kept.get(at, &req.level)?.states[at.step].clone()),
            None => Ok(GridState::start(env.config().size, 0, 0)),
        }
    }

    /// The grid's cells inside the picture (the padding border around them).
    fn rect(env: &Gridworld) -> [f32; 4] {
        let c = RENDER_CELL as f32;
        let (r, n) = (env.config().view_radius as f32, env.config().size as f32);
        [r * c, r * c, n * c, n * c]
    }
}

fn names() -> Vec<String> {
    ACTION_NAMES.iter().map(|s| s.to_string()).collect()
}

impl WorldView for GridworldView {
    fn info(&self) -> WorldInfo {
        let loaded = |m: &Method| match m {
            Method::Sap => self.models.sap.is_some(),
            Method::SapNospatial => self.models.sap_nospatial.is_some(),
            _ => true,
        };
        let methods: Vec<String> = Method::ALL
            .iter()
            .filter(|m| loaded(m))
            .map(|m| m.name().to_string())
            .collect();
        WorldInfo {
            name: WORLD.into(),
            action_names: names(),
            models: [Method::Sap, Method::SapNospatial]
                .iter()
                .filter(|m| loaded(m))
                .map(|m| m.name().to_string())
                .collect(),
            methods,
            objects: vec![],
            frame_side: self.exp.env.size,
            arrows: MOVES
                .iter()
                .map(|&(dr, dc)| [dc as f32, dr as f32])
                .collect(),
            episode_steps: self.exp.env.episode_steps,
            uploads: true,
            layout_help: format!(
                "A square grid, a text row per grid row: one glyph per cell, a category `0`..`{}` or `.` (empty)",
                GLYPHS
                    .chars()
                    .nth(self.exp.env.categories.min(GLYPHS.len()) - 1)
                    .unwrap_or('0')
            ),
            views: vec![],
            slice: None,
        }
    }

    fn levels(&self) -> Vec<LevelSummary> {
        self.levels.summaries()
    }

    fn level(&self, id: &str) -> Result<LevelDetail, ApiError> {
        let e = self.levels.entry(id)?;
        let side = (e.env.config().padded_side() * RENDER_CELL) as i32;
        Ok(LevelDetail {
            summary: e.summary.clone(),
            rows: e.env.layout_text().lines().map(String::from).collect(),
            png: format!("/api/levels/{id}/png?world={WORLD}"),
            pixel_width: side,
            pixel_height: side,
            max_camera: 0,
            screen: [side, side, 0],
        })
    }

    fn level_png(&self, id: &str) -> Result<Vec<u8>, ApiError> {
        self.levels.png(id, |env| {
            env.render_cells(&GridState::start(env.config().size, 0, 0))
        })
    }

    fn upload(&self, name: &str, text: &str) -> Result<LevelSummary, ApiError> {
        self.levels
            .upload(name, text, |name| self.build(text, name))
    }

    fn delete(&self, id: &str) -> Result<(), ApiError> {
        self.levels.remove(id)
    }

    /// The agent at every cell, nothing collected yet (or what a rollout's
    /// step had collected); `camera` has no meaning here.
    fn truth(&self, level: &str, model: &str) -> Result<Truth, ApiError> {
        let net = self.scorer(model)?;
        let env = &self.levels.entry(level)?.env;
        let cats = env.categories();
        let learned = category_scores(net, env);
        let hidden = cats.hidden_rewards().to_vec();
        let (n, r) = (env.config().size, env.config().view_radius);
        let start = GridState::start(n, 0, 0);
        let cells = (0..n * n)
            .map(|i| {
                let c = env.category_at(&start, i / n + r, i % n + r);
                (c < cats.objects()).then_some(c)
            })
            .collect();
        Ok(Truth {
            level: level.into(),
            model: model.into(),
            spearman: spearman(&learned, &hidden),
            hidden,
            learned,
            cells,
            width: n,
            height: n,
        })
    }

    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError> {
        let net = self.scorer(&req.model)?;
        let e = self.levels.entry(&req.level)?;
        let base = self.base(req, &e.env)?;
        let n = e.env.config().size;
        Ok(score_map(
            &req.level,
            &req.model,
            (n, n),
            score_grid(net, &e.env, &base),
            0,
            Self::rect(&e.env),
            names(),
        ))
    }

    /// `x`, `y`: the agent's column and row.
    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError> {
        let net = self.scorer(&req.frame.model)?;
        if !net.layout.spatial {
            return Err(ApiError::invalid(
                "this model scores the whole view, not sub-regions",
            ));
        }
        let e = self.levels.entry(&req.frame.level)?;
        let n = e.env.config().size as i32;
        if !(0..n).contains(&req.x) || !(0..n).contains(&req.y) {
            return Err(ApiError::invalid(format!(
                "the agent's cell must be within 0..{n} on both axes"
            )));
        }
        let base = self.base(&req.frame, &e.env)?;
        let scores = cell_region_scores(net, &e.env, &base, (req.y as u16, req.x as u16));
        Ok(RegionScores {
            x: req.x,
            y: req.y,
            action_names: names(),
            totals: scores.iter().map(|r| r.iter().sum()).collect(),
            scores,
            corners: e
                .env
                .config()
                .window()
                .offsets()
                .into_iter()
                .map(|(dy, dx)| [req.x + dx, req.y + dy])
                .collect(),
            side: 1,
            names: vec![],
        })
    }

    fn object_grid(&self, _object: &str, _model: &str) -> Result<ObjectGrid, ApiError> {
        Err(ApiError::not_found(
            "the gridworld has no object grid: its objects are categories, scored in its score map",
        ))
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
        let (plan, keep, steps) = req.capped(limits, &exp.plan, exp.env.episode_steps)?;
        exp.plan = plan;
        let mut env = (*e.env).clone();
        env.set_episode_steps(steps).map_err(ApiError::invalid)?;
        let (mut r, states) = rollout(
            &exp,
            &self.models,
            &mut env,
            &req.method,
            (req.seed, keep),
            stop,
        )?;
        r.level = e.summary.name.clone();
        let cells = states
            .iter()
            .map(|s| [i32::from(s.col), i32::from(s.row)])
            .collect();
        let scored = self.models.sap.as_ref().map(|net| StepScores {
            model: "sap".into(),
            cells,
            scores: r
                .steps
                .iter()
                .zip(&states)
                .map(|(step, s)| net.step_scores(&e.env.view(s))[step.action])
                .collect(),
        });
        Ok(RolloutAnswer::new(
            r,
            self.kept.keep(&req.level, states),
            scored,
        ))
    }
}
