//! The Mario-like world: a deterministic side-scroller that plays level
//! layouts written as text ([`crate::level`]), for SAP's main benchmark.
//!
//! **Actions** are the paper's five: `NOOP`, `right`, `right+A` (jump), `right+B`
//! (run), `right+A+B`. An agent step holds its buttons for `frames_per_step`
//! frames (4); with probability `sticky` (0.2) a step repeats the previous
//! step's action instead (the draws come from the reset seed, so episodes
//! repeat exactly). A jump needs A newly pressed, as in the original game: a
//! held A does not jump again on landing. After `max_steps` steps the episode
//! is *truncated*; dying or reaching the exit *terminates* it.
//!
//! **Observation**: as the Atari wrappers the paper used, each step's frame is
//! the pixel-wise max over its last two frames, drawn 84x84 in gray, and the
//! last four steps are stacked: shape `[4, 84, 84]`, oldest first, values in
//! `[0, 1]`. After a reset the stack repeats the first frame. The agent-centred
//! view ([`ContingentView`]) is the appendix's: eight 12x12 sub-regions around
//! the agent (3x3 blocks without the centre), each with the four stacked frames.
//!
//! **Reward**: each step pays the change of `x_pos`, so an episode's return is
//! its distance (`x_pos` at the end minus at the start), SAP's terminal reward.
//!
//! **Positions**, with gym-super-mario-bros' meaning: `x_pos` is the player's
//! sprite left edge in level pixels (World 1-1 starts at 40); `y_pos` grows
//! upwards and is 79 standing on the bottom row of the layout, the ground row
//! of the VGLC files (`y_pos = 79 + 16 * (height - 1) - feet`, feet in level pixels).
//!
//! **What each glyph does** (small Mario only: power-ups are not modelled):
//! - ground, solid blocks, pipes (both halves, up and down), cannons, springs:
//!   solid. Landing on a spring's top launches the player high (a stand-in for
//!   the original's timed spring).
//! - bricks: solid; bumped from below they stay (small Mario cannot break
//!   them); coin, multi-coin, power-up, 1-up, star and vine bricks become used
//!   blocks when bumped, coin ones paying one coin (no vine grows, no power-up
//!   appears). Question blocks likewise; hidden blocks are invisible and
//!   passable until bumped from below, then used. Bumping a block knocks out
//!   the walkers standing on it (koopas flip into shells).
//! - coins: collected on touch. Jump-through platforms `%`: solid from above
//!   only. Background `|` (Mario-AI): decoration. The flagpole: the exit.
//! - the exit: the `F` mark, else the flagpole's column, else the last column;
//!   reaching its middle ends the episode with status `flag`. Pits: falling
//!   below the level ends it with `dead`.
//! - goombas (also VGLC Processed's generic `E`) walk left, turn at walls and
//!   fall off ledges; a stomp defeats them; touching one otherwise kills.
//!   Green koopas (and the Multi-layer "turtle") walk likewise, red koopas turn
//!   at ledges; a stomp makes a still shell, which a touch kicks; a sliding
//!   shell defeats every enemy it meets and kills the player it hits (a short
//!   grace after a kick spares the kicker); a stomp stops it. Winged goombas,
//!   koopas and spikies hop; a stomp takes the wings off. Spikies cannot be
//!   stomped. Piranha plants rise out of their pipe and sink back on a cycle,
//!   stay in while the player stands next to the pipe, kill on touch and cannot
//!   be stomped; downward plants hang from ceiling pipes. Cannons fire a bullet
//!   towards the player every few seconds while on screen and the player is
//!   not next to them; bullets fly straight, can be stomped and kill on touch.
//!   Hammer bros (stand-in: no hammers) hop in place; Lakitu (stand-in: no
//!   spinies) flies after the player at its height; both kill on touch and can
//!   be stomped. Lifts (`>`/`v` Multi-layer, `=`/`I` canonical) are three-tile
//!   platforms moving back and forth three tiles horizontally or vertically,
//!   carrying the player.
//! - enemies appear when the screen comes within two tiles of them and are
//!   dropped four tiles behind its left edge; they do not collide with each
//!   other (shells aside).

mod engine;
mod physics;
pub mod reach;
mod render;

pub use engine::{Creatures, Entity, Kind, Layout, SCREEN_W, Status, TILE, World, is_solid};
pub use physics::{Body, Buttons, Physics, SUB};
pub use render::{SCREEN_H, Snapshot, Sprite};

