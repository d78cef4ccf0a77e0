//! The Mario-like world in the explorer: its levels (shipped and uploaded),
//! score maps of any frame, the object grid, and recorded MPC rollouts, all
//! through the models crate's own functions.

use super::catalog::{Built, Catalog, problems};
use super::error::ApiError;
use super::kept::Kept;
use super::store::Store;
use super::world::*;
use sap_datasets::levels;
use sap_envs::MarioWorld;
use sap_envs::level::{self, Level};
use sap_envs::platformer::{ACTION_NAMES, OBS, Platformer, SCREEN_H, SCREEN_W};
use sap_models::platformer::config::PlatformerExperiment;
use sap_models::platformer::models::{Models, Net};
use sap_models::platformer::net::ScoreCnnParams;
use sap_models::platformer::planner::FrozenScorer;
use sap_models::platformer::probe::greedy_deaths;
use sap_models::platformer::rollout::rollout;
use sap_models::platformer::visual::{AROUND, Object, ObjectGrid as Grid, ScoreMaps};
use sap_models::rollout::Rollout;
use std::sync::Arc;

const WORLD: &str = sap_models::World::Platformer.name();

pub struct PlatformerView {
    exp: PlatformerExperiment,
    models: Models,
    levels: Catalog<Platformer>,
    kept: Kept<MarioFrame>,
}

impl std::fmt::Debug for PlatformerView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlatformerView").finish_non_exhaustive()
    }
}

impl PlatformerView {
    /// The shipped levels and, from `store`, every earlier upload.
    pub fn new(models: Models, store: Option<Store>) -> anyhow::Result<Self> {
        let view = Self {
            exp: PlatformerExperiment::default(),
            models,
            levels: Catalog::new(WORLD, store),
            kept: Kept::default(),
        };
        // The paper's setting first (its training level is the page's default), then ours.
        let shipped = levels::VGLC_PROCESSED
            .iter()
            .map(|l| (l.name, VGLC_PROCESSED))
            .chain(levels::SHIPPED.iter().map(|(n, _)| (*n, SHIPPED)))
            .chain(
                levels::VGLC_MULTI_LAYER
                    .iter()
                    .map(|l| (l.name, VGLC_MULTI_LAYER)),
            );
        for (name, source) in shipped {
            let level = levels::shipped(name)
                .ok_or_else(|| anyhow::anyhow!("shipped level {name} parses"))?;
            view.levels.add(name, view.build(level)?, source)?;
        }
        view.levels.reload(|s| {
            let level = level::parse(&s.text, &s.name, None)
                .map_err(|p| ApiError::invalid(format!("{} problem(s)", p.len())))?;
            view.build(level)
        });
        Ok(view)
    }

    fn build(&self, level: Level) -> Result<Built<Platformer>, ApiError> {
        let (name, width, height) = (level.name.clone(), level.width, level.height);
        Ok(Built {
            env: self.exp.world(level)?,
            name,
            width,
            height,
        })
    }

    fn scorer(&self, model: &str) -> Result<&ScoreCnnParams, ApiError> {
        pick_model(
            model,
            self.models.score(Net::Sap),
            self.models.score(Net::SapNospatial),
        )
        .map(|c| &c.params)
    }

    /// The still scene at a camera (or a kept rollout's step as the agent
    /// saw it), the camera after clamping, and the frame's rectangle in level pixels.
    fn frame(&self, req: &FrameRequest) -> Result<(Vec<f32>, i32, [f32; 4]), ApiError> {
        let e = self.levels.entry(&req.level)?;
        let (obs, camera) = match &req.rollout {
            Some(at) => {
                let f = &self.kept.get(at, &req.level)?.states[at.step];
                (f.observation(), f.camera)
            }
            None => {
                let (obs, camera) = e.env.level_scene(req.camera);
                (obs.data, camera)
            }
        };
        let (x, y) = e.env.level_point(camera, -0.5, -0.5);
        Ok((obs, camera, [x, y, SCREEN_W as f32, SCREEN_H as f32]))
    }
}

fn names() -> Vec<String> {
    ACTION_NAMES.iter().map(|s| s.to_string()).collect()
}

