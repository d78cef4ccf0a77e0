//! The Mario-like world in the explorer: its levels (shipped and uploaded),
//! score maps of any frame, the object grid, and recorded MPC rollouts, all
//! through the models crate's own functions.

use super::error::{ApiError, LayoutProblem};
use super::store::{Store, Stored, upload_id};
use super::world::*;
use sap_datasets::levels;
use sap_envs::level;
use sap_envs::platformer::{ACTION_NAMES, OBS, Platformer, SCREEN_H, SCREEN_W, region_corners};
use sap_models::cnn::ScoreCnnParams;
use sap_models::frozen::FrozenScorer;
use sap_models::platformer::PlatformerExperiment;
use sap_models::platformer::experiment::Models;
use sap_models::platformer::rollout::rollout;
use sap_models::platformer::visual::{AROUND, Object, ObjectGrid as Grid, ScoreMaps};
use std::sync::{Arc, RwLock};

const WORLD: &str = "platformer";

/// One level the explorer can show: its world (built once) and picture.
struct Entry {
    summary: LevelSummary,
    env: Arc<Platformer>,
    png: std::sync::OnceLock<Vec<u8>>,
}

pub struct PlatformerView {
    exp: PlatformerExperiment,
    models: Models,
    levels: RwLock<Vec<Arc<Entry>>>,
    store: Option<Store>,
}

impl std::fmt::Debug for PlatformerView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlatformerView").finish_non_exhaustive()
    }
}

fn problems(p: Vec<level::Problem>) -> ApiError {
    ApiError::layout(
        p.into_iter()
            .map(|p| LayoutProblem {
                line: p.line,
                col: p.col,
                message: p.message,
            })
            .collect(),
    )
}

impl PlatformerView {
    /// The shipped levels and, from `store`, every earlier upload.
    pub fn new(models: Models, store: Option<Store>) -> Result<Self, String> {
        let exp = PlatformerExperiment::default();
        let view = Self {
            exp,
            models,
            levels: RwLock::new(vec![]),
            store,
        };
        for (name, _) in levels::SHIPPED {
            let level = levels::shipped(name).ok_or(format!("shipped level {name} parses"))?;
            view.add(name, view.exp.world(level)?, "shipped")?;
        }
        // A stored upload that no longer loads is skipped: it must not stop the server.
        for s in view.store.as_ref().map(Store::load).unwrap_or_default() {
            let env = level::parse(&s.text, &s.name, None)
                .map_err(|p| format!("{} problem(s)", p.len()))
                .and_then(|l| view.exp.world(l));
            match env {
                Ok(env) => {
                    view.add(&s.id, env, "upload")?;
                }
                Err(e) => tracing::warn!(id = s.id, e, "skipping a stored upload"),
            }
        }
        Ok(view)
    }

    fn add(&self, id: &str, env: Platformer, source: &str) -> Result<LevelSummary, String> {
        let level = &env.layout().level;
        let summary = LevelSummary {
            id: id.to_string(),
            world: WORLD.into(),
            name: level.name.clone(),
            source: source.into(),
            width: level.width,
            height: level.height,
        };
        let env = Arc::new(env);
        let mut levels = self.levels.write().map_err(|_| "level list poisoned")?;
        if !levels.iter().any(|e| e.summary.id == id) {
            levels.push(Arc::new(Entry {
                summary: summary.clone(),
                env,
                png: Default::default(),
            }));
        }
        Ok(summary)
    }

    fn entry(&self, id: &str) -> Result<Arc<Entry>, ApiError> {
        let levels = self
            .levels
            .read()
            .map_err(|_| ApiError::internal("level list poisoned"))?;
        levels
            .iter()
            .find(|e| e.summary.id == id)
            .cloned()
            .ok_or_else(|| ApiError::not_found(format!("no platformer level `{id}`")))
    }

