//! The blocked reacher of the paper's robotics experiment, as voxels.
//!
//! The world is a cube of `side^3` voxels (200^3 of 1 cm: 2 m a side);
//! coordinates are `x` across the table, `y` from the start (left) to the
//! goal (right) and `z` up. Everything below the table top is solid, and so
//! are the obstacle blocks of the layout and everything outside the cube.
//! The hand's end effector is one voxel.
//!
//! **Actions**: the paper's eight, a step of +-0.5 action units on every
//! axis at once. One unit is `2 * step_voxels` voxels, so by default each
//! step moves the hand one voxel (1 cm) on each axis, and an unobstructed run
//! from the start (y = 0.10 m) to the goal plane (y = 1.0 m) takes 90 steps.
//!
//! **Blocked moves slide**: a move is applied axis by axis, `z` first, then
//! `x`, then `y`, one voxel at a time; a voxel step that would enter a solid
//! voxel is dropped (the hand stays on that axis), the others still happen.
//! So the hand slides along a block's face and climbs it when it moves up,
//! and it never enters a solid voxel.
//!
//! **Reward**: the progress along `y` in metres each step (negative when it
//! moves back), so a trajectory's terminal reward is how far it got. An
//! episode ends on reaching the goal plane (terminated) or after `max_steps`
//! (truncated). Evaluation's metric is the steps taken to reach the goal.
//!
//! The four obstacle configurations `A`..`D` are the paper's: three blocks
//! standing on the table across its whole width at y = 0.30, 0.50 and 0.70 m,
//! 5 cm deep, with its heights. `A` is the training world. Other layouts are
//! JSON ([`parse_layout`]).

use crate::Invalid;
use crate::geometry::Window3d;
use crate::seed;
use crate::{
    AgentPosition, ContingentView, Env, EnvError, EnvSpec, Info, Observation, Outcome, ViewShape,
};
use image::{Rgb, RgbImage};
use rand::Rng as _;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};

/// Action `a` moves by `SIGNS[a]` steps on x, y, z (bit 0: x, bit 1: y, bit 2: z).
pub const ACTION_NAMES: [&str; 8] = [
    "-x-y-z", "+x-y-z", "-x+y-z", "+x+y-z", "-x-y+z", "+x-y+z", "-x+y+z", "+x+y+z",
];

/// The sign of action `a` on each axis.
pub fn signs(a: usize) -> [i32; 3] {
    std::array::from_fn(|k| if a >> k & 1 == 1 { 1 } else { -1 })
}

/// The paper's block heights (metres) of configurations A-D. The paper
/// prints 1.12 for C's second block, a typo for 0.12 (a 1.12 m block would
/// stand far above any reachable height of the others).
pub const CONFIGS: [(&str, [f32; 3]); 4] = [
    ("A", [0.05, 0.1, 0.08]),
    ("B", [0.1, 0.05, 0.08]),
    ("C", [0.12, 0.12, 0.12]),
    ("D", [0.07, 0.11, 0.12]),
];
/// Where the configurations' blocks start along y, and their depth (metres).
pub const BLOCK_Y: [f32; 3] = [0.30, 0.50, 0.70];
pub const BLOCK_DEPTH: f32 = 0.05;
/// At most this many blocks in a layout.
pub const MAX_BLOCKS: usize = 64;
/// Pixels per voxel of the side view ([`Reacher::render_side`]).
pub const SIDE_PX: u32 = 2;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReacherConfig {
    /// Voxels per axis (paper: 200).
    pub side: usize,
    /// Edge of a voxel in metres (200 voxels span 2 m).
    pub voxel_m: f32,
    /// Height of the table top; voxels below it are solid.
    pub table_top_m: f32,
    /// The hand's start (x, y, z), metres.
    pub start_m: [f32; 3],
    /// Each episode's start is moved by up to this many voxels on each axis
    /// (x both ways, y and z upwards only), drawn from the episode's seed.
    pub start_jitter: [usize; 3],
    /// For exploration data: each episode's start is also moved forward
    /// along y by up to this many metres (uniform), so trajectories begin
    /// between and behind the blocks too; a start inside a block is lifted
    /// onto it. 0 (the paper's start at the table's left) for evaluation.
    pub start_spread_m: f32,
    /// The goal plane (paper: y = 1.0).
    pub goal_y_m: f32,
    /// Voxels per half action unit (the paper's +-0.5): the step length.
    pub step_voxels: usize,
    /// Time limit (paper: 2000 steps).
    pub max_steps: usize,
    /// The agent-centred cube (paper: 15^3 in 3x3x3 sub-regions of 5^3; the
    /// score matrix is 26 x 8, so the centre is left out).
    pub window: Window3d,
}

