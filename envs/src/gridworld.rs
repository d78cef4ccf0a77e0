//! The hidden-reward gridworld of the paper's appendix.
//!
//! An `N x N` grid (default 8) is surrounded by a padding border as wide as the
//! view radius, so the agent-centred view never leaves the plane. Every cell
//! holds one object category; each category has a fixed feature vector drawn
//! from `U[0, 1]^F` and a hidden reward drawn from `U[reward_low, reward_high]`.
//! Every cell adds its own noise `N(0, noise_std)` to its category's feature,
//! drawn once per layout. Two special categories have reward 0: *padding* (the
//! border) and *empty* (what a cell shows once its object is collected).
//!
//! Four moves (up, down, left, right); a move off the grid is ignored. **The
//! terminal reward** of a trajectory is the sum of the hidden rewards of the
//! objects it collects: entering a cell collects its object and pays its hidden
//! reward once; the cell then shows the empty category, so re-entering pays 0.
//! This keeps the world Markov in what the agent sees. Episodes end by the
//! time limit (`truncated`) after `episode_steps` steps; no state is terminal.
//!
//! The categories (features and rewards) are fixed by `world_seed` and shared
//! by all layouts; a layout (which category sits where, and the cell noise) is
//! fixed by its name: `train`, or `test-K` for the unseen layouts.

use crate::Invalid;
use crate::geometry::Window2d;
use crate::level::{MAX_PROBLEMS, Problem};
use crate::seed::{self, Rng};
use crate::{
    AgentPosition, ContingentView, Env, EnvError, EnvSpec, Info, Observation, Outcome, ViewShape,
};
use image::{Rgb, RgbImage};
use rand::Rng as _;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Moves as `(d_row, d_col)`, in action order.
pub const MOVES: [(i32, i32); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
pub const ACTION_NAMES: [&str; 4] = ["up", "down", "left", "right"];

/// Knobs of the world; defaults are the appendix's where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridworldConfig {
    /// Side `N` of the playable grid (appendix: 8).
    pub size: usize,
    /// Number of object categories (appendix: 16).
    pub categories: usize,
    /// Length of each category's feature vector (appendix: 16).
    pub feature_dim: usize,
    /// Std of the per-cell feature noise (appendix: 0.05).
    pub noise_std: f32,
    /// Hidden rewards are drawn from `U[reward_low, reward_high]` (not given in the paper).
    pub reward_low: f32,
    pub reward_high: f32,
    /// Radius of the agent-centred view; the view is `(2r+1)^2` one-cell sub-regions.
    pub view_radius: usize,
    /// Time limit of an episode, in steps (not given in the paper).
    pub episode_steps: usize,
    /// Seed of the categories' features and hidden rewards, shared by all layouts.
    pub world_seed: u64,
}

impl Default for GridworldConfig {
    fn default() -> Self {
        Self {
            size: 8,
            categories: 16,
            feature_dim: 16,
            noise_std: 0.05,
            reward_low: -1.0,
            reward_high: 1.0,
            view_radius: 1,
            episode_steps: 20,
            world_seed: 0,
        }
    }
}

/// Limits that keep one world small enough to serve and train on quickly.
pub const MAX_SIZE: usize = 64;
pub const MAX_CATEGORIES: usize = 1024;
pub const MAX_FEATURE_DIM: usize = 256;
pub const MAX_VIEW_RADIUS: usize = 4;
pub const MAX_EPISODE_STEPS: usize = 10_000;

impl GridworldConfig {
    /// Checks every field; the message names the field and its bound.
    pub fn validate(&self) -> Result<(), Invalid> {
        let range = |name: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(Invalid(format!("{name} = {v} is outside {lo}..={hi}")))
            }
        };
        range("size", self.size, 2, MAX_SIZE)?;
        range("categories", self.categories, 1, MAX_CATEGORIES)?;
        range("feature_dim", self.feature_dim, 1, MAX_FEATURE_DIM)?;
        range("view_radius", self.view_radius, 1, MAX_VIEW_RADIUS)?;
        range("episode_steps", self.episode_steps, 1, MAX_EPISODE_STEPS)?;
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0) {
            return Err(Invalid(format!(
                "noise_std = {} must be finite and >= 0",
                self.noise_std
            )));
        }
        if !(self.reward_low.is_finite()
            && self.reward_high.is_finite()
            && self.reward_low <= self.reward_high)
        {
            return Err(Invalid(format!(
                "reward_low = {} and reward_high = {} must be finite with reward_low <= reward_high",
                self.reward_low, self.reward_high
            )));
        }
        Ok(())
    }

    /// The sub-region geometry of the agent-centred view.
    pub fn window(&self) -> Window2d {
        Window2d {
            blocks: 2 * self.view_radius + 1,
            block: 1,
            skip_centre: false,
        }
    }

    /// Side of the padded plane.
    pub fn padded_side(&self) -> usize {
        self.size + 2 * self.view_radius
    }
}

