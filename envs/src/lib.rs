//! Worlds for SAP and the one API every other crate uses to drive them.
//!
//! Only this crate advances a world. The trainer replays stored states through
//! [`ContingentView`], the planner's "perfect dynamics" wraps an [`Env`], and the
//! server and tests call the same trait, so world logic exists exactly once.
//!
//! The API is Gymnasium-shaped: [`Env::reset`] takes the seed and owns the
//! episode's randomness; [`Env::step`] separates *terminated* (a terminal state,
//! where SAP's sparse reward is paid) from *truncated* (a time limit). Beyond
//! Gymnasium, every world exposes a compact, serialisable [`Env::State`] that
//! can be restored and re-rendered exactly, which is what the trajectory store
//! keeps instead of images, and the agent's position, from which the
//! contingency-aware (agent-centred) view is cut.
//!
//! Worlds: [`gridworld`] (the hidden-reward grid), [`platformer`] (our Mario
//! engine: physics, rendering, a reachability search), [`nes`] (the real Super
//! Mario Bros on an in-process emulator) and [`reacher`] (the 3D blocked
//! reacher). Around them: [`level`] (layout parsers for every format we read),
//! [`geometry`], [`seed`] (every random stream derived from one seed) and
//! [`conformance`] (the checks every world passes). Bad input is an
//! [`Invalid`], misuse at run time an [`EnvError`].

pub mod conformance;
pub mod geometry;
pub mod gridworld;
pub mod level;
pub mod nes;
pub mod platformer;
pub mod reacher;
pub mod seed;

use image::RgbImage;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Debug;

/// A dense observation: row-major `data` with the given `shape`.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// What a world declares about itself, so that generic code can check and size
/// buffers without knowing the world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvSpec {
    /// Short name used on the command line and in reports (`gridworld`, ...).
    pub name: String,
    /// One name per discrete action; the action index is the position here.
    pub action_names: Vec<String>,
    /// Shape of every [`Observation`] this world returns.
    pub observation_shape: Vec<usize>,
}

impl EnvSpec {
    pub fn action_count(&self) -> usize {
        self.action_names.len()
    }
}

/// The agent's position in the world's own integer frame: grid cells for the
/// gridworld (`x` = column, `y` = row), pixels or voxels for the other worlds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
pub struct AgentPosition {
    pub x: i32,
    pub y: i32,
    pub z: i32,
}

/// Extra per-step facts (Gymnasium's `info` dict).
pub type Info = serde_json::Map<String, serde_json::Value>;

/// The cheap part of a step: what planners need, without an observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// The world's per-step reward. SAP never learns from it; evaluation sums it.
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
}

impl Outcome {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A full Gymnasium step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub observation: Observation,
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// Misuse of a world: reported, never a panic.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EnvError {
    #[error("step called before reset")]
    NotReset,
    #[error("the episode is over (terminated or truncated); call reset")]
    EpisodeOver,
    #[error("action {action} is out of range: this world has {count} actions")]
    InvalidAction { action: usize, count: usize },
    #[error("state does not belong to this world: {0}")]
    ForeignState(String),
}

/// A config value, layout or setting a world refuses, said so a user can fix
/// it. Kept apart from [`EnvError`] (misuse at run time) so callers can
/// answer "your input" rather than "our failure".
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Invalid(pub String);

/// One world, one level, one episode at a time.
pub trait Env {
    /// Everything that changes during an episode, compactly. Together with the
    /// level it determines observations, renders and the future exactly.
    type State: Clone + Debug + PartialEq + Serialize + DeserializeOwned + Send + Sync;

    fn spec(&self) -> &EnvSpec;

    /// Starts an episode; the seed fixes all of its randomness.
    fn reset(&mut self, seed: u64) -> (Observation, Info);

    /// Advances one step without building an observation.
    fn advance(&mut self, action: usize) -> Result<Outcome, EnvError>;

    /// The current episode's state, or `None` before the first reset.
    fn state(&self) -> Option<&Self::State>;

    /// Continues from `state` (for planning with the world itself, or replay).
    fn set_state(&mut self, state: &Self::State) -> Result<(), EnvError>;

    /// The observation an agent would see in `state`.
    fn observe(&self, state: &Self::State) -> Observation;

    /// Facts about `state` for `info`.
    fn info(&self, state: &Self::State) -> Info;

    fn agent_position(&self, state: &Self::State) -> AgentPosition;

