//! What the explorer needs of a world: one trait, so each world plugs into
//! the same routes (platformer, gridworld, reacher), and the request
//! and response types of the JSON API.

use super::error::ApiError;
pub use super::kept::StepRef;
use sap_models::plan::PlannerConfig;
use sap_models::platformer::planner::greedy_actions;
use sap_models::rollout::Rollout;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// A score map's `greedy` where the agent cannot be.
pub const NO_ACTION: u8 = 255;

/// The server-side caps on what one request may ask for.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Limits {
    /// Largest request body, bytes.
    pub max_body_bytes: usize,
    /// Longest a request may run, seconds.
    pub timeout_secs: u64,
    /// Score maps, pictures and uploads running at once (one per core by
    /// default); more wait up to `queue_ms`, then are refused with 503.
    pub workers: usize,
    /// Rollouts running at once, apart from `workers` so that score maps stay
    /// fast while rollouts are shed.
    pub rollout_workers: usize,
    /// How long a score, picture or upload request waits for a free worker
    /// before it is refused, milliseconds.
    pub queue_ms: u64,
    /// How long a rollout waits, milliseconds: long enough to outlast a score
    /// map or a stage's first boot (a page asking for two rollouts at once
    /// right after one), short enough that rollouts, seconds each, never pile up.
    pub rollout_queue_ms: u64,
    pub max_episode_steps: u32,
    pub max_horizon: usize,
    pub max_samples: usize,
    pub max_candidates: usize,
    /// Open connections at once; one more is answered 503 and closed.
    pub max_connections: usize,
    /// How long a client may take to send a request's head (and how long an
    /// idle connection stays open), seconds.
    pub header_timeout_secs: u64,
    /// How long a client may take to send a request's whole body (however
    /// it trickles), seconds.
    pub body_timeout_secs: u64,
    /// How long a write to a client may make no progress (a client that does
    /// not read its answers) before the connection is closed, seconds.
    pub write_timeout_secs: u64,
    /// How long shutdown waits for requests in flight (told to stop), seconds.
    pub drain_secs: u64,
    /// What each world's uploads may hold on disk.
    pub uploads: super::store::Quota,
}

impl Default for Limits {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self {
            max_body_bytes: 256 * 1024,
            timeout_secs: 120,
            workers: cores,
            rollout_workers: cores,
            queue_ms: 5_000,
            rollout_queue_ms: 1_000,
            max_episode_steps: 2000,
            max_horizon: 16,
            max_samples: 512,
            max_candidates: 16,
            max_connections: 256,
            header_timeout_secs: 10,
            body_timeout_secs: 10,
            write_timeout_secs: 30,
            drain_secs: 10,
            uploads: Default::default(),
        }
    }
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct WorldInfo {
    pub name: String,
    pub action_names: Vec<String>,
    /// Methods a rollout can run here (only those whose networks are loaded).
    pub methods: Vec<String>,
    /// Score networks the heatmaps can use.
    pub models: Vec<String>,
    /// Objects of the object grid.
    pub objects: Vec<String>,
    /// Side of a score map, in observation pixels (gridworld: cells).
    pub frame_side: usize,
    /// Per action, the direction it moves the agent (x right, y down; zero
    /// for staying), for drawing greedy-action arrows.
    pub arrows: Vec<[f32; 2]>,
    /// The episode length of a rollout unless asked otherwise.
    pub episode_steps: usize,
    /// Whether this world takes uploaded layouts (the real game's stages are fixed).
    pub uploads: bool,
    /// What an upload's text looks like.
    pub layout_help: String,
    /// For a world whose map is a cut through 3D (the reacher's side view):
    /// the slice's lowest and highest position and its default, voxels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slice: Option<[i32; 3]>,
    /// The views beyond every world's that this one serves: `attribution`
    /// (a rollout's drop-one-region choices), `deaths` (the death probe's
    /// labels on the greedy map).
    pub views: Vec<String>,
}