/// The object categories shared by every layout of one world.
#[derive(Debug, Clone, PartialEq)]
pub struct Categories {
    feature_dim: usize,
    /// `(categories + 2) x feature_dim`: objects, then empty, then padding.
    features: Vec<f32>,
    /// Hidden reward per category (0 for empty and padding).
    rewards: Vec<f32>,
}

impl Categories {
    pub fn new(config: &GridworldConfig) -> Self {
        let mut rng = seed::rng(seed::derive(config.world_seed, "gridworld/categories"));
        let n = config.categories + 2;
        let features = (0..n * config.feature_dim)
            .map(|_| rng.random::<f32>())
            .collect();
        let mut rewards: Vec<f32> = (0..config.categories)
            .map(|_| rng.random_range(config.reward_low..=config.reward_high))
            .collect();
        rewards.extend([0.0, 0.0]);
        Self {
            feature_dim: config.feature_dim,
            features,
            rewards,
        }
    }

    /// Number of object categories (without empty and padding).
    pub fn objects(&self) -> usize {
        self.rewards.len() - 2
    }

    pub fn empty(&self) -> usize {
        self.objects()
    }

    pub fn padding(&self) -> usize {
        self.objects() + 1
    }

    /// Noise-free feature of category `c`.
    pub fn feature(&self, c: usize) -> &[f32] {
        &self.features[c * self.feature_dim..(c + 1) * self.feature_dim]
    }

    pub fn hidden_reward(&self, c: usize) -> f32 {
        self.rewards[c]
    }

    pub fn hidden_rewards(&self) -> &[f32] {
        &self.rewards[..self.objects()]
    }
}

/// Which layout: the training one, the `k`-th unseen one (k >= 1), or one
/// written as text ([`parse_layout`]), named by a hash of that text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutId {
    Train,
    Test(u32),
    Custom(u64),
}

impl LayoutId {
    pub fn name(&self) -> String {
        match self {
            LayoutId::Train => "train".to_string(),
            LayoutId::Test(k) => format!("test-{k}"),
            LayoutId::Custom(h) => format!("custom-{h:016x}"),
        }
    }

    pub fn parse(name: &str) -> Result<Self, Invalid> {
        if name == "train" {
            return Ok(LayoutId::Train);
        }
        match name
            .strip_prefix("test-")
            .and_then(|k| k.parse::<u32>().ok())
        {
            Some(k) if k >= 1 => Ok(LayoutId::Test(k)),
            _ => Err(Invalid(format!(
                "unknown gridworld layout `{name}`: expected `train` or `test-K` with K >= 1"
            ))),
        }
    }
}

/// The changing part of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridState {
    /// Agent cell in grid coordinates (0..size).
    pub row: u16,
    pub col: u16,
    /// Steps taken so far.
    pub step: u32,
    /// Hidden reward collected so far (the terminal reward once the episode ends).
    pub collected: f32,
    /// Bit `row * size + col` is set once that cell's object is collected.
    pub consumed: Vec<u64>,
}

impl GridState {
    /// The start of an episode with the agent at `(row, col)` of a `size x size` grid.
    pub fn start(size: usize, row: u16, col: u16) -> Self {
        Self {
            row,
            col,
            step: 0,
            collected: 0.0,
            consumed: vec![0; (size * size).div_ceil(64)],
        }
    }

    fn is_consumed(&self, size: usize, row: usize, col: usize) -> bool {
        let i = row * size + col;
        self.consumed[i / 64] >> (i % 64) & 1 == 1
    }

    fn consume(&mut self, size: usize, row: usize, col: usize) {
        let i = row * size + col;
        self.consumed[i / 64] |= 1 << (i % 64);
    }
}

