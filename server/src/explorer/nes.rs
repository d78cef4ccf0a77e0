//! The real game in the explorer: its 32 stages, score maps of a stage's
//! first screen, and MPC rollouts. The game has no whole-level picture, so a
//! rollout answers with one stitched from its own screens (`picture`), which
//! the page draws the overview on, and keeps each step's screen for its frame.

use super::error::ApiError;
use super::kept::Kept;
use super::platformer::{
    MarioFrame, frame_score_map, kept_screen, mario_info, mario_rollout_answer, placed_regions,
    step_scorer,
};
use super::world::*;
use sap_envs::Env;
use sap_envs::nes::{NesConfig, NesMario, Rom, SCREEN_H, SCREEN_W, Stage, panorama};
use sap_models::platformer::NES_ENV;
use sap_models::platformer::collect::nes_world;
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::models::{Models, Net};
use sap_models::platformer::net::ScoreCnnParams;
use sap_models::platformer::rollout::rollout;
use std::sync::OnceLock;

/// A stage's screen, 16 x 15 tiles of 16 pixels.
const TILE: usize = 16;

struct StageEntry {
    summary: LevelSummary,
    stage: Stage,
    /// Booted on first use (a third of a second each, so not all 32 at start).
    env: OnceLock<sap_models::error::Result<NesMario>>,
    png: OnceLock<Vec<u8>>,
}

pub struct NesView {
    exp: PlatformerExperiment,
    models: Models,
    rom: Rom,
    stages: Vec<StageEntry>,
    kept: Kept<MarioFrame>,
}

impl std::fmt::Debug for NesView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NesView").finish_non_exhaustive()
    }
}

impl NesView {
    /// Every stage of the game on `rom`, planned with `models` (a
    /// `sap train --env nes` output; none loaded serves the methods that need none).
    pub fn new(models: Models, rom: Rom) -> anyhow::Result<Self> {
        let mut stages = vec![];
        for world in 1..=8 {
            for stage in 1..=4 {
                let stage = Stage::parse(&format!("smb-{world}-{stage}"))?;
                stages.push(StageEntry {
                    summary: LevelSummary {
                        id: stage.name(),
                        world: NES_ENV.into(),
                        name: stage.name(),
                        source: "game".into(),
                        width: SCREEN_W / TILE,
                        height: SCREEN_H / TILE,
                    },
                    stage,
                    env: OnceLock::new(),
                    png: OnceLock::new(),
                });
            }
        }
        Ok(Self {
            exp: PlatformerExperiment::default(),
            models,
            rom,
            stages,
            kept: Kept::default(),
        })
    }

    fn entry(&self, id: &str) -> Result<&StageEntry, ApiError> {
        self.stages
            .iter()
            .find(|e| e.summary.id == id)
            .ok_or_else(|| ApiError::not_found(format!("no nes stage `{id}` (smb-1-1 … smb-8-4)")))
    }

    fn env(&self, id: &str) -> Result<&NesMario, ApiError> {
        let e = self.entry(id)?;
        e.env
            .get_or_init(|| nes_world(&self.exp, &self.rom, e.stage))
            .as_ref()
            .map_err(|err| ApiError::internal(format!("booting {id}: {err}")))
    }

    fn scorer(&self, model: &str) -> Result<&ScoreCnnParams, ApiError> {
        pick_model(
            model,
            self.models.score(Net::Sap),
            self.models.score(Net::SapNospatial),
        )
        .map(|c| &c.params)
    }

    /// The stage's first observation, what every episode starts from (Mario
    /// included: the game draws him, and the planner's frozen frame has him
    /// too), or a kept rollout's step; and the frame's rectangle in the
    /// level's picture (a rollout's picture is its screens stitched).
    fn frame(&self, req: &FrameRequest) -> Result<(Vec<f32>, i32, [f32; 4]), ApiError> {
        let (obs, camera) = match &req.rollout {
            Some(at) => {
                self.entry(&req.level)?;
                let f = &self.kept.get(at, &req.level)?.states[at.step];
                (f.observation(), f.camera)
            }
            None => {
                let env = self.env(&req.level)?;
                (env.observe(&env.start_state(0)).data, 0)
            }
        };
        let rect = [camera as f32, 0.0, SCREEN_W as f32, SCREEN_H as f32];
        Ok((obs, camera, rect))
    }
}