    fn scorer(&self, model: &str) -> Result<&ScoreCnnParams, ApiError> {
        let net = match model {
            "sap" => &self.models.sap,
            "sap-nospatial" => &self.models.sap_nospatial,
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown score model `{other}` (sap, sap-nospatial)"
                )));
            }
        };
        net.as_ref()
            .map(|c| &c.params)
            .ok_or_else(|| ApiError::not_found(format!("no trained `{model}` network is loaded")))
    }

    /// The still scene at a camera, and the camera after clamping.
    fn frame(&self, req: &FrameRequest) -> Result<(Arc<Entry>, Vec<f32>, i32), ApiError> {
        let e = self.entry(&req.level)?;
        let (obs, camera) = e.env.level_scene(req.camera);
        Ok((e, obs.data, camera))
    }

    fn rect(env: &Platformer, camera: i32) -> [f32; 4] {
        let (x, y) = env.level_point(camera, -0.5, -0.5);
        [x, y, SCREEN_W as f32, SCREEN_H as f32]
    }
}

fn names() -> Vec<String> {
    ACTION_NAMES.iter().map(|s| s.to_string()).collect()
}

impl WorldView for PlatformerView {
    fn info(&self) -> WorldInfo {
        let m = &self.models;
        let mut methods = vec![];
        for (base, net) in [("sap", &m.sap), ("sap-nospatial", &m.sap_nospatial)] {
            if net.is_some() {
                if m.dynamics.is_some() {
                    methods.push(base.to_string());
                }
                methods.push(format!("{base}-perfect"));
            }
        }
        if m.dynamics.is_some() {
            methods.push("mbhp".into());
        }
        methods.push("mbhp-perfect".into());
        if m.bc.is_some() {
            methods.push("bc".into());
        }
        methods.push("explore".into());
        WorldInfo {
            name: WORLD.into(),
            action_names: names(),
            methods,
            models: [("sap", &m.sap), ("sap-nospatial", &m.sap_nospatial)]
                .into_iter()
                .filter(|(_, n)| n.is_some())
                .map(|(s, _)| s.to_string())
                .collect(),
            objects: Object::ALL.iter().map(|o| o.name().to_string()).collect(),
            frame_side: OBS,
        }
    }

    fn levels(&self) -> Vec<LevelSummary> {
        self.levels
            .read()
            .map(|l| l.iter().map(|e| e.summary.clone()).collect())
            .unwrap_or_default()
    }

    fn level(&self, id: &str) -> Result<LevelDetail, ApiError> {
        let e = self.entry(id)?;
        let layout = e.env.layout();
        let canonical = layout.level.to_canonical();
        let rows: Vec<String> = canonical.lines().map(String::from).collect();
        let view_top = layout.height_px() - SCREEN_H;
        Ok(LevelDetail {
            summary: e.summary.clone(),
            rows: rows[rows.len().saturating_sub(layout.level.height)..].to_vec(),
            png: format!("/api/levels/{id}/png?world={WORLD}"),
            pixel_width: layout.width_px(),
            pixel_height: layout.height_px(),
            max_camera: e.env.max_camera(),
            screen: [SCREEN_W, SCREEN_H, view_top],
        })
    }