/// A level's `source`: one of ours, shipped.
pub const SHIPPED: &str = "shipped";
/// The paper's layouts: VGLC Processed (every enemy a goomba).
pub const VGLC_PROCESSED: &str = "vglc-processed";
/// VGLC Multi-layer, which keeps the enemies' kinds.
pub const VGLC_MULTI_LAYER: &str = "vglc-multi-layer";
/// A person's layout, kept by the server.
pub const UPLOAD: &str = "upload";

#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct LevelSummary {
    pub id: String,
    pub world: String,
    pub name: String,
    /// `shipped` (ours), `vglc-processed`, `vglc-multi-layer`, `upload` or
    /// `game` (the real game's stages).
    pub source: String,
    /// In tiles.
    pub width: usize,
    pub height: usize,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LevelDetail {
    #[serde(flatten)]
    pub summary: LevelSummary,
    /// The layout in the canonical legend, top row first.
    pub rows: Vec<String>,
    /// Where the level's picture is (`GET`, `image/png`).
    pub png: String,
    /// The picture's size, level pixels.
    pub pixel_width: i32,
    pub pixel_height: i32,
    /// The camera's range (its left edge, level pixels) for score frames.
    pub max_camera: i32,
    /// The screen a frame shows, level pixels: its width, height and top.
    pub screen: [i32; 3],
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UploadRequest {
    #[serde(default = "default_world")]
    #[schema(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    /// A name for people; the id is made by the server.
    #[serde(default)]
    pub name: String,
    /// The layout, in any legend the level parser reads.
    pub text: String,
}

pub fn default_world() -> String {
    sap_models::World::Platformer.name().into()
}

pub fn default_model() -> String {
    "sap".into()
}

/// Which frame to score: a level seen with the camera at `camera`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FrameRequest {
    #[serde(default = "default_world")]
    #[schema(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    pub level: String,
    /// The camera's left edge, level pixels (clamped to the level; the gridworld has none).
    #[serde(default)]
    pub camera: i32,
    /// `sap` or `sap-nospatial`.
    #[serde(default = "default_model")]
    #[schema(pattern = "^(sap|sap-nospatial)$")]
    pub model: String,
    /// The reacher only: the x (voxels across the table) its side view
    /// cuts at; the hand's start (or, at a rollout's step, the hand's) when absent.
    #[serde(default)]
    pub slice: Option<i32>,
    /// Scores that step of a kept rollout instead: the frame as the agent
    /// saw it then (enemies and camera where they were; in the gridworld the
    /// objects collected by then are gone); `camera` is the step's own.
    #[serde(default)]
    pub rollout: Option<StepRef>,
    /// `floats` (the default: `scores` as JSON numbers) or `q16`: `scores`
    /// left empty and `packed` carrying them in a quarter of the bytes.
    #[serde(default)]
    pub encoding: Encoding,
}

/// How a score map's scores are sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    #[default]
    Floats,
    Q16,
}

/// Scores quantised to 16 bits: score `i` is `offset + scale * code[i]`,
/// where `code` is `data` decoded from base64 as little-endian `u16`s;
/// [`NO_SCORE`] where the agent cannot be. The error is at most `scale / 2`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Packed {
    pub data: String,
    pub offset: f32,
    pub scale: f32,
}

/// A packed score's code where the agent cannot be.
pub const NO_SCORE: u16 = u16::MAX;

impl Packed {
    /// `scores` (NaN where the agent cannot be) quantised over `[min, max]`.
    pub fn new(scores: &[f32], min: f32, max: f32) -> Self {
        use base64::Engine as _;
        let top = f32::from(NO_SCORE - 1);
        let scale = if max > min { (max - min) / top } else { 0.0 };
        let mut bytes = Vec::with_capacity(scores.len() * 2);
        for &v in scores {
            let code = if v.is_nan() {
                NO_SCORE
            } else if scale > 0.0 {
                ((v - min) / scale).round().clamp(0.0, top) as u16
            } else {
                0
            };
            bytes.extend(code.to_le_bytes());
        }
        Self {
            data: base64::engine::general_purpose::STANDARD.encode(bytes),
            offset: min,
            scale,
        }
    }
}