use crate::Invalid;
use crate::geometry::Window2d;
use crate::level::Level;
use crate::{
    AgentPosition, ContingentView, Env, EnvError, EnvSpec, Info, Observation, Outcome, ViewShape,
};
use image::RgbImage;
use render::Sampler;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// The paper's five joypad actions, in order.
pub const ACTION_NAMES: [&str; 5] = ["NOOP", "right", "right+A", "right+B", "right+A+B"];
/// Side of the observation frames.
pub const OBS: usize = 84;
/// Frames stacked in an observation.
pub const STACK: usize = 4;
/// The appendix's sub-regions: 3x3 blocks of 12 pixels, without the centre.
pub const WINDOW: Window2d = Window2d {
    blocks: 3,
    block: 12,
    skip_centre: true,
};
/// `y_pos` standing on the bottom ground (gym-super-mario-bros on World 1-1).
pub const GROUND_Y_POS: i32 = 79;

/// The buttons of each action.
pub fn buttons(action: usize) -> Buttons {
    let right = action > 0;
    Buttons {
        right,
        left: false,
        a: action == 2 || action == 4,
        b: action == 3 || action == 4,
    }
}

/// Knobs of the world; defaults are the paper's wrappers where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlatformerConfig {
    /// Frames an agent step lasts (the Atari wrappers' frame skip: 4).
    pub frames_per_step: u32,
    /// Probability that a step repeats the previous action (paper: 0.2).
    pub sticky: f64,
    /// Time limit in agent steps (the paper's Mario trajectories run up to 2000).
    pub max_steps: u32,
    pub physics: Physics,
    pub creatures: Creatures,
}

impl Default for PlatformerConfig {
    fn default() -> Self {
        Self {
            frames_per_step: 4,
            sticky: 0.2,
            max_steps: 2000,
            physics: Physics::default(),
            creatures: Creatures::default(),
        }
    }
}

impl PlatformerConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        validate_wrappers(self.frames_per_step, self.sticky, self.max_steps)
    }
}

/// The agent-step wrappers' bounds, shared with the real game's backend.
pub fn validate_wrappers(frames_per_step: u32, sticky: f64, max_steps: u32) -> Result<(), Invalid> {
    if !(1..=64).contains(&frames_per_step) {
        return Err(Invalid("frames_per_step must be in 1..=64".into()));
    }
    if !(0.0..=1.0).contains(&sticky) {
        return Err(Invalid("sticky must be a probability in [0, 1]".into()));
    }
    if !(1..=1_000_000).contains(&max_steps) {
        return Err(Invalid("max_steps must be in 1..=1000000".into()));
    }
    Ok(())
}

/// An episode's state: the world, the step count, the sticky-action stream,
/// and the snapshots of the seven earlier frames the observation stack shows.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlatformerState {
    pub world: World,
    pub step: u32,
    /// Seed of the sticky-action draws.
    pub seed: u64,
    pub last_action: u8,
    /// Earlier frames, oldest first: the last two frames of each of the three
    /// previous steps and the second-to-last frame of this one.
    pub trail: Vec<Snapshot>,
}

/// Gray levels as observation values: `g / 255`, looked up.
static UNIT: [f32; 256] = {
    let mut t = [0.0; 256];
    let mut g = 0;
    while g < 256 {
        t[g] = g as f32 / 255.0;
        g += 1;
    }
    t
};

/// What one observation frame shows: two snapshots and the tile changes they see.
type FrameKey = (Snapshot, Snapshot, Vec<(u32, crate::level::Tile)>);

/// Rendered observation frames, remembered by what they show so that stepping
/// through an episode draws each frame once.
#[derive(Debug, Default)]
struct FrameCache {
    /// Each remembered frame, as observation values.
    entries: Vec<(FrameKey, Vec<f32>)>,
    next: usize,
}

const CACHE_SLOTS: usize = 8;

#[derive(Debug)]
pub struct Platformer {
    config: PlatformerConfig,
    layout: Arc<Layout>,
    spec: EnvSpec,
    state: Option<PlatformerState>,
    gray: [u8; 256],
    cache: Mutex<FrameCache>,
}

impl Platformer {
    pub fn new(level: Level, config: PlatformerConfig) -> Result<Self, Invalid> {
        config.validate()?;
        Ok(Self::with_layout(Arc::new(Layout::new(level)), config))
    }