impl Default for ReacherConfig {
    fn default() -> Self {
        Self {
            side: 200,
            voxel_m: 0.01,
            table_top_m: 0.40,
            start_m: [1.0, 0.10, 0.42],
            start_jitter: [5, 5, 3],
            start_spread_m: 0.0,
            goal_y_m: 1.0,
            step_voxels: 1,
            max_steps: 2000,
            window: Window3d {
                blocks: 3,
                block: 5,
                skip_centre: true,
            },
        }
    }
}

impl ReacherConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(16..=512).contains(&self.side) {
            return Err(Invalid(format!("side = {} is outside 16..=512", self.side)));
        }
        if !(self.voxel_m.is_finite() && self.voxel_m > 0.0) {
            return Err(Invalid(format!(
                "voxel_m = {} must be positive",
                self.voxel_m
            )));
        }
        let extent = self.extent_m();
        let inside = |v: f32| v.is_finite() && (0.0..extent).contains(&v);
        if !inside(self.table_top_m)
            || !inside(self.goal_y_m)
            || !self.start_m.iter().all(|&v| inside(v))
        {
            return Err(Invalid(format!(
                "table_top_m, goal_y_m and start_m must lie inside the cube (0..{extent} m)"
            )));
        }
        if self.voxel(self.start_m[2]) < self.voxel(self.table_top_m) {
            return Err(Invalid("start_m is below the table top".into()));
        }
        if !(self.start_spread_m.is_finite() && self.start_spread_m >= 0.0) {
            return Err(Invalid(format!(
                "start_spread_m = {} must be a number >= 0",
                self.start_spread_m
            )));
        }
        if self.voxel(self.goal_y_m)
            <= self.voxel(self.start_m[1] + self.start_spread_m) + self.start_jitter[1] as i32
        {
            return Err(Invalid(
                "the goal plane must lie beyond the start (with its spread)".into(),
            ));
        }
        if self.start_jitter.iter().any(|&j| j > self.side / 4) {
            return Err(Invalid(format!(
                "start_jitter must be at most side / 4 = {}",
                self.side / 4
            )));
        }
        if !(1..=8).contains(&self.step_voxels) {
            return Err(Invalid(format!(
                "step_voxels = {} is outside 1..=8",
                self.step_voxels
            )));
        }
        if !(1..=100_000).contains(&self.max_steps) {
            return Err(Invalid(format!(
                "max_steps = {} is outside 1..=100000",
                self.max_steps
            )));
        }
        let w = &self.window;
        if w.blocks.is_multiple_of(2)
            || !(1..=7).contains(&w.blocks)
            || !(1..=16).contains(&w.block)
        {
            return Err(Invalid(
                "window: blocks must be odd in 1..=7 and block in 1..=16".into(),
            ));
        }
        if w.blocks == 1 && w.skip_centre {
            return Err(Invalid(
                "window: a single sub-region cannot be left out".into(),
            ));
        }
        Ok(())
    }

    /// Length of the cube's edge, metres.
    pub fn extent_m(&self) -> f32 {
        self.side as f32 * self.voxel_m
    }

    /// The voxel index of a coordinate (metres).
    pub fn voxel(&self, m: f32) -> i32 {
        (m / self.voxel_m).round() as i32
    }
}

/// An obstacle: a box from `min` to `max` (metres; x, y, z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

/// The obstacles of one world: the uploadable format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleLayout {
    pub name: String,
    pub blocks: Vec<Block>,
}

impl ObstacleLayout {
    /// One of the paper's configurations `A`..`D`, for `config`'s table.
    pub fn paper(name: &str, config: &ReacherConfig) -> Option<Self> {
        let (_, heights) = CONFIGS.iter().find(|(n, _)| *n == name)?;
        let blocks = BLOCK_Y
            .iter()
            .zip(heights)
            .map(|(&y, &h)| Block {
                min: [0.0, y, config.table_top_m],
                max: [config.extent_m(), y + BLOCK_DEPTH, config.table_top_m + h],
            })
            .collect();
        Some(Self {
            name: name.to_string(),
            blocks,
        })
    }
}

/// A problem with an obstacle layout: where (`line L, column C` for the
/// JSON's syntax, else the field's path such as `blocks[1].max[2]`) and what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayoutProblem {
    pub at: String,
    /// For a syntax error, its 1-based line and column; 0 for a field's problem.
    pub line: usize,
    pub col: usize,
    pub message: String,
}

impl std::fmt::Display for LayoutProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.at, self.message)
    }
}