/// One layout of the hidden-reward gridworld, with its current episode.
#[derive(Debug, Clone)]
pub struct Gridworld {
    config: GridworldConfig,
    spec: EnvSpec,
    layout: LayoutId,
    categories: Arc<Categories>,
    /// Category of every cell of the padded plane.
    cells: Vec<u16>,
    /// Per-cell noise of the padded plane, `side x side x F`.
    noise: Vec<f32>,
    state: Option<GridState>,
}

impl Gridworld {
    /// A generated layout (`Train` or `Test`; a `Custom` one needs [`Gridworld::with_cells`]).
    pub fn new(config: &GridworldConfig, layout: LayoutId) -> Result<Self, Invalid> {
        config.validate()?;
        Self::with_categories(config, layout, Arc::new(Categories::new(config)))
    }

    /// Builds a generated layout sharing already-drawn categories (cheap for many layouts).
    pub fn with_categories(
        config: &GridworldConfig,
        layout: LayoutId,
        categories: Arc<Categories>,
    ) -> Result<Self, Invalid> {
        config.validate()?;
        if let LayoutId::Custom(_) = layout {
            return Err(Invalid(format!("{} is built from its text", layout.name())));
        }
        let n = config.size;
        let mut rng = Self::layout_rng(config, layout);
        // Every category appears at least once when the grid is large enough,
        // so the training layout shows the scorer all of them.
        let mut objects: Vec<u16> = (0..n * n).map(|i| (i % config.categories) as u16).collect();
        for o in objects.iter_mut().skip(config.categories) {
            *o = rng.random_range(0..config.categories) as u16;
        }
        objects.shuffle(&mut rng);
        Self::build(config, layout, categories, &objects, &mut rng)
    }

    /// A layout given cell by cell (`size x size` categories, row by row, as
    /// [`parse_layout`] reads them); its cell noise is drawn from its name.
    pub fn with_cells(
        config: &GridworldConfig,
        layout: LayoutId,
        categories: Arc<Categories>,
        objects: &[u16],
    ) -> Result<Self, Invalid> {
        config.validate()?;
        let n = config.size;
        let limit = categories.objects() + 1;
        if objects.len() != n * n || objects.iter().any(|&c| usize::from(c) >= limit) {
            return Err(Invalid(format!(
                "a {n}x{n} layout needs {} cells of categories below {limit}",
                n * n
            )));
        }
        let mut rng = Self::layout_rng(config, layout);
        Self::build(config, layout, categories, objects, &mut rng)
    }

    fn layout_rng(config: &GridworldConfig, layout: LayoutId) -> Rng {
        seed::rng(seed::derive(
            config.world_seed,
            &format!("gridworld/layout/{}", layout.name()),
        ))
    }

    fn build(
        config: &GridworldConfig,
        layout: LayoutId,
        categories: Arc<Categories>,
        objects: &[u16],
        rng: &mut Rng,
    ) -> Result<Self, Invalid> {
        if categories.objects() != config.categories || categories.feature_dim != config.feature_dim
        {
            return Err(Invalid(
                "categories were drawn for another configuration".to_string(),
            ));
        }
        let (n, r, f) = (config.size, config.view_radius, config.feature_dim);
        let side = config.padded_side();
        let mut cells = vec![categories.padding() as u16; side * side];
        for row in 0..n {
            for col in 0..n {
                cells[(row + r) * side + col + r] = objects[row * n + col];
            }
        }
        let normal =
            Normal::new(0.0, config.noise_std).map_err(|e| Invalid(format!("noise_std: {e}")))?;
        let noise = (0..side * side * f).map(|_| normal.sample(rng)).collect();
        let spec = EnvSpec {
            name: "gridworld".to_string(),
            action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
            observation_shape: vec![side, side, f],
        };
        Ok(Self {
            config: config.clone(),
            spec,
            layout,
            categories,
            cells,
            noise,
            state: None,
        })
    }

    pub fn config(&self) -> &GridworldConfig {
        &self.config
    }

    /// Sets the time limit of later episodes (a rollout may ask for its own length).
    pub fn set_episode_steps(&mut self, steps: usize) -> Result<(), Invalid> {
        let config = GridworldConfig {
            episode_steps: steps,
            ..self.config.clone()
        };
        config.validate()?;
        self.config = config;
        Ok(())
    }

    pub fn layout(&self) -> LayoutId {
        self.layout
    }

    pub fn categories(&self) -> &Arc<Categories> {
        &self.categories
    }