    /// A world on a shared, prepared level (cheap: many envs can share one).
    pub fn with_layout(layout: Arc<Layout>, config: PlatformerConfig) -> Self {
        let gray = render::gray_table(layout.level.theme);
        Platformer {
            spec: EnvSpec {
                name: "platformer".into(),
                action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
                observation_shape: vec![STACK, OBS, OBS],
            },
            config,
            layout,
            state: None,
            gray,
            cache: Mutex::new(FrameCache::default()),
        }
    }

    pub fn layout(&self) -> &Arc<Layout> {
        &self.layout
    }

    pub fn config(&self) -> &PlatformerConfig {
        &self.config
    }

    /// The state at the start of the level.
    pub fn start_state(&self, seed: u64) -> PlatformerState {
        PlatformerState {
            world: self.layout.start_world(&self.config.creatures),
            step: 0,
            seed,
            last_action: 0,
            trail: Vec::new(),
        }
    }

    /// One frame with the given buttons, for `sap play` and physics checks
    /// (no sticky actions, no time limit).
    pub fn frame(&self, world: &mut World, b: Buttons) {
        self.layout
            .frame(world, &self.config.physics, &self.config.creatures, b);
    }

    pub fn x_pos(state: &PlatformerState) -> i32 {
        state.world.body.x / SUB
    }

    pub fn y_pos(&self, world: &World) -> i32 {
        let feet = world.body.y.div_euclid(SUB) + TILE;
        GROUND_Y_POS + TILE * (self.layout.level.height as i32 - 1) - feet
    }

    /// The agent's centre in the 84x84 observation's pixel coordinates (column, row).
    pub fn obs_position(&self, world: &World) -> (i32, i32) {
        let b = &world.body;
        self.obs_point(world, b.x / SUB + TILE / 2, b.y / SUB + TILE / 2)
    }

    /// A level pixel `(x, y)` in the 84x84 observation's pixel coordinates
    /// while the camera is where `world` has it.
    pub fn obs_point(&self, world: &World, x: i32, y: i32) -> (i32, i32) {
        let x = x - world.camera;
        let y = y - render::view_top(&self.layout);
        (
            x * OBS as i32 / SCREEN_W,
            (y * OBS as i32).div_euclid(SCREEN_H),
        )
    }

    /// The observation of `world` as a still scene without the player: its
    /// current frame four times. The explorer and the object grid place an
    /// imagined agent on it.
    pub fn scene_observation(&self, world: &World) -> Observation {
        let mut snap = self.snapshot(world);
        snap.player = (world.camera - 10 * SCREEN_W, 0);
        let mut frame = Vec::with_capacity(OBS * OBS);
        self.gray_frame(world, &snap, &snap, &mut frame);
        Observation {
            shape: vec![STACK, OBS, OBS],
            data: frame.repeat(STACK),
        }
    }

    /// The level as a still scene seen with the camera's left edge at level
    /// pixel `camera` (clamped to the level): everything drawn where it
    /// starts, no player, the frame four times. Returns the scene and the
    /// camera used. The explorer scores such frames of any level.
    pub fn level_scene(&self, camera: i32) -> (Observation, i32) {
        let camera = camera.clamp(0, self.max_camera());
        let mut world = self.start_state(0).world;
        world.camera = camera;
        let mut snap = self.snapshot_all(&world);
        snap.camera = camera;
        snap.player = (camera - 10 * SCREEN_W, 0);
        let mut frame = Vec::with_capacity(OBS * OBS);
        self.gray_frame(&world, &snap, &snap, &mut frame);
        let obs = Observation {
            shape: vec![STACK, OBS, OBS],
            data: frame.repeat(STACK),
        };
        (obs, camera)
    }

    /// The state of [`Layout::placed_world`] with the agent's centre at
    /// observation pixel `(x, y)` of the still scene at `camera` (the
    /// explorer's placed agent, made real): `None` inside something solid.
    pub fn placed_state(&self, camera: i32, x: i32, y: i32) -> Option<PlatformerState> {
        let (lx, ly) = self.level_point(camera, x as f32, y as f32);
        let corner = (lx.floor() as i32 - TILE / 2, ly.floor() as i32 - TILE / 2);
        let world = self
            .layout
            .placed_world(&self.config.creatures, camera, corner)?;
        Some(PlatformerState {
            world,
            ..self.start_state(0)
        })
    }