/// Reads an obstacle layout as JSON,
/// `{"name": "...", "blocks": [{"min": [x, y, z], "max": [x, y, z]}, ...]}`
/// in metres, and checks it against `config`'s world: every number inside
/// the cube, `min < max` on each axis with at least one voxel between them,
/// at most [`MAX_BLOCKS`] blocks, none covering the hand's start. Every
/// problem is reported.
pub fn parse_layout(
    text: &str,
    config: &ReacherConfig,
) -> Result<ObstacleLayout, Vec<LayoutProblem>> {
    let layout: ObstacleLayout = serde_json::from_str(text).map_err(|e| {
        vec![LayoutProblem {
            at: format!("line {}, column {}", e.line(), e.column()),
            line: e.line(),
            col: e.column(),
            message: e
                .to_string()
                .split(" at line")
                .next()
                .unwrap_or("")
                .to_string(),
        }]
    })?;
    let problems = check_layout(&layout, config);
    if problems.is_empty() {
        Ok(layout)
    } else {
        Err(problems)
    }
}

/// The checks of [`parse_layout`] on a layout already read.
pub fn check_layout(layout: &ObstacleLayout, config: &ReacherConfig) -> Vec<LayoutProblem> {
    let mut problems = vec![];
    let mut problem = |at: String, message: String| {
        problems.push(LayoutProblem {
            at,
            line: 0,
            col: 0,
            message,
        })
    };
    let name = layout.name.trim();
    if name.is_empty() || name.len() > 80 || name.chars().any(char::is_control) {
        problem(
            "name".into(),
            "a name is 1 to 80 printable characters".into(),
        );
    }
    if layout.blocks.len() > MAX_BLOCKS {
        problem(
            "blocks".into(),
            format!("{} blocks: at most {MAX_BLOCKS}", layout.blocks.len()),
        );
    }
    let extent = config.extent_m();
    let start = start_box(config);
    for (i, b) in layout.blocks.iter().enumerate().take(MAX_BLOCKS) {
        let mut ok = true;
        for (field, v) in [("min", b.min), ("max", b.max)] {
            for (k, &c) in v.iter().enumerate() {
                if !(0.0..=extent).contains(&c) {
                    problem(
                        format!("blocks[{i}].{field}[{k}]"),
                        format!("{c} m is outside the cube (0..={extent} m)"),
                    );
                    ok = false;
                }
            }
        }
        if !ok {
            continue;
        }
        let v = VoxelBox::of(b, config);
        for k in 0..3 {
            if v.hi[k] <= v.lo[k] {
                problem(
                    format!("blocks[{i}].max[{k}]"),
                    format!(
                        "{} m is not at least one voxel ({} m) beyond min[{k}] = {} m",
                        b.max[k], config.voxel_m, b.min[k]
                    ),
                );
                ok = false;
            }
        }
        if ok && v.overlaps(&start) {
            problem(
                format!("blocks[{i}]"),
                "covers the hand's start (with its jitter)".into(),
            );
        }
    }
    problems
}

/// A block in voxels: `lo` inclusive, `hi` exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct VoxelBox {
    pub lo: [i32; 3],
    pub hi: [i32; 3],
}

impl VoxelBox {
    fn of(b: &Block, config: &ReacherConfig) -> Self {
        Self {
            lo: b.min.map(|m| config.voxel(m)),
            hi: b.max.map(|m| config.voxel(m)),
        }
    }

    pub fn contains(&self, v: [i32; 3]) -> bool {
        (0..3).all(|k| self.lo[k] <= v[k] && v[k] < self.hi[k])
    }

    fn overlaps(&self, o: &VoxelBox) -> bool {
        (0..3).all(|k| self.lo[k] < o.hi[k] && o.lo[k] < self.hi[k])
    }
}

/// Every voxel the hand may start in.
fn start_box(config: &ReacherConfig) -> VoxelBox {
    let s = config.start_m.map(|m| config.voxel(m));
    let j = config.start_jitter.map(|j| j as i32);
    VoxelBox {
        lo: [s[0] - j[0], s[1], s[2]],
        hi: [s[0] + j[0] + 1, s[1] + j[1] + 1, s[2] + j[2] + 1],
    }
}

/// The changing part of an episode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReacherState {
    /// The hand's voxel (x, y, z).
    pub hand: [i16; 3],
    /// Its voxel at the episode's start (progress is measured from its y).
    pub start: [i16; 3],
    /// The last three moves (voxels per axis), the latest first; zeros before the first.
    pub moves: [[i8; 3]; 3],
    pub step: u32,
}

/// One obstacle layout of the blocked reacher, with its current episode.
#[derive(Debug, Clone)]
pub struct Reacher {
    config: ReacherConfig,
    spec: EnvSpec,
    layout: ObstacleLayout,
    blocks: Vec<VoxelBox>,
    table: i32,
    goal: i32,
    /// One bit per voxel of the cube (x fastest), set where it is solid:
    /// views read thousands of voxels per step. Shared by clones.
    occupancy: Arc<Vec<u64>>,
    /// Solid voxels in every box `[0, x) x [0, y) x [0, z)`, built on first
    /// use and shared by clones: a box's count is then 8 lookups.
    prefix: Arc<OnceLock<Vec<u32>>>,
    state: Option<ReacherState>,
}