    /// Category currently shown at padded-plane cell `(pr, pc)` in `state`.
    pub fn category_at(&self, state: &GridState, pr: usize, pc: usize) -> usize {
        let r = self.config.view_radius;
        let n = self.config.size;
        let inside = (r..r + n).contains(&pr) && (r..r + n).contains(&pc);
        if inside && state.is_consumed(n, pr - r, pc - r) {
            self.categories.empty()
        } else {
            self.cells[pr * self.config.padded_side() + pc] as usize
        }
    }

    /// The padded plane as `state` shows it, without the agent:
    /// [`RENDER_CELL`] pixels per cell.
    pub fn render_cells(&self, state: &GridState) -> RgbImage {
        const CELL: u32 = RENDER_CELL as u32;
        let side = self.config.padded_side() as u32;
        let mut img = RgbImage::new(side * CELL, side * CELL);
        for pr in 0..side as usize {
            for pc in 0..side as usize {
                let c = self.category_at(state, pr, pc);
                let colour = category_colour(c, &self.categories);
                for y in 0..CELL {
                    for x in 0..CELL {
                        let edge = x == 0 || y == 0;
                        let px = if edge { Rgb([40, 40, 40]) } else { colour };
                        img.put_pixel(pc as u32 * CELL + x, pr as u32 * CELL + y, px);
                    }
                }
            }
        }
        img
    }

    /// Centre of grid cell `(row, col)` in the pictures' pixels.
    pub fn cell_centre(&self, row: usize, col: usize) -> [f32; 2] {
        let r = self.config.view_radius;
        let at = |i: usize| ((i + r) as f32 + 0.5) * RENDER_CELL as f32;
        [at(col), at(row)]
    }

    /// The layout as [`parse_layout`] reads it: a row of category glyphs per
    /// grid row, in the state at the start of an episode.
    pub fn layout_text(&self) -> String {
        let (n, r) = (self.config.size, self.config.view_radius);
        let start = GridState::start(n, 0, 0);
        let mut text = String::with_capacity(n * (n + 1));
        for row in 0..n {
            for col in 0..n {
                let c = self.category_at(&start, row + r, col + r);
                text.push(glyph(c, &self.categories));
            }
            text.push('\n');
        }
        text
    }

    /// Feature the agent sees at padded cell `(pr, pc)`: category plus cell noise.
    fn write_cell(&self, state: &GridState, pr: usize, pc: usize, out: &mut [f32]) {
        let f = self.config.feature_dim;
        let base = self.categories.feature(self.category_at(state, pr, pc));
        let i = (pr * self.config.padded_side() + pc) * f;
        for ((o, b), e) in out.iter_mut().zip(base).zip(&self.noise[i..i + f]) {
            *o = b + e;
        }
    }

    /// Hidden reward that `action` would pay from `state` (the oracle's score).
    pub fn reward_of(&self, state: &GridState, action: usize) -> f32 {
        match self.target(state, action) {
            Some((row, col)) => {
                let r = self.config.view_radius;
                self.categories
                    .hidden_reward(self.category_at(state, row + r, col + r))
            }
            None => 0.0,
        }
    }

    /// The grid cell `action` moves to, or `None` if the move is ignored.
    fn target(&self, state: &GridState, action: usize) -> Option<(usize, usize)> {
        let (dr, dc) = MOVES[action];
        let row = i32::from(state.row) + dr;
        let col = i32::from(state.col) + dc;
        let n = self.config.size as i32;
        ((0..n).contains(&row) && (0..n).contains(&col)).then_some((row as usize, col as usize))
    }

    fn check_state(&self, s: &GridState) -> Result<(), EnvError> {
        let n = self.config.size;
        if usize::from(s.row) >= n
            || usize::from(s.col) >= n
            || s.consumed.len() != (n * n).div_ceil(64)
        {
            return Err(EnvError::ForeignState(format!(
                "agent ({}, {}) or {} consumed words do not fit a {n}x{n} grid",
                s.row,
                s.col,
                s.consumed.len()
            )));
        }
        Ok(())
    }
}

impl Env for Gridworld {
    type State = GridState;

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> (Observation, Info) {
        let n = self.config.size;
        let mut rng = seed::rng(seed);
        let (row, col) = (rng.random_range(0..n) as u16, rng.random_range(0..n) as u16);
        let state = GridState::start(n, row, col);
        let out = (self.observe(&state), self.info(&state));
        self.state = Some(state);
        out
    }