    /// The largest camera position: the screen's right edge at the level's end.
    pub fn max_camera(&self) -> i32 {
        (self.layout.width_px() - SCREEN_W).max(0)
    }

    /// The level pixel at the centre of observation pixel `(x, y)` with the
    /// camera at `camera` (the inverse of [`Platformer::obs_point`]).
    pub fn level_point(&self, camera: i32, x: f32, y: f32) -> (f32, f32) {
        let sx = SCREEN_W as f32 / OBS as f32;
        let sy = SCREEN_H as f32 / OBS as f32;
        (
            camera as f32 + (x + 0.5) * sx,
            render::view_top(&self.layout) as f32 + (y + 0.5) * sy,
        )
    }

    /// How far the agent moved from `a` to `b`, in the 84x84 observation's
    /// pixels `(dx, dy)`, in level coordinates (not the screen's: the camera's
    /// scrolling is left out). Planning moves an imagined agent across a
    /// frozen frame by such shifts, and the dynamics model learns to predict them.
    pub fn frame_shift(a: &World, b: &World) -> [f32; 2] {
        let d =
            |p: i32, q: i32, screen: i32| (q - p) as f32 / SUB as f32 * OBS as f32 / screen as f32;
        [
            d(a.body.x, b.body.x, SCREEN_W),
            d(a.body.y, b.body.y, SCREEN_H),
        ]
    }

    /// What is drawn for `world` now.
    pub fn snapshot(&self, world: &World) -> Snapshot {
        let mut s = Snapshot::default();
        self.snapshot_into(world, &mut s);
        s
    }

    fn snapshot_into(&self, world: &World, s: &mut Snapshot) {
        s.camera = world.camera;
        s.player = (world.body.x / SUB, world.body.y / SUB);
        s.facing_left = world.body.facing_left;
        s.changes = world.changes.len() as u32;
        s.sprites.clear();
        let (left, right) = (world.camera - 3 * TILE, world.camera + SCREEN_W);
        s.sprites.extend(
            world
                .entities
                .iter()
                .filter(|e| {
                    let x = e.x / SUB;
                    x + e.kind.width() >= left && x < right
                })
                .map(|e| Sprite {
                    kind: e.kind,
                    x: e.x / SUB,
                    y: e.y / SUB,
                    winged: e.winged,
                }),
        );
    }