impl Reacher {
    /// The world of a layout (checked as [`parse_layout`] does).
    pub fn new(config: &ReacherConfig, layout: ObstacleLayout) -> Result<Self, Invalid> {
        config.validate()?;
        let problems = check_layout(&layout, config);
        if !problems.is_empty() {
            let p: Vec<String> = problems.iter().map(ToString::to_string).collect();
            return Err(Invalid(p.join("; ")));
        }
        let side = config.window.side();
        let spec = EnvSpec {
            name: "reacher".into(),
            action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
            observation_shape: vec![side, side, side],
        };
        let blocks: Vec<VoxelBox> = layout
            .blocks
            .iter()
            .map(|b| VoxelBox::of(b, config))
            .collect();
        let table = config.voxel(config.table_top_m);
        let n = config.side as i32;
        let mut occupancy = vec![0u64; config.side.pow(3).div_ceil(64)];
        let table_box = VoxelBox {
            lo: [0, 0, 0],
            hi: [n, n, table],
        };
        for b in blocks.iter().chain([&table_box]) {
            for z in b.lo[2].max(0)..b.hi[2].min(n) {
                for y in b.lo[1].max(0)..b.hi[1].min(n) {
                    for x in b.lo[0].max(0)..b.hi[0].min(n) {
                        let i = ((z * n + y) * n + x) as usize;
                        occupancy[i / 64] |= 1 << (i % 64);
                    }
                }
            }
        }
        Ok(Self {
            blocks,
            table,
            goal: config.voxel(config.goal_y_m),
            occupancy: Arc::new(occupancy),
            prefix: Arc::default(),
            config: config.clone(),
            spec,
            layout,
            state: None,
        })
    }

    /// This world without its goal plane and time limit: what a planner's
    /// dynamics know (the paper's reacher dynamics predict only the next
    /// position, no end of episode), so a plan that reaches the goal early
    /// is not cut short against one that dawdles.
    pub fn without_goal(&self) -> Self {
        let mut w = self.clone();
        w.goal = i32::MAX;
        w.config.max_steps = usize::MAX;
        w
    }

    /// One of the paper's configurations `A`..`D`.
    pub fn paper(config: &ReacherConfig, name: &str) -> Result<Self, Invalid> {
        let layout = ObstacleLayout::paper(name, config).ok_or_else(|| {
            Invalid(format!(
                "unknown reacher configuration `{name}` (A, B, C, D)"
            ))
        })?;
        Self::new(config, layout)
    }

    pub fn config(&self) -> &ReacherConfig {
        &self.config
    }

    /// Changes the time limit (the explorer's rollouts are capped per request).
    pub fn set_max_steps(&mut self, steps: usize) -> Result<(), Invalid> {
        let config = ReacherConfig {
            max_steps: steps,
            ..self.config.clone()
        };
        config.validate()?;
        self.config = config;
        Ok(())
    }

    pub fn layout(&self) -> &ObstacleLayout {
        &self.layout
    }

    /// The obstacle blocks in voxels (the table is everything below [`Reacher::table_voxel`]).
    pub fn blocks(&self) -> &[VoxelBox] {
        &self.blocks
    }

    pub fn table_voxel(&self) -> i32 {
        self.table
    }

    pub fn goal_voxel(&self) -> i32 {
        self.goal
    }

    /// Whether the hand cannot be at voxel `v`.
    pub fn solid(&self, v: [i32; 3]) -> bool {
        let n = self.config.side as i32;
        if v.iter().any(|&c| c < 0 || c >= n) {
            return true;
        }
        let i = ((v[2] * n + v[1]) * n + v[0]) as usize;
        self.occupancy[i / 64] >> (i % 64) & 1 == 1
    }

    /// The whole agent-centred cube around `hand` (see [`Window3d::write_whole`]).
    pub fn write_cube(&self, hand: [i32; 3], out: &mut [f32]) {
        self.config.window.write_whole(|v| self.solid(v), hand, out);
    }

    /// The share of solid voxels in each sub-region of the view around
    /// `hand` (voxels beyond the world's edges are solid, as in the view).
    pub fn write_region_shares(&self, hand: [i32; 3], out: &mut [f32]) {
        let w = &self.config.window;
        let (b, r) = (w.block as i32, (w.blocks / 2) as i32);
        let half = (w.side() / 2) as i32;
        let volume = (b * b * b) as f32;
        for (o, d) in out.iter_mut().zip(w.offsets()) {
            let lo: [i32; 3] = std::array::from_fn(|k| hand[k] - half + (d[k] + r) * b);
            *o = self.solid_in(lo, lo.map(|v| v + b)) as f32 / volume;
        }
    }