/// One-step scores with the agent centred at every pixel of a frame.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ScoreMap {
    pub level: String,
    pub model: String,
    /// The camera used (after clamping).
    pub camera: i32,
    pub width: usize,
    pub height: usize,
    pub action_names: Vec<String>,
    /// `[y][x][action]`, row-major; empty for the greedy map; `null` where
    /// the agent cannot be (the reacher's table and blocks).
    pub scores: Vec<f32>,
    /// `[y][x]`: the action with the highest score (ties to the lower);
    /// [`NO_ACTION`] where the agent cannot be.
    pub greedy: Vec<u8>,
    pub min: f32,
    pub max: f32,
    /// The frame's rectangle in level pixels: left, top, width, height.
    pub rect: [f32; 4],
    /// With `encoding: q16`, the scores (and `scores` is empty).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub packed: Option<Packed>,
}

impl ScoreMap {
    /// Sends the scores as `encoding` says.
    pub fn encoded(mut self, encoding: Encoding) -> Self {
        if encoding == Encoding::Q16 {
            self.packed = Some(Packed::new(&self.scores, self.min, self.max));
            self.scores = vec![];
        }
        self
    }
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RegionsRequest {
    #[serde(flatten)]
    pub frame: FrameRequest,
    /// The agent's centre in the frame, observation pixels (gridworld: its column and row).
    pub x: i32,
    pub y: i32,
}

/// The eight sub-region scores around a placed agent, per action.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RegionScores {
    pub x: i32,
    pub y: i32,
    pub action_names: Vec<String>,
    /// `scores[action][region]`, regions row by row around the agent without the centre.
    pub scores: Vec<Vec<f32>>,
    /// Per action, the sum over regions: the step score.
    pub totals: Vec<f32>,
    /// The regions' top-left corners, observation pixels; each is `side` pixels square.
    pub corners: Vec<[i32; 2]>,
    pub side: usize,
    /// Where each region lies from the agent, for worlds whose regions a
    /// picture cannot tell apart (the reacher's: `+x-z` is ahead on x, below).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub names: Vec<String>,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ObjectGridQuery {
    #[serde(default = "default_world")]
    #[param(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    /// `koopa`, `goomba`, `pipe`, `ground` or `pit-edge` (the platformer's).
    #[param(pattern = "^(koopa|goomba|pipe|ground|pit-edge)$")]
    pub object: String,
    #[serde(default = "default_model")]
    #[param(pattern = "^(sap|sap-nospatial)$")]
    pub model: String,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ObjectGrid {
    pub object: String,
    pub model: String,
    pub action_names: Vec<String>,
    /// `scores[action][k]` with the agent at offset `offsets[k]` (in sub-regions) from the object.
    pub scores: Vec<Vec<f32>>,
    pub offsets: Vec<[i32; 2]>,
    /// Per action, the index of the lowest-scoring position.
    pub lowest: Vec<usize>,
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RolloutRequest {
    #[serde(default = "default_world")]
    #[schema(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    pub level: String,
    /// `sap`, `mbhp`, `sap-nospatial` (each with `-perfect`), `bc`, `explore`.
    #[serde(default = "default_model")]
    pub method: String,
    #[serde(default)]
    pub seed: u64,
    /// Episode length cap (at most the server's `max_episode_steps`; the
    /// bounds written here are the default limits').
    #[schema(minimum = 1, maximum = 2000)]
    pub max_steps: Option<u32>,
    #[schema(minimum = 1, maximum = 16)]
    pub horizon: Option<usize>,
    #[schema(minimum = 1, maximum = 512)]
    pub samples: Option<usize>,
    /// Candidates kept per decision, the chosen plan first.
    #[schema(minimum = 1, maximum = 16)]
    pub candidates: Option<usize>,
    /// The Mario worlds' sub-region planners: each decision also made once
    /// per sub-region with that region's score left out (each decision's
    /// `attribution`); about nine times the planning.
    #[serde(default)]
    pub attribution: bool,
}

impl RolloutRequest {
    /// Refuses `attribution` in a world whose planner has no sub-region scores to leave out.
    pub fn without_attribution(&self, world: &str) -> Result<(), ApiError> {
        if self.attribution {
            return Err(ApiError::invalid(format!(
                "attribution leaves out one Mario sub-region at a time; the {world} has none to leave out"
            )));
        }
        Ok(())
    }

    /// The request's planner and episode length within the server's caps,
    /// each defaulting to the world's (`plan`, `steps`): the planner, the
    /// candidates kept per decision and the episode's step limit.
    pub fn capped(
        &self,
        limits: &Limits,
        plan: &PlannerConfig,
        steps: usize,
    ) -> Result<(PlannerConfig, usize, usize), ApiError> {
        let cap = |v: Option<usize>, default: usize, max: usize, what: &str| match v {
            Some(v) if v == 0 || v > max => Err(ApiError::invalid(format!(
                "{what} = {v} is outside 1..={max}"
            ))),
            Some(v) => Ok(v),
            None => Ok(default.min(max)),
        };
        let plan = PlannerConfig {
            horizon: cap(self.horizon, plan.horizon, limits.max_horizon, "horizon")?,
            samples: cap(self.samples, plan.samples, limits.max_samples, "samples")?,
            ..plan.clone()
        };
        let keep = cap(self.candidates, 8, limits.max_candidates, "candidates")?;
        let steps = cap(
            self.max_steps.map(|s| s as usize),
            steps,
            limits.max_episode_steps as usize,
            "max_steps",
        )?;
        Ok((plan, keep, steps))
    }
}

/// The score model a request names: SAP's or the no-spatial ablation's;
/// an unknown name is a 422 and a network not loaded a 404, each naming the
/// models this world has loaded.
pub fn pick_model<'a, T>(
    model: &str,
    sap: Option<&'a T>,
    nospatial: Option<&'a T>,
) -> Result<&'a T, ApiError> {
    let nets = [("sap", sap), ("sap-nospatial", nospatial)];
    let loaded: Vec<&str> = nets
        .iter()
        .filter(|(_, n)| n.is_some())
        .map(|(name, _)| *name)
        .collect();
    let here = match loaded.as_slice() {
        [] => "none is loaded here".to_string(),
        names => format!("loaded here: {}", names.join(", ")),
    };
    match nets.iter().find(|(name, _)| *name == model) {
        None => Err(ApiError::invalid(format!(
            "unknown score model `{model}` ({here})"
        ))),
        Some((_, net)) => net.ok_or_else(|| {
            ApiError::not_found(format!("no trained `{model}` network is loaded ({here})"))
        }),
    }
}