    fn advance(&mut self, action: usize) -> Result<Outcome, EnvError> {
        let target = {
            let state = crate::ready_to_advance(self, action)?;
            self.target(state, action)
        };
        let n = self.config.size;
        let r = self.config.view_radius;
        let reward = match target {
            Some((row, col)) => {
                let state = self.state.as_ref().ok_or(EnvError::NotReset)?;
                let reward =
                    self.categories
                        .hidden_reward(self.category_at(state, row + r, col + r));
                let state = self.state.as_mut().ok_or(EnvError::NotReset)?;
                state.row = row as u16;
                state.col = col as u16;
                state.consume(n, row, col);
                reward
            }
            None => 0.0,
        };
        let steps = self.config.episode_steps;
        let state = self.state.as_mut().ok_or(EnvError::NotReset)?;
        state.step += 1;
        state.collected += reward;
        Ok(Outcome {
            reward,
            terminated: false,
            truncated: state.step as usize >= steps,
        })
    }

    fn state(&self) -> Option<&GridState> {
        self.state.as_ref()
    }

    fn set_state(&mut self, state: &GridState) -> Result<(), EnvError> {
        self.check_state(state)?;
        self.state = Some(state.clone());
        Ok(())
    }

    fn observe(&self, state: &GridState) -> Observation {
        let side = self.config.padded_side();
        let f = self.config.feature_dim;
        let mut data = vec![0.0; side * side * f];
        for pr in 0..side {
            for pc in 0..side {
                let i = (pr * side + pc) * f;
                self.write_cell(state, pr, pc, &mut data[i..i + f]);
            }
        }
        Observation {
            shape: self.spec.observation_shape.clone(),
            data,
        }
    }

    fn info(&self, state: &GridState) -> Info {
        let mut info = Info::new();
        info.insert("row".into(), state.row.into());
        info.insert("col".into(), state.col.into());
        info.insert("step".into(), state.step.into());
        info.insert("return".into(), f64::from(state.collected).into());
        info
    }

    fn agent_position(&self, state: &GridState) -> AgentPosition {
        AgentPosition {
            x: i32::from(state.col),
            y: i32::from(state.row),
            z: 0,
        }
    }

    fn status(&self, state: &GridState) -> (bool, bool) {
        (false, state.step as usize >= self.config.episode_steps)
    }

    fn render_state(&self, state: &GridState) -> RgbImage {
        const CELL: u32 = RENDER_CELL as u32;
        let mut img = self.render_cells(state);
        let r = self.config.view_radius;
        // The agent: a dark disc in its cell.
        let (ay, ax) = (
            (usize::from(state.row) + r) as u32,
            (usize::from(state.col) + r) as u32,
        );
        let c = CELL as i32 / 2;
        for y in 0..CELL as i32 {
            for x in 0..CELL as i32 {
                if (x - c).pow(2) + (y - c).pow(2) <= (CELL as i32 / 3).pow(2) {
                    img.put_pixel(
                        ax * CELL + x as u32,
                        ay * CELL + y as u32,
                        Rgb([15, 15, 15]),
                    );
                }
            }
        }
        img
    }
}

/// Distinct, stable colours: objects around the hue circle, empty light grey,
/// padding dark grey. Colours carry no reward information.
fn category_colour(c: usize, cats: &Categories) -> Rgb<u8> {
    if c == cats.empty() {
        return Rgb([225, 225, 225]);
    }
    if c == cats.padding() {
        return Rgb([90, 90, 90]);
    }
    let h = (c as f32 * 0.618_034).fract() * 6.0;
    let v = if c.is_multiple_of(2) { 0.95 } else { 0.75 };
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    let s = 0.55;
    let to = |ch: f32| ((1.0 - s + s * ch) * v * 255.0) as u8;
    Rgb([to(r), to(g), to(b)])
}

impl ContingentView for Gridworld {
    fn view_shape(&self) -> ViewShape {
        ViewShape {
            regions: self.config.window().regions(),
            region_dim: self.config.feature_dim,
        }
    }

    fn write_view(&self, state: &GridState, out: &mut [f32]) {
        let f = self.config.feature_dim;
        let r = self.config.view_radius as i32;
        let (cy, cx) = (i32::from(state.row) + r, i32::from(state.col) + r);
        for (l, (dy, dx)) in self.config.window().offsets().into_iter().enumerate() {
            // The padding border is `r` wide, so the window never leaves the plane.
            let (pr, pc) = ((cy + dy) as usize, (cx + dx) as usize);
            self.write_cell(state, pr, pc, &mut out[l * f..(l + 1) * f]);
        }
    }
}