    /// Solid voxels in the box `[lo, hi)`, counting those outside the world.
    pub fn solid_in(&self, lo: [i32; 3], hi: [i32; 3]) -> u32 {
        let n = self.config.side as i32;
        let m = (n + 1) as usize;
        let prefix = self.prefix.get_or_init(|| {
            let mut p = vec![0u32; m * m * m];
            let at = |x: usize, y: usize, z: usize| (z * m + y) * m + x;
            for z in 1..m {
                for y in 1..m {
                    for x in 1..m {
                        let v = u32::from(self.solid([x as i32 - 1, y as i32 - 1, z as i32 - 1]));
                        p[at(x, y, z)] =
                            v + p[at(x - 1, y, z)] + p[at(x, y - 1, z)] + p[at(x, y, z - 1)]
                                - p[at(x - 1, y - 1, z)]
                                - p[at(x - 1, y, z - 1)]
                                - p[at(x, y - 1, z - 1)]
                                + p[at(x - 1, y - 1, z - 1)];
                    }
                }
            }
            p
        });
        let (cl, ch) = (
            lo.map(|v| v.clamp(0, n) as usize),
            hi.map(|v| v.clamp(0, n) as usize),
        );
        let get = |x: usize, y: usize, z: usize| i64::from(prefix[(z * m + y) * m + x]);
        let inside = get(ch[0], ch[1], ch[2])
            - get(cl[0], ch[1], ch[2])
            - get(ch[0], cl[1], ch[2])
            - get(ch[0], ch[1], cl[2])
            + get(cl[0], cl[1], ch[2])
            + get(cl[0], ch[1], cl[2])
            + get(ch[0], cl[1], cl[2])
            - get(cl[0], cl[1], cl[2]);
        let volume = |a: [usize; 3], b: [usize; 3]| {
            (0..3)
                .map(|k| b[k].saturating_sub(a[k]) as i64)
                .product::<i64>()
        };
        let all = (0..3)
            .map(|k| i64::from((hi[k] - lo[k]).max(0)))
            .product::<i64>();
        (inside + all - volume(cl, ch)) as u32
    }

    /// Values in [`Self::write_cube`]'s output.
    pub fn cube_len(&self) -> usize {
        self.config.window.side().pow(3)
    }

    /// Where `action` takes the hand from `hand` (see the module's sliding rule).
    pub fn moved(&self, hand: [i32; 3], action: usize) -> [i32; 3] {
        let s = signs(action);
        let mut p = hand;
        for axis in [2, 0, 1] {
            for _ in 0..self.config.step_voxels {
                let mut q = p;
                q[axis] += s[axis];
                if self.solid(q) {
                    break;
                }
                p = q;
            }
        }
        p
    }

    /// The side view (y to the right, z up), [`SIDE_PX`] pixels per voxel:
    /// the table, the blocks (darker where they span more of the table's
    /// width) and the goal plane: the level's picture.
    pub fn render_side(&self) -> RgbImage {
        let n = self.config.side as i32;
        let mut img =
            RgbImage::from_pixel(n as u32 * SIDE_PX, n as u32 * SIDE_PX, Rgb([235, 242, 250]));
        for y in 0..n {
            for z in 0..n {
                let colour = if z < self.table {
                    Some(Rgb([150, 110, 70]))
                } else {
                    let width: i32 = self
                        .blocks
                        .iter()
                        .filter(|b| b.contains([b.lo[0], y, z]))
                        .map(|b| b.hi[0] - b.lo[0])
                        .sum();
                    (width > 0).then(|| {
                        let share = (width as f32 / n as f32).min(1.0);
                        let v = (190.0 - 110.0 * share) as u8;
                        Rgb([v, v, (v as f32 * 1.1).min(255.0) as u8])
                    })
                };
                if let Some(c) = colour {
                    side_pixel(&mut img, n, y, z, c);
                } else if y == self.goal {
                    side_pixel(&mut img, n, y, z, Rgb([0, 158, 115]));
                }
            }
        }
        img
    }

    /// The centre of voxel column `(y, z)` of `hand` in the side view, pixels.
    pub fn side_point(&self, hand: [i32; 3]) -> [f32; 2] {
        let (n, px) = (self.config.side as f32, SIDE_PX as f32);
        [
            (hand[1] as f32 + 0.5) * px,
            (n - 1.0 - hand[2] as f32 + 0.5) * px,
        ]
    }

    fn check_state(&self, s: &ReacherState) -> Result<(), EnvError> {
        let hand = s.hand.map(i32::from);
        if self.solid(hand) || self.solid(s.start.map(i32::from)) {
            return Err(EnvError::ForeignState(format!(
                "the hand at {:?} (start {:?}) is inside a solid voxel of this layout",
                s.hand, s.start
            )));
        }
        Ok(())
    }
}