    fn level_png(&self, id: &str) -> Result<Vec<u8>, ApiError> {
        let e = self.entry(id)?;
        if let Some(png) = e.png.get() {
            return Ok(png.clone());
        }
        let img = e.env.render_level(&e.env.start_state(0));
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|err| ApiError::internal(format!("PNG encoding: {err}")))?;
        Ok(e.png.get_or_init(|| png).clone())
    }

    fn upload(&self, name: &str, text: &str) -> Result<LevelSummary, ApiError> {
        let name = name.trim();
        let name = if name.is_empty() { "upload" } else { name };
        if name.len() > 80 || name.chars().any(char::is_control) {
            return Err(ApiError::invalid(
                "a level name is at most 80 printable characters",
            ));
        }
        let level = level::parse(text, name, None).map_err(problems)?;
        let id = upload_id(WORLD, text);
        if let Ok(e) = self.entry(&id) {
            return Ok(e.summary.clone());
        }
        // Playable as the planner needs it (the world builds), before it is kept.
        let env = self.exp.world(level).map_err(ApiError::invalid)?;
        if let Some(store) = &self.store {
            let stored = Stored {
                id: id.clone(),
                name: name.to_string(),
                text: text.to_string(),
            };
            store
                .save(&stored)
                .map_err(|err| ApiError::internal(format!("storing the upload: {err}")))?;
        }
        self.add(&id, env, "upload").map_err(ApiError::internal)
    }

    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError> {
        let params = self.scorer(&req.model)?;
        let (e, obs, camera) = self.frame(req)?;
        let maps = ScoreMaps::new(params, &obs).map_err(ApiError::internal)?;
        let (min, max) = maps
            .scores
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        Ok(ScoreMap {
            level: req.level.clone(),
            model: req.model.clone(),
            camera,
            width: maps.width,
            height: maps.height,
            action_names: names(),
            greedy: maps.greedy(),
            scores: maps.scores,
            min,
            max,
            rect: Self::rect(&e.env, camera),
        })
    }

    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError> {
        let params = self.scorer(&req.frame.model)?;
        if params.config.positions != AROUND.len() {
            return Err(ApiError::invalid(
                "this model scores the whole view, not sub-regions",
            ));
        }
        let range = -(OBS as i32)..2 * OBS as i32;
        if !range.contains(&req.x) || !range.contains(&req.y) {
            return Err(ApiError::invalid(format!(
                "the agent's position must be within {range:?} on both axes"
            )));
        }
        let (_, obs, _) = self.frame(&req.frame)?;
        let mut s = FrozenScorer::new(params);
        s.set_frame(&obs);
        let scores = s.region_scores(req.x, req.y, ACTION_NAMES.len());
        Ok(RegionScores {
            x: req.x,
            y: req.y,
            action_names: names(),
            totals: scores.iter().map(|r| r.iter().sum()).collect(),
            scores,
            corners: region_corners(req.x, req.y)
                .iter()
                .map(|&(x, y)| [x, y])
                .collect(),
            side: params.config.side,
        })
    }

    fn object_grid(&self, object: &str, model: &str) -> Result<ObjectGrid, ApiError> {
        let params = self.scorer(model)?;
        let o = Object::parse(object).ok_or_else(|| {
            ApiError::invalid(format!(
                "unknown object `{object}` (koopa, goomba, pipe, ground, pit-edge)"
            ))
        })?;
        let g = Grid::new(params, o).map_err(ApiError::internal)?;
        let lowest = (0..g.scores.len()).map(|a| g.lowest(a)).collect();
        Ok(ObjectGrid {
            object: o.name().into(),
            model: model.into(),
            action_names: g.action_names,
            scores: g.scores,
            offsets: AROUND.iter().map(|&(x, y)| [x, y]).collect(),
            lowest,
        })
    }

    fn rollout(
        &self,
        req: &RolloutRequest,
        limits: &Limits,
        stop: &dyn Fn() -> bool,
    ) -> Result<serde_json::Value, ApiError> {
        let e = self.entry(&req.level)?;
        let mut exp = self.exp.clone();
        let cap = |v: Option<usize>, default: usize, max: usize, what: &str| match v {
            Some(v) if v == 0 || v > max => Err(ApiError::invalid(format!(
                "{what} = {v} is outside 1..={max}"
            ))),
            Some(v) => Ok(v),
            None => Ok(default.min(max)),
        };
        exp.plan.horizon = cap(req.horizon, exp.plan.horizon, limits.max_horizon, "horizon")?;
        exp.plan.samples = cap(req.samples, exp.plan.samples, limits.max_samples, "samples")?;
        let keep = cap(req.candidates, 8, limits.max_candidates, "candidates")?;
        let steps = cap(
            req.max_steps.map(|s| s as usize),
            exp.env.max_steps as usize,
            limits.max_episode_steps as usize,
            "max_steps",
        )?;
        exp.env.max_steps = steps as u32;
        let mut env = exp
            .world(e.env.layout().level.clone())
            .map_err(ApiError::internal)?;
        let r = rollout(
            &exp,
            &self.models,
            &mut env,
            &req.method,
            (req.seed, keep),
            stop,
        )
        .map_err(|m| {
            if m.contains("stopped") {
                ApiError::new(axum::http::StatusCode::SERVICE_UNAVAILABLE, "timeout", m)
            } else {
                ApiError::invalid(m)
            }
        })?;
        serde_json::to_value(r).map_err(|err| ApiError::internal(err.to_string()))
    }
}