/// What a Mario world (our engine or the real game) serves with `models`:
/// the methods whose networks are loaded, its score models, its actions.
pub fn mario_info(name: &str, m: &Models, episode_steps: u32) -> WorldInfo {
    let mut methods = vec![];
    let scorers = [Net::Sap, Net::SapNospatial];
    for net in scorers.into_iter().filter(|&n| m.has(n)) {
        if m.has(Net::Dynamics) {
            methods.push(net.to_string());
        }
        methods.push(format!("{net}-perfect"));
    }
    if m.has(Net::Dynamics) {
        methods.push("mbhp".into());
        if m.has(Net::Rudder) {
            methods.push(Net::Rudder.to_string());
        }
    }
    methods.push("mbhp-perfect".into());
    methods.push("oracle".into());
    // The methods that act with one network are named after it.
    for net in [Net::Bc, Net::BcPrivileged, Net::Darla, Net::PpoRnd] {
        if m.has(net) {
            methods.push(net.to_string());
        }
    }
    methods.push("explore".into());
    WorldInfo {
        name: name.into(),
        action_names: names(),
        methods,
        models: scorers
            .into_iter()
            .filter(|&n| m.has(n))
            .map(|n| n.to_string())
            .collect(),
        objects: vec![],
        frame_side: OBS,
        // NOOP, right, right+jump, right+run, right+run+jump.
        arrows: vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [0.7, -0.7],
            [1.5, 0.0],
            [1.05, -1.05],
        ],
        episode_steps: episode_steps as usize,
        layout_help: String::new(),
        uploads: true,
        slice: None,
        views: vec!["attribution".into()],
    }
}

/// The scorer a Mario rollout's steps are scored with: SAP's, when loaded.
pub fn step_scorer(models: &Models) -> Option<(&str, &ScoreCnnParams)> {
    models.score(Net::Sap).map(|c| (Net::Sap.name(), &c.params))
}

/// Frames per row of a rollout's observation sheet.
const SHEET_COLUMNS: usize = 32;

/// What a Mario world keeps of a rollout's state: its observation as gray
/// levels, a frame at a time (shared with the state before where it is the
/// same: the stack moves by a frame a step), and the camera.
#[derive(Debug)]
pub struct MarioFrame {
    frames: Vec<Arc<[u8]>>,
    pub camera: i32,
    /// The step's screen as the world drew it (PNG), where the world keeps one.
    screen: Option<Vec<u8>>,
}

impl MarioFrame {
    /// The observation itself: both Mario worlds' values are `g / 255`.
    pub fn observation(&self) -> Vec<f32> {
        self.frames
            .iter()
            .flat_map(|f| f.iter().map(|&g| f32::from(g) / 255.0))
            .collect()
    }

    fn newest(&self) -> &[u8] {
        self.frames.last().map_or(&[], |f| f)
    }
}

/// Every state's [`MarioFrame`].
fn mario_frames<E: MarioWorld>(
    env: &E,
    states: &[E::State],
    screen: Screen<'_, E>,
) -> Result<Vec<MarioFrame>, ApiError> {
    let mut out: Vec<MarioFrame> = Vec::with_capacity(states.len());
    for (i, s) in states.iter().enumerate() {
        let obs = env.observe(s).data;
        let frames = obs
            .chunks(OBS * OBS)
            .map(|f| {
                let gray: Vec<u8> = f.iter().map(|&v| (v * 255.0).round() as u8).collect();
                let before = out.last().into_iter().flat_map(|m| &m.frames);
                before
                    .into_iter()
                    .find(|b| ***b == *gray)
                    .cloned()
                    .unwrap_or_else(|| gray.into())
            })
            .collect();
        out.push(MarioFrame {
            frames,
            camera: E::picture_position(s).1,
            screen: screen
                .map(|draw| png(draw(i.checked_sub(1).map(|p| &states[p]), s)))
                .transpose()?,
        });
    }
    Ok(out)
}

/// A kept Mario rollout step's screen (PNG), where its world kept one.
pub fn kept_screen(
    kept: &Kept<MarioFrame>,
    at: &super::kept::StepRef,
    level: &str,
) -> Result<Vec<u8>, ApiError> {
    kept.get(at, level)?.states[at.step]
        .screen
        .clone()
        .ok_or_else(|| ApiError::not_found(format!("rollout `{}` kept no screens", at.id)))
}