impl Env for Reacher {
    type State = ReacherState;

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> (Observation, Info) {
        let mut rng = seed::rng(seed);
        let b = start_box(&self.config);
        let mut start: [i32; 3] = std::array::from_fn(|k| rng.random_range(b.lo[k]..b.hi[k]));
        if self.config.start_spread_m > 0.0 {
            let spread = self.config.voxel(self.config.start_spread_m);
            let mut moved = start;
            moved[1] += rng.random_range(0..=spread);
            while self.solid(moved) && moved[2] + 1 < self.config.side as i32 {
                moved[2] += 1;
            }
            // The start box itself is clear of blocks (checked with the layout).
            if !self.solid(moved) {
                start = moved;
            }
        }
        let start = start.map(|c| c as i16);
        let state = ReacherState {
            hand: start,
            start,
            moves: [[0; 3]; 3],
            step: 0,
        };
        let out = (self.observe(&state), self.info(&state));
        self.state = Some(state);
        out
    }

    fn advance(&mut self, action: usize) -> Result<Outcome, EnvError> {
        let state = crate::ready_to_advance(self, action)?;
        let from = state.hand.map(i32::from);
        let to = self.moved(from, action);
        let state = self.state.as_mut().ok_or(EnvError::NotReset)?;
        state.hand = to.map(|c| c as i16);
        state.moves = [
            std::array::from_fn(|k| (to[k] - from[k]) as i8),
            state.moves[0],
            state.moves[1],
        ];
        state.step += 1;
        let state = state.clone();
        let (terminated, truncated) = self.status(&state);
        Ok(Outcome {
            reward: (to[1] - from[1]) as f32 * self.config.voxel_m,
            terminated,
            truncated: truncated && !terminated,
        })
    }

    fn state(&self) -> Option<&ReacherState> {
        self.state.as_ref()
    }

    fn set_state(&mut self, state: &ReacherState) -> Result<(), EnvError> {
        self.check_state(state)?;
        self.state = Some(state.clone());
        Ok(())
    }

    /// The agent-centred cube (`[z][y][x]`, 1 for solid): the voxels the
    /// scorer and the dynamics see. The whole world is [`Reacher::blocks`].
    fn observe(&self, state: &ReacherState) -> Observation {
        let whole = Window3d {
            blocks: 1,
            block: self.config.window.side(),
            skip_centre: false,
        };
        let mut data = vec![0.0; whole.region_dim()];
        whole.write(|v| self.solid(v), state.hand.map(i32::from), &mut data);
        Observation {
            shape: self.spec.observation_shape.clone(),
            data,
        }
    }

    fn info(&self, state: &ReacherState) -> Info {
        let mut info = Info::new();
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            info.insert(axis.into(), state.hand[k].into());
        }
        info.insert("step".into(), state.step.into());
        let progress = f32::from(state.hand[1] - state.start[1]) * self.config.voxel_m;
        info.insert("progress_m".into(), f64::from(progress).into());
        info
    }

    fn agent_position(&self, state: &ReacherState) -> AgentPosition {
        AgentPosition {
            x: state.hand[0].into(),
            y: state.hand[1].into(),
            z: state.hand[2].into(),
        }
    }

    fn status(&self, state: &ReacherState) -> (bool, bool) {
        (
            i32::from(state.hand[1]) >= self.goal,
            state.step as usize >= self.config.max_steps,
        )
    }

    /// The side view ([`Reacher::render_side`]) with the hand.
    fn render_state(&self, state: &ReacherState) -> RgbImage {
        let mut img = self.render_side();
        let n = self.config.side as i32;
        let [_, hy, hz] = state.hand.map(i32::from);
        for dy in -1..=1 {
            for dz in -1..=1 {
                if (0..n).contains(&(hy + dy)) && (0..n).contains(&(hz + dz)) {
                    side_pixel(&mut img, n, hy + dy, hz + dz, Rgb([213, 94, 0]));
                }
            }
        }
        img
    }
}

/// Paints voxel column `(y, z)` of a side view.
fn side_pixel(img: &mut RgbImage, n: i32, y: i32, z: i32, c: Rgb<u8>) {
    for dy in 0..SIDE_PX {
        for dz in 0..SIDE_PX {
            img.put_pixel(
                y as u32 * SIDE_PX + dy,
                (n - 1 - z) as u32 * SIDE_PX + dz,
                c,
            );
        }
    }
}

impl ContingentView for Reacher {
    fn view_shape(&self) -> ViewShape {
        let w = &self.config.window;
        ViewShape {
            regions: w.regions(),
            region_dim: w.region_dim(),
        }
    }