    /// The `i`-th of the eight frames an observation of `state` combines
    /// (0 oldest; 7 is the current world).
    fn frame_snapshot<'a>(
        &self,
        state: &'a PlatformerState,
        now: &'a Snapshot,
        i: usize,
    ) -> &'a Snapshot {
        // The seven newest (a longer trail is foreign; it still draws).
        let trail = &state.trail[state.trail.len().saturating_sub(7)..];
        let missing = 7 - trail.len();
        if i == 7 {
            now
        } else if i < missing {
            trail.first().unwrap_or(now)
        } else {
            &trail[i - missing]
        }
    }

    /// One gray 84x84 frame, the max of two snapshots, appended to `out` in `[0, 1]`.
    fn gray_frame(&self, world: &World, a: &Snapshot, b: &Snapshot, out: &mut Vec<f32>) {
        let n = (a.changes.max(b.changes) as usize).min(world.changes.len());
        let changes = &world.changes[..n];
        if let Ok(cache) = self.cache.lock()
            && let Some((_, f)) = cache
                .entries
                .iter()
                .find(|(k, _)| k.0 == *a && k.1 == *b && k.2 == changes)
        {
            out.extend_from_slice(f);
            return;
        }
        let mut ia = vec![0u8; OBS * OBS];
        let mut ib = vec![0u8; OBS * OBS];
        if a.camera == b.camera && a.changes == b.changes {
            // The same background under both: draw it once.
            let s = Sampler::screen(&self.layout, a.camera, OBS, OBS);
            let seen = &changes[..(a.changes as usize).min(changes.len())];
            render::draw_tiles(&self.layout, seen, &s, &mut ia);
            ib.copy_from_slice(&ia);
            render::draw_sprites(a, &s, &mut ia);
            render::draw_sprites(b, &s, &mut ib);
        } else {
            for (snap, buf) in [(a, &mut ia), (b, &mut ib)] {
                let s = Sampler::screen(&self.layout, snap.camera, OBS, OBS);
                render::draw(&self.layout, changes, snap, &s, buf);
            }
        }
        let start = out.len();
        out.extend(ia.iter().zip(&ib).map(|(&x, &y)| {
            UNIT[usize::from(self.gray[usize::from(x)].max(self.gray[usize::from(y)]))]
        }));
        if let Ok(mut cache) = self.cache.lock() {
            let slot = cache.next;
            cache.next = (slot + 1) % CACHE_SLOTS;
            let entry = (
                (a.clone(), b.clone(), changes.to_vec()),
                out[start..].to_vec(),
            );
            if cache.entries.len() < CACHE_SLOTS {
                cache.entries.push(entry);
            } else {
                cache.entries[slot] = entry;
            }
        }
    }

    /// The colour picture of the whole level in `state`, with every thing
    /// still to come drawn where it will appear (for the explorer).
    pub fn render_level(&self, state: &PlatformerState) -> RgbImage {
        let (w, h) = (self.layout.width_px(), self.layout.height_px());
        let s = Sampler::new(0, 0, w, h, w as usize, h as usize);
        self.draw_rgb(&state.world, &self.snapshot_all(&state.world), &s)
    }

    fn snapshot_all(&self, world: &World) -> Snapshot {
        let mut s = self.snapshot(world);
        s.sprites = self
            .layout
            .all_things(world, &self.config.creatures)
            .iter()
            .map(|e| Sprite {
                kind: e.kind,
                x: e.x / SUB,
                y: e.y / SUB,
                winged: e.winged,
            })
            .collect();
        s
    }

    fn draw_rgb(&self, world: &World, snap: &Snapshot, s: &Sampler) -> RgbImage {
        let (w, h) = (s.xs.len(), s.ys.len());
        let mut idx = vec![0u8; w * h];
        render::draw(&self.layout, &world.changes, snap, s, &mut idx);
        render::to_rgb(&idx, w, h, self.layout.level.theme)
    }

    fn sticky_repeat(&self, state: &PlatformerState) -> bool {
        crate::seed::sticky(state.seed, state.step, self.config.sticky)
    }

    /// Advances `state` by one agent step.
    pub fn advance_state(&self, state: &mut PlatformerState, action: usize) -> Outcome {
        let action = if self.sticky_repeat(state) {
            usize::from(state.last_action)
        } else {
            action
        };
        let x0 = state.world.body.x / SUB;
        // Keep the trail at seven snapshots, reusing their buffers.
        if state.trail.len() == 7 {
            state.trail.rotate_left(2);
            self.snapshot_into(&state.world, &mut state.trail[5]);
        } else {
            let now = self.snapshot(&state.world);
            state.trail.push(now);
            state.trail.push(Snapshot::default());
            if state.trail.len() > 7 {
                state.trail.remove(0);
            }
        }
        let b = buttons(action);
        let frames = self.config.frames_per_step;
        for f in 0..frames {
            self.frame(&mut state.world, b);
            if f + 2 == frames {
                let n = state.trail.len();
                self.snapshot_into(&state.world, &mut state.trail[n - 1]);
            }
        }
        if frames < 2 || state.world.status != engine::Status::Alive {
            let n = state.trail.len();
            self.snapshot_into(&state.world, &mut state.trail[n - 1]);
        }
        state.step += 1;
        state.last_action = action as u8;
        let (terminated, truncated) = self.status(state);
        Outcome {
            reward: (state.world.body.x / SUB - x0) as f32,
            terminated,
            truncated,
        }
    }
}

impl Env for Platformer {
    type State = PlatformerState;

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> (Observation, Info) {
        let state = self.start_state(seed);
        let out = (self.observe(&state), self.info(&state));
        self.state = Some(state);
        out
    }

    fn advance(&mut self, action: usize) -> Result<Outcome, EnvError> {
        crate::ready_to_advance(self, action)?;
        let mut state = self.state.take().ok_or(EnvError::NotReset)?;
        let out = self.advance_state(&mut state, action);
        self.state = Some(state);
        Ok(out)
    }

    fn state(&self) -> Option<&PlatformerState> {
        self.state.as_ref()
    }

    fn set_state(&mut self, state: &PlatformerState) -> Result<(), EnvError> {
        let w = &state.world;
        let cells = self.layout.tiles.len() as u32;
        if w.next_spawn as usize > self.layout.spawns.len()
            || w.changes.iter().any(|(i, _)| *i >= cells)
            || state.trail.len() > 7
            || state
                .trail
                .iter()
                .any(|s| s.changes as usize > w.changes.len())
            || w.riding.is_some_and(|i| i as usize >= w.entities.len())
        {
            return Err(EnvError::ForeignState(
                "it refers to things this level does not have".into(),
            ));
        }
        self.state = Some(state.clone());
        Ok(())
    }