/// Pixels per cell in the pictures ([`Gridworld::render_cells`]).
pub const RENDER_CELL: usize = 24;
/// Glyphs of object categories in a layout's text, by category; `.` is an empty cell.
pub const GLYPHS: &str = "0123456789abcdefghijklmnopqrstuvwxyz";
pub const EMPTY_GLYPH: char = '.';

fn glyph(c: usize, cats: &Categories) -> char {
    if c == cats.empty() {
        EMPTY_GLYPH
    } else {
        GLYPHS.chars().nth(c).unwrap_or('?')
    }
}

/// A layout written as text, read by [`parse_layout`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayoutText {
    /// Side of the square grid.
    pub size: usize,
    /// Category per cell, row by row; the empty category is `categories`.
    pub cells: Vec<u16>,
}

impl LayoutText {
    /// The layout's id: a hash of its cells, so the same grid written
    /// differently (comments, case) is the same layout with the same noise.
    pub fn id(&self) -> LayoutId {
        let cells: String = self
            .cells
            .iter()
            .map(|&c| GLYPHS.chars().nth(usize::from(c)).unwrap_or(EMPTY_GLYPH))
            .collect();
        LayoutId::Custom(seed::derive(self.size as u64, &cells))
    }

    /// The world of this layout: `config` with its size, sharing `categories`.
    pub fn world(
        &self,
        config: &GridworldConfig,
        categories: Arc<Categories>,
    ) -> Result<Gridworld, Invalid> {
        let config = GridworldConfig {
            size: self.size,
            ..config.clone()
        };
        Gridworld::with_cells(&config, self.id(), categories, &self.cells)
    }
}

/// Reads a layout: one line per grid row, one glyph per cell (`0`-`9`, `a`-`z`
/// for categories 0..36, `.` for an empty cell), as many rows as columns
/// (2..=[`MAX_SIZE`]). Blank lines and lines starting with `#` are skipped;
/// trailing spaces are ignored. Problems come with their line and column, at
/// most [`MAX_PROBLEMS`], and reading stops at the first row past the largest
/// grid, so a text costs time linear in its length and at most
/// [`MAX_SIZE`]² cells, whatever it holds.
pub fn parse_layout(text: &str, categories: usize) -> Result<LayoutText, Vec<Problem>> {
    let mut problems = vec![];
    // (line, cells, whether the line already has a problem)
    let mut rows: Vec<(usize, Vec<u16>, bool)> = vec![];
    let max = categories.min(GLYPHS.len());
    let glyph = |ch: char| -> Option<u16> {
        if ch == EMPTY_GLYPH {
            return Some(categories as u16);
        }
        let c = GLYPHS.find(ch.to_ascii_lowercase())?;
        (ch.is_ascii() && c < max).then_some(c as u16)
    };
    for (i, line) in text.lines().enumerate() {
        let line = line.trim_end();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if rows.len() == MAX_SIZE {
            problems.push(Problem {
                line: i + 1,
                col: 1,
                message: format!("more than {MAX_SIZE} rows: a layout has 2..={MAX_SIZE}"),
            });
            break;
        }
        let mut row = Vec::with_capacity(line.len().min(MAX_SIZE));
        let mut bad = false;
        for (j, ch) in line.chars().enumerate() {
            if j == MAX_SIZE {
                problems.push(Problem {
                    line: i + 1,
                    col: j + 1,
                    message: format!("more than {MAX_SIZE} cells: a row has at most {MAX_SIZE}"),
                });
                bad = true;
                break;
            }
            match glyph(ch) {
                Some(c) => row.push(c),
                None => {
                    problems.push(Problem {
                        line: i + 1,
                        col: j + 1,
                        message: format!(
                            "unknown glyph `{ch}`: a cell is a category `0`..`{}` or `.` (empty)",
                            GLYPHS.chars().nth(max.saturating_sub(1)).unwrap_or('0')
                        ),
                    });
                    bad = true;
                    if problems.len() >= MAX_PROBLEMS {
                        break;
                    }
                }
            }
        }
        rows.push((i + 1, row, bad));
        if problems.len() >= MAX_PROBLEMS {
            break;
        }
    }
    let n = rows.len();
    let Some(&(first, _, _)) = rows.first() else {
        return Err(vec![Problem {
            line: 1,
            col: 1,
            message: "the layout has no rows".into(),
        }]);
    };
    if n < 2 {
        problems.push(Problem {
            line: first,
            col: 1,
            message: format!("{n} rows: a layout has 2..={MAX_SIZE}"),
        });
    }
    for (line, row, bad) in &rows {
        if row.len() != n && !bad && problems.len() < MAX_PROBLEMS {
            problems.push(Problem {
                line: *line,
                col: row.len().min(n) + 1,
                message: format!(
                    "{} cells: the grid is square, every row needs {n}",
                    row.len()
                ),
            });
        }
    }
    if problems.is_empty() {
        Ok(LayoutText {
            size: n,
            cells: rows.into_iter().flat_map(|(_, r, _)| r).collect(),
        })
    } else {
        problems.sort_by_key(|p| (p.line, p.col));
        problems.truncate(MAX_PROBLEMS);
        Err(problems)
    }
}