    fn write_view(&self, state: &ReacherState, out: &mut [f32]) {
        self.config
            .window
            .write(|v| self.solid(v), state.hand.map(i32::from), out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conformance;

    fn world(name: &str) -> Reacher {
        Reacher::paper(&ReacherConfig::default(), name).expect("a paper configuration")
    }

    #[test]
    fn passes_the_conformance_check() {
        conformance::check(|| world("A"), &[0, 1, 7]).expect("reacher conforms");
    }

    /// The box counts from prefix sums agree with the view's voxels,
    /// at the table, at a block and beyond the world's edge.
    #[test]
    fn region_shares_count_the_views_solid_voxels() {
        let w = world("C");
        let shape = w.view_shape();
        let mut view = vec![0.0; shape.len()];
        let mut shares = vec![0.0; shape.regions];
        for hand in [[100, 28, 41], [3, 80, 50], [197, 60, 45], [100, 10, 190]] {
            let state = ReacherState {
                hand: hand.map(|v| v as i16),
                start: hand.map(|v| v as i16),
                moves: [[0; 3]; 3],
                step: 0,
            };
            w.write_view(&state, &mut view);
            w.write_region_shares(hand, &mut shares);
            for (r, chunk) in view.chunks(shape.region_dim).enumerate() {
                let want = chunk.iter().sum::<f32>() / shape.region_dim as f32;
                assert!(
                    (shares[r] - want).abs() < 1e-6,
                    "{hand:?} region {r}: {} vs {want}",
                    shares[r]
                );
            }
        }
    }

    #[test]
    fn the_configurations_have_the_papers_heights() {
        for (name, heights) in CONFIGS {
            let w = world(name);
            assert_eq!(w.blocks().len(), 3);
            for (b, h) in w.blocks().iter().zip(heights) {
                assert_eq!(b.hi[2] - b.lo[2], (h * 100.0).round() as i32, "{name}");
                assert_eq!((b.lo[0], b.hi[0]), (0, 200), "across the whole table");
                assert_eq!(b.lo[2], 40, "standing on the table");
            }
        }
        assert!(Reacher::paper(&ReacherConfig::default(), "E").is_err());
    }

    /// Spread starts cover the table up to the spread, are never inside a
    /// block (those over a block stand on it), and are the plain starts of
    /// the same seeds moved forward (the seeds' first draws unchanged).
    #[test]
    fn spread_starts_cover_the_table_and_stand_on_blocks() {
        let spread = ReacherConfig {
            start_spread_m: 0.75,
            ..Default::default()
        };
        let mut w = Reacher::paper(&spread, "C").expect("C");
        let mut plain = world("C");
        let (mut on_block, mut max_y) = (0, 0);
        for seed in 0..400 {
            w.reset(seed);
            plain.reset(seed);
            let (s, p) = (w.state().expect("reset"), plain.state().expect("reset"));
            let hand = s.hand.map(i32::from);
            assert!(!w.solid(hand), "start {hand:?} inside a solid voxel");
            assert_eq!((s.hand[0], s.hand[1] >= p.hand[1]), (p.hand[0], true));
            assert!(s.hand[1] <= p.hand[1] + 75);
            // Starts are above the table (z >= 42), so solid just below is a block.
            on_block += usize::from(w.solid([hand[0], hand[1], hand[2] - 1]));
            max_y = max_y.max(s.hand[1]);
        }
        assert!(max_y >= 80, "starts reach y = {max_y} of up to 85");
        assert!(on_block > 0, "some starts stand on a block");
    }

    #[test]
    fn an_unobstructed_run_takes_ninety_steps() {
        let cfg = ReacherConfig {
            start_jitter: [0, 0, 0],
            ..Default::default()
        };
        let empty = ObstacleLayout {
            name: "empty".into(),
            blocks: vec![],
        };
        let mut w = Reacher::new(&cfg, empty).expect("valid");
        w.reset(3);
        let (mut steps, mut total) = (0, 0.0);
        loop {
            // Forward, zig-zagging on x and z so the hand stays near its height.
            let a = if steps % 2 == 0 { 7 } else { 2 };
            let out = w.advance(a).expect("in episode");
            steps += 1;
            total += out.reward;
            if out.done() {
                assert!(out.terminated && !out.truncated);
                break;
            }
        }
        assert_eq!(steps, 90);
        assert!((total - 0.9).abs() < 1e-4, "progress {total}");
    }

    #[test]
    fn a_blocked_move_never_enters_a_solid_voxel_and_slides() {
        let w = world("C");
        // Against the first block's face, low: forward and up climbs but does not advance.
        let face = [100, 29, 42];
        assert!(w.solid([100, 30, 42]) && !w.solid(face));
        assert_eq!(
            w.moved(face, 7),
            [101, 29, 43],
            "x and z move, y is blocked"
        );
        // Just above the block's top (z = 52 for 12 cm on a table at 40), forward passes.
        assert_eq!(w.moved([100, 29, 51], 7), [101, 30, 52]);
        // Down onto the table stops at its top; the cube's walls stop the hand too.
        assert_eq!(w.moved([100, 20, 40], 0), [99, 19, 40]);
        assert_eq!(w.moved([0, 20, 199], 7 - 1), [0, 21, 199]);
        // A long random walk in every configuration never stands in a solid voxel.
        for (name, _) in CONFIGS {
            let mut w = world(name);
            w.reset(11);
            let mut rng = seed::rng(5);
            for _ in 0..3000 {
                let s = w.state().expect("reset").clone();
                if w.status(&s).0 || w.status(&s).1 {
                    w.reset(rng.random());
                    continue;
                }
                w.advance(rng.random_range(0..8)).expect("in episode");
                let hand = w.state().expect("reset").hand.map(i32::from);
                assert!(!w.solid(hand), "{name}: the hand entered {hand:?}");
            }
        }
    }

    #[test]
    fn the_view_is_cut_around_the_hand_and_solid_beyond_the_cube() {
        let w = world("A");
        assert_eq!(
            w.view_shape(),
            ViewShape {
                regions: 26,
                region_dim: 125
            }
        );
        let win = w.config().window;
        let mut s = ReacherState {
            hand: [100, 25, 41],
            start: [100, 10, 42],
            moves: [[0; 3]; 3],
            step: 0,
        };
        let view = w.view(&s);
        let region = |o: [i32; 3]| {
            let r = win.region_at(o).expect("a region");
            &view[r * 125..(r + 1) * 125]
        };
        // Below: the table fills the lower sub-regions; ahead: the block at y = 30..35.
        assert!(
            region([0, 0, -1]).iter().all(|&v| v == 1.0),
            "the table below"
        );
        let ahead = region([0, 1, 0]);
        // That region spans y = 28..33 and z = 39..44: the block from y = 30
        // (5 cm high from z = 40), the table below z = 40.
        let at = |x: usize, y: usize, z: usize| ahead[(z * 5 + y) * 5 + x];
        assert_eq!((at(2, 1, 2), at(2, 2, 2), at(2, 2, 0)), (0.0, 1.0, 1.0));
        assert_eq!(w.observe(&s).data.len(), 15 * 15 * 15);
        // At the cube's corner everything outside reads solid.
        s.hand = [0, 27, 199];
        let view = w.view(&s);
        let r = win.region_at([-1, 0, 1]).expect("a region");
        assert!(view[r * 125..(r + 1) * 125].iter().all(|&v| v == 1.0));
        assert!(
            w.clone()
                .set_state(&ReacherState {
                    hand: [100, 31, 41],
                    ..s
                })
                .is_err()
        );
    }

    #[test]
    fn bad_layouts_get_precise_problems() {
        let cfg = ReacherConfig::default();
        let at = |text: &str| {
            parse_layout(text, &cfg)
                .expect_err("a bad layout")
                .into_iter()
                .map(|p| p.at)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            at("{\"name\": \"x\",\n \"blocks\": [}"),
            vec!["line 2, column 13"]
        );
        assert_eq!(at(r#"{"name": "x", "blocks": [], "extra": 1}"#).len(), 1);
        let bad = r#"{"name": "x", "blocks": [
            {"min": [0, 0.3, 0.4], "max": [2, 0.35, 0.5]},
            {"min": [0, 0.3, 0.4], "max": [2.5, 0.35, 0.5]},
            {"min": [0, 0.6, 0.4], "max": [2, 0.604, 0.5]},
            {"min": [0, 0.05, 0.3], "max": [2, 0.2, 0.5]}]}"#;
        assert_eq!(
            at(bad),
            vec!["blocks[1].max[0]", "blocks[2].max[1]", "blocks[3]"]
        );
        assert_eq!(at(r#"{"name": "", "blocks": []}"#), vec!["name"]);
        assert!(
            at(r#"{"name": "x", "blocks": [{"min": [0, 0, 1e999], "max": [1, 1, 1]}]}"#)[0]
                .starts_with("line 1")
        );
        let many: Vec<String> = (0..65)
            .map(|i| {
                format!(
                    r#"{{"min": [0, 1.1, {z}], "max": [2, 1.2, {z2}]}}"#,
                    z = 0.4 + i as f32 * 0.02,
                    z2 = 0.41 + i as f32 * 0.02
                )
            })
            .collect();
        assert_eq!(
            at(&format!(
                r#"{{"name": "x", "blocks": [{}]}}"#,
                many.join(",")
            )),
            vec!["blocks"]
        );
        // A configuration round-trips through the format.
        let a = ObstacleLayout::paper("A", &cfg).expect("A");
        let text = serde_json::to_string_pretty(&a).expect("json");
        assert_eq!(parse_layout(&text, &cfg), Ok(a));
    }
}