    fn observe(&self, state: &PlatformerState) -> Observation {
        let now = self.snapshot(&state.world);
        let mut data = Vec::with_capacity(STACK * OBS * OBS);
        for k in 0..STACK {
            let a = self.frame_snapshot(state, &now, 2 * k);
            let b = self.frame_snapshot(state, &now, 2 * k + 1);
            self.gray_frame(&state.world, a, b, &mut data);
        }
        Observation {
            shape: vec![STACK, OBS, OBS],
            data,
        }
    }

    fn info(&self, state: &PlatformerState) -> Info {
        let w = &state.world;
        let mut info = Info::new();
        info.insert("x_pos".into(), (w.body.x / SUB).into());
        info.insert("y_pos".into(), self.y_pos(w).into());
        info.insert("status".into(), w.status.name().into());
        info.insert("flag_get".into(), (w.status == Status::Flag).into());
        info.insert("coins".into(), w.coins.into());
        info.insert("step".into(), state.step.into());
        info.insert(
            "distance".into(),
            (w.body.x / SUB - self.layout.start.0).into(),
        );
        info
    }

    fn agent_position(&self, state: &PlatformerState) -> AgentPosition {
        let b = &state.world.body;
        AgentPosition {
            x: b.x / SUB + TILE / 2,
            y: b.y / SUB + TILE / 2,
            z: 0,
        }
    }

    fn status(&self, state: &PlatformerState) -> (bool, bool) {
        let terminated = state.world.status != Status::Alive;
        (
            terminated,
            !terminated && state.step >= self.config.max_steps,
        )
    }

    fn render_state(&self, state: &PlatformerState) -> RgbImage {
        let s = Sampler::screen(
            &self.layout,
            state.world.camera,
            SCREEN_W as usize,
            SCREEN_H as usize,
        );
        self.draw_rgb(&state.world, &self.snapshot(&state.world), &s)
    }
}

impl crate::MarioWorld for Platformer {
    fn obs_position(&self, state: &PlatformerState) -> (i32, i32) {
        Platformer::obs_position(self, &state.world)
    }

    fn frame_shift(a: &PlatformerState, b: &PlatformerState) -> [f32; 2] {
        Platformer::frame_shift(&a.world, &b.world)
    }

    fn x_pos(state: &PlatformerState) -> i32 {
        Platformer::x_pos(state)
    }

    fn last_action(state: &PlatformerState) -> usize {
        usize::from(state.last_action)
    }

    fn step_count(state: &PlatformerState) -> u32 {
        state.step
    }

    fn reached_flag(state: &PlatformerState) -> bool {
        state.world.status == Status::Flag
    }

    fn without_sticky(&self) -> Self {
        let config = PlatformerConfig {
            sticky: 0.0,
            ..self.config.clone()
        };
        Platformer::with_layout(self.layout.clone(), config)
    }

    /// Steps never draw here (observations are rendered when asked for).
    fn without_pictures(&self) -> Self {
        Platformer::with_layout(self.layout.clone(), self.config.clone())
    }

    fn picture_position(state: &PlatformerState) -> ([f32; 2], i32) {
        let b = &state.world.body;
        let centre = [(b.x / SUB + TILE / 2) as f32, (b.y / SUB + TILE / 2) as f32];
        (centre, state.world.camera)
    }

    fn level_name(&self) -> String {
        self.layout.level.name.clone()
    }

    fn picture_point(&self, state: &PlatformerState, x: f32, y: f32) -> [f32; 2] {
        let (lx, ly) = self.level_point(state.world.camera, x, y);
        [lx, ly]
    }
}

impl ContingentView for Platformer {
    fn view_shape(&self) -> ViewShape {
        ViewShape {
            regions: WINDOW.regions(),
            region_dim: REGION_DIM,
        }
    }

    fn write_view(&self, state: &PlatformerState, out: &mut [f32]) {
        let obs = self.observe(state);
        let (cx, cy) = self.obs_position(&state.world);
        cut_view(&obs.data, cx, cy, out);
    }
}

/// Numbers in one sub-region of the view: the four stacked frames of a 12x12 square.
pub const REGION_DIM: usize = STACK * 12 * 12;