/// How a world draws a state's screen for [`MarioFrame::screen`], if it keeps
/// one: from the state and the one before it (the real game re-runs that step).
pub type Screen<'a, E> = Option<
    &'a dyn Fn(
        Option<&<E as sap_envs::Env>::State>,
        &<E as sap_envs::Env>::State,
    ) -> image::RgbImage,
>;

/// A Mario rollout's answer: the rollout, its `id` (its states kept in
/// `kept`, so any step's frame can be scored), `observations` (the newest
/// frame of every state's observation, the 84x84 gray picture the networks
/// see, as one PNG sheet of `columns` frames a row) and, with a scorer,
/// `scored` ([`StepScores`]). `level` is the level's id.
pub fn mario_rollout_answer<E: MarioWorld>(
    level: &str,
    r: Rollout,
    env: &E,
    states: &[E::State],
    scorer: Option<(&str, &ScoreCnnParams)>,
    (kept, screen): (&Kept<MarioFrame>, Screen<'_, E>),
) -> Result<RolloutAnswer, ApiError> {
    let frames = mario_frames(env, states, screen)?;
    let rows = frames.len().div_ceil(SHEET_COLUMNS).max(1);
    let columns = frames.len().clamp(1, SHEET_COLUMNS);
    let mut sheet = image::GrayImage::new((columns * OBS) as u32, (rows * OBS) as u32);
    for (i, f) in frames.iter().enumerate() {
        let (x0, y0) = ((i % SHEET_COLUMNS) * OBS, (i / SHEET_COLUMNS) * OBS);
        for (k, &g) in f.newest().iter().enumerate() {
            sheet.put_pixel(
                (x0 + k % OBS) as u32,
                (y0 + k / OBS) as u32,
                image::Luma([g]),
            );
        }
    }
    let scored = scorer
        .filter(|(_, p)| p.config.positions == AROUND.len())
        .map(|(model, params)| {
            let mut s = FrozenScorer::new(params);
            let cells: Vec<[i32; 2]> = states
                .iter()
                .map(|st| {
                    let (x, y) = env.obs_position(st);
                    [x, y]
                })
                .collect();
            let scores = r
                .steps
                .iter()
                .zip(&frames)
                .zip(&cells)
                .map(|((step, f), &[x, y])| {
                    s.set_frame(&f.observation());
                    s.region_scores(x, y, ACTION_NAMES.len())[step.action]
                        .iter()
                        .sum()
                })
                .collect();
            StepScores {
                model: model.to_string(),
                cells,
                scores,
            }
        });
    let observations = Sheet {
        png: png_data_url(sheet)?,
        side: OBS,
        columns: SHEET_COLUMNS,
        count: frames.len(),
    };
    let screens = screen.is_some();
    Ok(RolloutAnswer {
        observations: Some(observations),
        // The page draws each step on its own screen (`GET /api/rollouts/{id}/screens/{step}`).
        screens: Some(screens),
        ..RolloutAnswer::new(r, kept.keep(level, frames), scored)
    })
}

/// The score map of a Mario observation `obs` (seen with the camera at
/// `camera`, covering `rect` of the level's picture).
pub fn frame_score_map(
    req: &FrameRequest,
    params: &ScoreCnnParams,
    obs: &[f32],
    camera: i32,
    rect: [f32; 4],
) -> Result<ScoreMap, ApiError> {
    let maps = ScoreMaps::new(params, obs).map_err(ApiError::internal)?;
    Ok(score_map(
        &req.level,
        &req.model,
        (maps.width, maps.height),
        maps.scores,
        camera,
        rect,
        names(),
    ))
}

/// The sub-region scores with an imagined agent at `(x, y)` of a Mario
/// observation `obs`.
pub fn placed_regions(
    params: &ScoreCnnParams,
    obs: &[f32],
    x: i32,
    y: i32,
) -> Result<RegionScores, ApiError> {
    if params.config.positions != AROUND.len() {
        return Err(ApiError::invalid(
            "this model scores the whole view, not sub-regions",
        ));
    }
    let range = -(OBS as i32)..2 * OBS as i32;
    if !range.contains(&x) || !range.contains(&y) {
        return Err(ApiError::invalid(format!(
            "the agent's position must be within {range:?} on both axes"
        )));
    }
    let mut s = FrozenScorer::new(params);
    s.set_frame(obs);
    let scores = s.region_scores(x, y, ACTION_NAMES.len());
    Ok(RegionScores {
        x,
        y,
        action_names: names(),
        totals: scores.iter().map(|r| r.iter().sum()).collect(),
        scores,
        corners: s
            .layout()
            .corners(x, y)
            .iter()
            .map(|&(x, y)| [x, y])
            .collect(),
        side: params.config.side,
        names: vec![],
    })
}

impl WorldView for PlatformerView {
    fn info(&self) -> WorldInfo {
        WorldInfo {
            objects: Object::ALL.iter().map(|o| o.name().to_string()).collect(),
            layout_help: "A level in the VGLC, Mario-AI-Framework or canonical legend, a text row per tile row".into(),
            views: vec!["attribution".into(), "deaths".into()],
            ..mario_info(WORLD, &self.models, self.exp.env.max_steps)
        }
    }

    fn levels(&self) -> Vec<LevelSummary> {
        self.levels.summaries()
    }

    fn level(&self, id: &str) -> Result<LevelDetail, ApiError> {
        let e = self.levels.entry(id)?;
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
        self.levels
            .png(id, |env| env.render_level(&env.start_state(0)))
    }

    fn upload(&self, name: &str, text: &str) -> Result<LevelSummary, ApiError> {
        self.levels.upload(name, text, |name| {
            let level = level::parse(text, name, None).map_err(problems)?;
            // Playable as the planner needs it (the world builds), before it is kept.
            self.build(level).map_err(ApiError::invalid)
        })
    }

    fn delete(&self, id: &str) -> Result<(), ApiError> {
        self.levels.remove(id)
    }

    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError> {
        let params = self.scorer(&req.model)?;
        let (obs, camera, rect) = self.frame(req)?;
        frame_score_map(req, params, &obs, camera, rect)
    }

    fn deaths(&self, req: &DeathsRequest) -> Result<Deaths, ApiError> {
        let f = &req.frame;
        if f.rollout.is_some() {
            return Err(ApiError::invalid(
                "death labels place the agent in the level's still scene, not a rollout's step",
            ));
        }
        let hold = req.hold.unwrap_or(self.exp.probe.hold);
        if !(1..=MAX_HOLD).contains(&hold) {
            return Err(ApiError::invalid(format!(
                "hold = {hold} is outside 1..={MAX_HOLD}"
            )));
        }
        let map = self.score_map(f)?;
        let env = &self.levels.entry(&f.level)?.env;
        let labels = greedy_deaths(env, map.camera, &map.greedy, map.width, hold)?;
        let mut counts = [0; 4];
        for &l in &labels {
            counts[usize::from(l).min(3)] += 1;
        }
        Ok(Deaths {
            level: map.level,
            model: map.model,
            camera: map.camera,
            width: map.width,
            height: map.height,
            hold,
            labels,
            counts,
        })
    }

    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError> {
        let params = self.scorer(&req.frame.model)?;
        let (obs, _, _) = self.frame(&req.frame)?;
        placed_regions(params, &obs, req.x, req.y)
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
    ) -> Result<RolloutAnswer, ApiError> {
        let e = self.levels.entry(&req.level)?;
        let mut exp = self.exp.clone();
        let (plan, keep, steps) = req.capped(limits, &exp.plan, exp.env.max_steps as usize)?;
        exp.plan = plan;
        exp.env.max_steps = steps as u32;
        let mut env = exp.world(e.env.layout().level.clone())?;
        let (r, states) = rollout(
            &exp,
            &self.models,
            &mut env,
            &req.method,
            (req.seed, keep, req.attribution),
            stop,
        )?;
        let scorer = step_scorer(&self.models);
        let draw = |_: Option<&_>, s: &<Platformer as sap_envs::Env>::State| {
            sap_envs::Env::render_state(&env, s)
        };
        mario_rollout_answer(
            &req.level,
            r,
            &env,
            &states,
            scorer,
            (&self.kept, Some(&draw)),
        )
    }

    fn step_screen(&self, at: &super::kept::StepRef, level: &str) -> Result<Vec<u8>, ApiError> {
        kept_screen(&self.kept, at, level)
    }
}