/// Sub-region of the view that `action` moves into: where its reward lies.
pub fn action_region(config: &GridworldConfig, action: usize) -> usize {
    let (dr, dc) = MOVES[action];
    config.window().region_at(dr, dc).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conformance;

    fn world() -> Gridworld {
        Gridworld::new(&GridworldConfig::default(), LayoutId::Train)
            .expect("default config is valid")
    }

    #[test]
    fn passes_the_conformance_check() {
        conformance::check(world, &[0, 1, 2, 99]).expect("gridworld conforms");
    }

    #[test]
    fn training_layout_shows_every_category() {
        let w = world();
        let s = GridState::start(8, 0, 0);
        let mut seen = [false; 16];
        for pr in 1..9 {
            for pc in 1..9 {
                seen[w.category_at(&s, pr, pc)] = true;
            }
        }
        assert!(seen.iter().all(|&b| b));
    }

    #[test]
    fn layouts_differ_but_share_categories() {
        let cfg = GridworldConfig::default();
        let a = Gridworld::new(&cfg, LayoutId::Train).expect("valid");
        let b = Gridworld::new(&cfg, LayoutId::Test(1)).expect("valid");
        assert_ne!(a.cells, b.cells);
        assert_eq!(a.categories, b.categories);
    }

    #[test]
    fn moves_off_the_grid_are_ignored_and_pay_nothing() {
        let mut w = world();
        w.reset(0);
        let s = GridState::start(8, 0, 3);
        w.set_state(&s).expect("valid state");
        let out = w.advance(0).expect("in episode");
        assert_eq!(out.reward, 0.0);
        let s2 = w.state().expect("reset");
        assert_eq!((s2.row, s2.col, s2.step), (0, 3, 1));
    }

    #[test]
    fn entering_a_cell_pays_its_hidden_reward_once() {
        let mut w = world();
        w.reset(0);
        let s = GridState::start(8, 4, 4);
        w.set_state(&s).expect("valid state");
        let cats = w.categories().clone();
        let hidden = |c| cats.hidden_reward(c);
        let (right, start) = (w.category_at(&s, 5, 6), w.category_at(&s, 5, 5));
        assert_eq!(w.reward_of(&s, 3), hidden(right));
        assert_eq!(w.advance(3).expect("step").reward, hidden(right));
        // Back to the start cell, never entered before: it pays its own reward.
        assert_eq!(w.advance(2).expect("step").reward, hidden(start));
        // Re-entering the collected cell pays nothing; it now shows `empty`.
        assert_eq!(w.advance(3).expect("step").reward, 0.0);
        let now = w.state().expect("reset").clone();
        assert_eq!(w.category_at(&now, 5, 6), w.categories().empty());
        assert!((now.collected - hidden(right) - hidden(start)).abs() < 1e-6);
    }

    #[test]
    fn view_is_the_neighbourhood_of_the_agent() {
        let mut w = world();
        w.reset(3);
        let s = w.state().expect("reset").clone();
        let obs = w.observe(&s);
        let view = w.view(&s);
        let f = 16;
        let side = 10;
        let (cy, cx) = (usize::from(s.row) + 1, usize::from(s.col) + 1);
        // Sub-region 5 is (0, +1): the cell to the right.
        let i = (cy * side + cx + 1) * f;
        assert_eq!(&view[5 * f..6 * f], &obs.data[i..i + f]);
        assert_eq!(action_region(w.config(), 3), 5);
        assert_eq!(action_region(w.config(), 0), 1);
    }

    #[test]
    fn invalid_configs_name_the_field() {
        let cfg = GridworldConfig {
            size: 0,
            ..Default::default()
        };
        assert!(
            Gridworld::new(&cfg, LayoutId::Train)
                .expect_err("size 0")
                .0
                .contains("size")
        );
        let cfg = GridworldConfig {
            noise_std: f32::NAN,
            ..Default::default()
        };
        assert!(cfg.validate().expect_err("nan").0.contains("noise_std"));
        assert!(LayoutId::parse("test-0").is_err());
        assert_eq!(LayoutId::parse("test-12"), Ok(LayoutId::Test(12)));
    }

    #[test]
    fn a_layout_written_as_text_reads_back_as_the_same_grid() {
        let cfg = GridworldConfig::default();
        let train = world();
        let text = train.layout_text();
        assert_eq!(text.lines().count(), 8);
        let parsed = parse_layout(
            &format!("# the training layout\n{}", text.to_uppercase()),
            16,
        )
        .expect("its own text parses");
        let copy = parsed
            .world(&cfg, train.categories().clone())
            .expect("builds");
        assert_eq!(copy.layout_text(), text);
        let s = GridState::start(8, 2, 5);
        for pr in 0..10 {
            for pc in 0..10 {
                assert_eq!(copy.category_at(&s, pr, pc), train.category_at(&s, pr, pc));
            }
        }
        // Same cells, same id (and noise); another grid, another id.
        assert_eq!(parsed.id(), parse_layout(&text, 16).expect("parses").id());
        let other = parse_layout("01\n.2\n", 16).expect("a 2x2 layout");
        assert_eq!(other.cells, vec![0, 1, 16, 2]);
        assert_ne!(other.id(), parsed.id());
        let small = other.world(&cfg, train.categories().clone()).expect("2x2");
        assert_eq!(small.config().size, 2);
        assert_eq!(
            small.reward_of(&GridState::start(2, 0, 0), 1),
            0.0,
            "down is empty"
        );
    }

    #[test]
    fn layout_text_problems_have_line_and_column() {
        let at = |text: &str| {
            parse_layout(text, 16)
                .expect_err("a bad layout")
                .into_iter()
                .map(|p| (p.line, p.col))
                .collect::<Vec<_>>()
        };
        assert_eq!(at("01\n0g\n"), vec![(2, 2)], "g is category 16 of 16");
        assert_eq!(
            at("012\n01\n012\n"),
            vec![(2, 3)],
            "rows must be as long as the grid"
        );
        assert_eq!(at("0\n"), vec![(1, 1)], "one row is too few");
        assert_eq!(at("# only a comment\n"), vec![(1, 1)]);
        assert_eq!(at("0é\n00\n"), vec![(1, 2)]);
        assert!(
            parse_layout("0\u{1}\n00\n", 16).expect_err("control")[0]
                .message
                .contains("unknown glyph")
        );
        // More categories than glyphs: only the first 36 can be written.
        assert!(parse_layout("0z\nz0\n", 100).is_ok());
    }

    #[test]
    fn a_large_text_costs_a_few_problems_and_linear_time() {
        // An upload-sized body of bad glyphs: a handful of problems, not one per byte.
        let garbage = "!".repeat(255) + "\n";
        let p = parse_layout(&garbage.repeat(1024), 16).expect_err("garbage");
        assert!(p.len() <= MAX_PROBLEMS, "{} problems", p.len());
        // Rows past the largest grid stop the reading at the first extra one.
        let p = parse_layout(&"0\n".repeat(87_300), 16).expect_err("too many rows");
        assert!(p.len() <= MAX_PROBLEMS, "{} problems", p.len());
        assert!(p.iter().any(|p| p.line == MAX_SIZE + 1), "{p:?}");
        // A row too long is one problem at the first cell past the largest grid.
        let p = parse_layout(&format!("{}\n00\n", "0".repeat(10_000)), 16).expect_err("wide");
        assert_eq!((p[0].line, p[0].col), (1, MAX_SIZE + 1), "{p:?}");
        // The largest grid still reads.
        let full = format!("{}\n", "0".repeat(MAX_SIZE)).repeat(MAX_SIZE);
        assert_eq!(parse_layout(&full, 16).expect("64x64").size, MAX_SIZE);
    }

    #[test]
    fn render_draws_every_cell() {
        let mut w = world();
        w.reset(0);
        let img = w.render().expect("reset");
        assert_eq!(img.dimensions(), (240, 240));
    }
}