/// Where the eight 12x12 sub-regions sit around the agent. The paper's text
/// and the authors' code disagree, so both are kept.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RegionLayout {
    /// The paper's text (appendix): a 36x36 window of 3x3 blocks without the
    /// centre block, so a 12x12 square around the agent is never seen.
    #[default]
    Window,
    /// The authors' code (`prior_learning/mario/preprocess.py`): a 30x30
    /// canvas whose blocks start every 9 pixels, so neighbours overlap by 3
    /// and every block reaches 3 pixels into the centre square.
    Canvas,
}

impl RegionLayout {
    /// Top-left pixels of the eight sub-regions around an agent centred at
    /// `(cx, cy)`, in the view's order (row by row, without the centre).
    pub fn corners(self, cx: i32, cy: i32) -> [(i32, i32); 8] {
        // WINDOW's sub-regions in its order, as block offsets (dy, dx).
        const OFFSETS: [(i32, i32); 8] = [
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ];
        let (step, half) = match self {
            RegionLayout::Window => (WINDOW.block as i32, (WINDOW.side() / 2) as i32),
            RegionLayout::Canvas => (CANVAS_STEP, CANVAS_SIDE / 2),
        };
        OFFSETS.map(|(dy, dx)| (cx - half + (dx + 1) * step, cy - half + (dy + 1) * step))
    }
}

/// The authors' canvas: side, and the distance between block corners.
const CANVAS_SIDE: i32 = 30;
const CANVAS_STEP: i32 = 9;

/// Which frames of the four-frame observation a network reads. The authors'
/// networks read the newest frame only (`obs[..., -1]` in both their scorer
/// and dynamics preprocessing); the paper's text stacks four.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Frames {
    #[default]
    Stack,
    /// Every channel carries the newest frame: a network over four copies of
    /// one frame computes the same functions as one over that frame alone
    /// (its first layer's weights summed over channels), and the crop and
    /// network code stays one.
    Newest,
}

impl Frames {
    /// Applies this choice to an observation (`[STACK, OBS, OBS]`) in place.
    pub fn apply(self, obs: &mut [f32]) {
        if self == Frames::Newest && obs.len() == STACK * OBS * OBS {
            let plane = OBS * OBS;
            let (older, newest) = obs.split_at_mut((STACK - 1) * plane);
            for frame in older.chunks_mut(plane) {
                frame.copy_from_slice(newest);
            }
        }
    }
}

/// Cuts the agent-centred view centred at pixel `(cx, cy)` out of an
/// observation (`[4, 84, 84]`): sub-region after sub-region, each `[4, 12, 12]`
/// (channels first, as the scoring CNN reads it). Pixels outside the frame read 0.
pub fn cut_view(obs: &[f32], cx: i32, cy: i32, out: &mut [f32]) {
    cut_regions(obs, RegionLayout::Window, cx, cy, out)
}

/// [`cut_view`] with the sub-regions placed by `layout`.
pub fn cut_regions(obs: &[f32], layout: RegionLayout, cx: i32, cy: i32, out: &mut [f32]) {
    for (r, (x0, y0)) in layout.corners(cx, cy).into_iter().enumerate() {
        crop(
            obs,
            x0,
            y0,
            WINDOW.block,
            &mut out[r * REGION_DIM..(r + 1) * REGION_DIM],
        );
    }
}

/// The `side x side` square with top-left pixel `(x0, y0)` of every frame of an
/// observation, channels first; outside the frame reads 0. Planning re-cuts the
/// frozen current observation at predicted positions with it.
pub fn crop(obs: &[f32], x0: i32, y0: i32, side: usize, out: &mut [f32]) {
    let plane = OBS * OBS;
    for c in 0..STACK {
        let frame = &obs[c * plane..(c + 1) * plane];
        let dst = &mut out[c * side * side..(c + 1) * side * side];
        for (dy, row) in dst.chunks_mut(side).enumerate() {
            let y = y0 + dy as i32;
            if !(0..OBS as i32).contains(&y) {
                row.fill(0.0);
                continue;
            }
            let line = &frame[y as usize * OBS..(y as usize + 1) * OBS];
            for (dx, v) in row.iter_mut().enumerate() {
                let x = x0 + dx as i32;
                *v = if (0..OBS as i32).contains(&x) {
                    line[x as usize]
                } else {
                    0.0
                };
            }
        }
    }
}

#[cfg(test)]
mod tests;