/// A picture as PNG bytes.
pub fn png(image: impl Into<image::DynamicImage>) -> Result<Vec<u8>, ApiError> {
    let mut png = Vec::new();
    image
        .into()
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|err| ApiError::internal(format!("PNG encoding: {err}")))?;
    Ok(png)
}

/// A picture inside a JSON answer: a `data:` URL of its PNG.
pub fn png_data_url(image: impl Into<image::DynamicImage>) -> Result<String, ApiError> {
    use base64::Engine as _;
    let data = base64::engine::general_purpose::STANDARD.encode(png(image)?);
    Ok(format!("data:image/png;base64,{data}"))
}

/// Per state the agent's cell in its frame's score map and, per step, the
/// summed score `model` gave the action taken there: what SAP's planner adds up.
/// Per state the agent's `cells` in its frame's score map, and per step the
/// summed `scores` of the action taken, by `model`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct StepScores {
    pub model: String,
    pub cells: Vec<[i32; 2]>,
    pub scores: Vec<f32>,
}

/// A rollout as the API answers it: the world's own record (for the
/// platformer: per step the agent's position, camera, action and the
/// decision's candidates) and what links its steps to their frames.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RolloutAnswer {
    #[serde(flatten)]
    pub rollout: Rollout,
    /// Under which the server keeps the rollout's states for score requests
    /// (`rollout: {id, step}`; the newest rollouts' only, then 404).
    pub id: String,
    /// With SAP's scorer loaded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scored: Option<StepScores>,
    /// The Mario worlds: each step's agent-centred view, on one sheet.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observations: Option<Sheet>,
    /// The Mario worlds: whether each step has its own screen
    /// (`GET /api/rollouts/{id}/screens/{step}`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub screens: Option<bool>,
    /// The real game: the level as the rollout's screens showed it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picture: Option<Picture>,
}