    /// Whether `state` is terminal (true) or past the time limit (truncated).
    fn status(&self, state: &Self::State) -> (bool, bool);

    /// A colour picture of `state` for people (the web page, reports).
    fn render_state(&self, state: &Self::State) -> RgbImage;

    /// Gymnasium's `step`: [`Env::advance`] plus the observation and info.
    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        let outcome = self.advance(action)?;
        let state = self.state().ok_or(EnvError::NotReset)?;
        Ok(Step {
            observation: self.observe(state),
            reward: outcome.reward,
            terminated: outcome.terminated,
            truncated: outcome.truncated,
            info: self.info(state),
        })
    }

    /// Renders the current state; `None` before the first reset.
    fn render(&self) -> Option<RgbImage> {
        self.state().map(|s| self.render_state(s))
    }
}

/// The checks every world's [`Env::advance`] starts with: `action` is one of
/// the world's, it was reset, and its episode is not over. Returns the state.
pub fn ready_to_advance<E: Env>(env: &E, action: usize) -> Result<&E::State, EnvError> {
    let count = env.spec().action_count();
    if action >= count {
        return Err(EnvError::InvalidAction { action, count });
    }
    let state = env.state().ok_or(EnvError::NotReset)?;
    let (terminated, truncated) = env.status(state);
    if terminated || truncated {
        return Err(EnvError::EpisodeOver);
    }
    Ok(state)
}

/// Shape of a contingency-aware view: `regions` sub-regions of `region_dim`
/// numbers each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ViewShape {
    pub regions: usize,
    pub region_dim: usize,
}

impl ViewShape {
    pub fn len(&self) -> usize {
        self.regions * self.region_dim
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A world whose observation can be cut around the agent into sub-regions
/// `W_l(s)`, the input of SAP's scoring function.
pub trait ContingentView: Env {
    fn view_shape(&self) -> ViewShape;

    /// Writes the agent-centred view of `state` into `out`
    /// (`view_shape().len()` numbers, sub-region after sub-region).
    fn write_view(&self, state: &Self::State, out: &mut [f32]);

    fn view(&self, state: &Self::State) -> Vec<f32> {
        let mut out = vec![0.0; self.view_shape().len()];
        self.write_view(state, &mut out);
        out
    }
}

/// A Mario world (our engine or the NES game) as SAP's Mario experiment
/// reads it: where the agent is drawn and how far it moved, so the trainers
/// and the frozen-frame planner run unchanged on either backend.
pub trait MarioWorld: Env + Send + Sized {
    /// The agent's centre in the 84x84 observation (column, row).
    fn obs_position(&self, state: &Self::State) -> (i32, i32);

    /// The agent's motion from `a` to `b` in observation pixels, the camera
    /// ignored: how far it moves over a frozen frame.
    fn frame_shift(a: &Self::State, b: &Self::State) -> [f32; 2];

    /// Distance along the level in level pixels (the reward's unit).
    fn x_pos(state: &Self::State) -> i32;

    /// The action applied on the step into `state` (after sticky repeats).
    fn last_action(state: &Self::State) -> usize;

    /// Steps since the episode began.
    fn step_count(state: &Self::State) -> u32;

    /// Whether the agent reached the flag (an episode that ends otherwise
    /// before the time limit ended in a death).
    fn reached_flag(state: &Self::State) -> bool;

    /// The same level without sticky actions: the "perfect dynamics"
    /// planner imagines exactly its own actions.
    fn without_sticky(&self) -> Self;

    /// The same world for a planner that reads only positions and episode
    /// ends: a world whose steps draw their observations may skip them, and
    /// its states then carry stale observation frames.
    fn without_pictures(&self) -> Self;

    /// How many copies of the world a perfect-dynamics planner steps at
    /// once: more than one only where a step costs far more than starting a
    /// thread.
    const PLAN_THREADS: usize = 1;

    /// Where the explorer draws the agent of `state`: its centre in the
    /// level's picture (level pixels) and the camera's left edge.
    fn picture_position(state: &Self::State) -> ([f32; 2], i32);

    /// The level's name (a layout's, or the stage's such as `smb-1-1`).
    fn level_name(&self) -> String;

    /// The level pixel at the centre of observation pixel `(x, y)` seen with
    /// `state`'s camera: where an imagined path is drawn on the picture.
    fn picture_point(&self, state: &Self::State, x: f32, y: f32) -> [f32; 2];
}