impl WorldView for NesView {
    fn info(&self) -> WorldInfo {
        WorldInfo {
            uploads: false,
            ..mario_info(NES_ENV, &self.models, self.exp.env.max_steps)
        }
    }

    fn levels(&self) -> Vec<LevelSummary> {
        self.stages.iter().map(|e| e.summary.clone()).collect()
    }

    fn level(&self, id: &str) -> Result<LevelDetail, ApiError> {
        let e = self.entry(id)?;
        Ok(LevelDetail {
            summary: e.summary.clone(),
            rows: vec![],
            png: format!("/api/levels/{id}/png?world={NES_ENV}"),
            pixel_width: SCREEN_W as i32,
            pixel_height: SCREEN_H as i32,
            max_camera: 0,
            screen: [SCREEN_W as i32, SCREEN_H as i32, 0],
        })
    }

    fn level_png(&self, id: &str) -> Result<Vec<u8>, ApiError> {
        let e = self.entry(id)?;
        if let Some(p) = e.png.get() {
            return Ok(p.clone());
        }
        let env = self.env(id)?;
        let p = png(env.render_state(&env.start_state(0)))?;
        Ok(e.png.get_or_init(|| p).clone())
    }

    fn upload(&self, _name: &str, _text: &str) -> Result<LevelSummary, ApiError> {
        Err(ApiError::invalid(
            "the real game's stages are fixed; uploads are for the platformer",
        ))
    }

    fn delete(&self, id: &str) -> Result<(), ApiError> {
        self.entry(id)?;
        Err(ApiError::fixed_level(id))
    }

    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError> {
        let params = self.scorer(&req.model)?;
        let (obs, camera, rect) = self.frame(req)?;
        frame_score_map(req, params, &obs, camera, rect)
    }

    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError> {
        let params = self.scorer(&req.frame.model)?;
        placed_regions(params, &self.frame(&req.frame)?.0, req.x, req.y)
    }

    fn object_grid(&self, _object: &str, _model: &str) -> Result<ObjectGrid, ApiError> {
        Err(ApiError::not_found(
            "the object grid draws our engine's sprites; the real game has none to place",
        ))
    }

    fn rollout(
        &self,
        req: &RolloutRequest,
        limits: &Limits,
        stop: &dyn Fn() -> bool,
    ) -> Result<RolloutAnswer, ApiError> {
        let base = self.env(&req.level)?;
        let mut exp = self.exp.clone();
        let (plan, keep, steps) = req.capped(limits, &exp.plan, exp.env.max_steps as usize)?;
        exp.plan = plan;
        let config = NesConfig {
            max_steps: steps as u32,
            ..base.config().clone()
        };
        let mut env = base
            .with_config(config)
            .map_err(|e| ApiError::internal(e.to_string()))?;
        let (r, states) = rollout(
            &exp,
            &self.models,
            &mut env,
            &req.method,
            (req.seed, keep, req.attribution),
            stop,
        )?;
        let picture = panorama(&env, &states).map_err(|e| ApiError::internal(e.to_string()))?;
        let (width, height) = picture.dimensions();
        let scorer = step_scorer(&self.models);
        // Each step on the console's own screen at its end, every creature
        // where it was; the first (a reset, no step to re-run) one blank frame on.
        let draw = |before: Option<&_>, s: &<NesMario as Env>::State| {
            before
                .and_then(|b| env.render_step(b, s))
                .unwrap_or_else(|| env.render_state(s))
        };
        let mut answer = mario_rollout_answer(
            &req.level,
            r,
            &env,
            &states,
            scorer,
            (&self.kept, Some(&draw)),
        )?;
        answer.picture = Some(Picture {
            png: png_data_url(picture)?,
            width,
            height,
        });
        Ok(answer)
    }

    fn step_screen(&self, at: &super::kept::StepRef, level: &str) -> Result<Vec<u8>, ApiError> {
        kept_screen(&self.kept, at, level)
    }
}