impl RolloutAnswer {
    pub fn new(rollout: Rollout, id: String, scored: Option<StepScores>) -> Self {
        Self {
            rollout,
            id,
            scored,
            observations: None,
            screens: None,
            picture: None,
        }
    }
}

/// Square frames of `side` pixels, `columns` to a row, `count` in all.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Sheet {
    /// A PNG data URL.
    pub png: String,
    pub side: usize,
    pub columns: usize,
    pub count: usize,
}

/// A picture of a level: `png` a data URL, `width` and `height` in level pixels.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Picture {
    pub png: String,
    pub width: u32,
    pub height: u32,
}

/// A score map's answer from its scores (`[y][x][action]`): the greedy
/// action per position and the scores' range.
pub fn score_map(
    level: &str,
    model: &str,
    (width, height): (usize, usize),
    scores: Vec<f32>,
    camera: i32,
    rect: [f32; 4],
    action_names: Vec<String>,
) -> ScoreMap {
    let (min, max) = scores
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    ScoreMap {
        level: level.into(),
        model: model.into(),
        camera,
        width,
        height,
        greedy: greedy_actions(&scores, action_names.len()),
        action_names,
        scores,
        min,
        max,
        rect,
        packed: None,
    }
}

/// The answer of `POST /api/rollouts`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RolloutBody {
    pub rollout: RolloutAnswer,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct WorldQuery {
    #[serde(default = "default_world")]
    #[param(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
}

/// A greedy map with the death probe's labels (`POST /api/scores/deaths`).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DeathsRequest {
    #[serde(flatten)]
    pub frame: FrameRequest,
    /// Agent steps the map's action is held from each pixel (`[probe] hold` when absent).
    #[schema(minimum = 1, maximum = 32)]
    pub hold: Option<usize>,
}

/// Most steps a death label holds an action: 32 steps from each of 7,056
/// pixels (and all actions where one dies) stays under a second here.
pub const MAX_HOLD: usize = 32;

/// Where the greedy map's action dies: its labels, one per map pixel.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Deaths {
    pub level: String,
    pub model: String,
    pub camera: i32,
    pub width: usize,
    pub height: usize,
    pub hold: usize,
    /// `[y][x]`: 0 the map's action lives, 1 it dies where another action
    /// would live (the map is wrong there), 2 every action dies, 255 no label
    /// (the agent cannot be there).
    pub labels: Vec<u8>,
    /// How many pixels have each label: `[lives, dies, all die, unlabelled]`.
    pub counts: [usize; 4],
}

/// A scorer's learned rewards beside the world's hidden ones.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Truth {
    pub level: String,
    pub model: String,
    /// Per object category: its hidden reward, and the scorer's learned
    /// score of stepping onto it (minus stepping onto an empty cell, every
    /// other sub-region empty, averaged over the moves).
    pub hidden: Vec<f32>,
    pub learned: Vec<f32>,
    /// Spearman's rank correlation of the two.
    pub spearman: f64,
    /// The level's cells, row by row: each one's category (`null` where empty).
    pub cells: Vec<Option<usize>>,
    pub width: usize,
    pub height: usize,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TruthQuery {
    #[serde(default = "default_world")]
    #[param(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    pub level: String,
    #[serde(default = "default_model")]
    #[param(pattern = "^(sap|sap-nospatial)$")]
    pub model: String,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ScreenQuery {
    #[serde(default = "default_world")]
    #[param(pattern = "^(platformer|gridworld|reacher|nes)$")]
    pub world: String,
    /// The rollout's level.
    pub level: String,
}

/// A reacher level as boxes of voxels, for a 3D view (`web/viser/`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct VoxelScene {
    pub level: String,
    /// Voxels per axis; coordinates are x across the table, y towards the goal, z up.
    pub side: usize,
    /// A voxel's edge, metres.
    pub voxel_m: f32,
    /// Every voxel with z below this is the table.
    pub table_top: i32,
    /// The goal plane's y.
    pub goal_y: i32,
    /// The hand's start before its jitter.
    pub start: [i32; 3],
    /// The obstacles: `[lo, hi)` corners, voxels.
    pub blocks: Vec<[[i32; 3]; 2]>,
}

/// One world in the explorer. Every method validates its input and bounds
/// its own work by `Limits`; errors are [`ApiError`]s.
pub trait WorldView: Send + Sync {
    fn info(&self) -> WorldInfo;
    fn levels(&self) -> Vec<LevelSummary>;
    fn level(&self, id: &str) -> Result<LevelDetail, ApiError>;
    fn level_png(&self, id: &str) -> Result<Vec<u8>, ApiError>;
    /// Parses, stores and adds a layout; the same text again is the same level.
    fn upload(&self, name: &str, text: &str) -> Result<LevelSummary, ApiError>;
    /// Deletes an upload (shipped levels stay).
    fn delete(&self, id: &str) -> Result<(), ApiError>;
    fn score_map(&self, req: &FrameRequest) -> Result<ScoreMap, ApiError>;
    fn regions(&self, req: &RegionsRequest) -> Result<RegionScores, ApiError>;
    fn object_grid(&self, object: &str, model: &str) -> Result<ObjectGrid, ApiError>;
    /// The level in voxels; only 3D worlds have them.
    fn voxels(&self, _id: &str) -> Result<VoxelScene, ApiError> {
        Err(ApiError::not_found(format!(
            "the {} is not a voxel world (only the reacher is)",
            self.info().name
        )))
    }
    fn rollout(
        &self,
        req: &RolloutRequest,
        limits: &Limits,
        stop: &dyn Fn() -> bool,
    ) -> Result<RolloutAnswer, ApiError>;
    /// The hidden rewards beside a scorer's learned ones, where a world
    /// has a truth to show (the gridworld).
    fn truth(&self, _level: &str, _model: &str) -> Result<Truth, ApiError> {
        Err(ApiError::not_found(format!(
            "the {} has no hidden rewards to show (the gridworld has)",
            self.info().name
        )))
    }
    /// The death probe's labels on the greedy map of a still scene: only a
    /// world that can put its agent anywhere has them (our engine).
    fn deaths(&self, _req: &DeathsRequest) -> Result<Deaths, ApiError> {
        Err(ApiError::not_found(format!(
            "the {} cannot place its agent at a pixel, so its greedy map has no death labels \
             (the platformer's engine can)",
            self.info().name
        )))
    }
    /// A kept rollout step's screen as the world drew it (PNG): everything
    /// where it was then. Only the Mario worlds keep one: their level
    /// pictures show things where they start (the real game's, where they
    /// first came into view).
    fn step_screen(&self, _at: &super::kept::StepRef, _level: &str) -> Result<Vec<u8>, ApiError> {
        Err(ApiError::not_found(format!(
            "the {} keeps no screens of its rollouts",
            self.info().name
        )))
    }
}
