//! Planning over a frozen frame, the appendix's MPC for the Mario-like world:
//! the current observation stays fixed while imagined rollouts move the agent
//! by the dynamics network's predicted shifts, and the sub-regions (and the
//! dynamics crop) are re-cut at each predicted position.
//!
//! Because the frame is frozen, a sub-region's scores depend only on where it
//! is cut, so each distinct crop is scored once per decision and looked up by
//! every rollout; the dynamics trunk likewise runs once per distinct position.
//! Both run on the fast inference path ([`super::net_infer`]), batched.

use crate::parallel;
use crate::plan::{Dynamics, Scorer};
use crate::platformer::net::{DynamicsCnnParams, HISTORY, SHIFT_SCALE, ScoreCnnParams};
use crate::platformer::net_infer::{FastDynamics, FastScorer, GridMaps, Scratch, padded};
use crate::rows::RowTableBuilder;
use sap_envs::MarioWorld;
use sap_envs::platformer::{Frames, OBS, RegionLayout, STACK};
use std::cell::RefCell;
use std::sync::{Arc, Mutex, PoisonError};

thread_local! {
    /// Each thread's buffers for its chunks of a shared batch.
    static SCRATCH: RefCell<(Scratch, Vec<f32>)> = RefCell::default();
}

/// A rollout's state: the agent's centre in frame pixels, what it did last,
/// and how many steps into the plan it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imagined {
    pub x: f32,
    pub y: f32,
    /// Previous actions, newest first.
    pub actions: [u8; HISTORY],
    /// Previous position shifts `(dx, dy)`, newest first.
    pub shifts: [[f32; 2]; HISTORY],
    pub step: u32,
}

impl Imagined {
    /// The agent at `(x, y)` with the given recent history, at plan step 0.
    pub fn new(x: f32, y: f32, actions: [u8; HISTORY], shifts: [[f32; 2]; HISTORY]) -> Self {
        Imagined {
            x,
            y,
            actions,
            shifts,
            step: 0,
        }
    }

    pub fn pixel(&self) -> (i32, i32) {
        (self.x.round() as i32, self.y.round() as i32)
    }
}

/// Sub-regions (about 3 us each) and dynamics crops (about 25 us each) per
/// item of a batch shared with the helper thread: long enough to amortise
/// claiming one, short enough that a late or stalled helper costs little.
const SCORER_CHUNK: usize = 24;
const TRUNK_CHUNK: usize = 3;

/// Numbers in one observation.
const FRAME: usize = STACK * OBS * OBS;

/// Copies an observation into a frozen frame of exactly `FRAME` (`STACK * OBS * OBS`) numbers,
/// keeping the frames a network reads.
pub fn freeze(frame: &mut Vec<f32>, obs: &[f32], frames: Frames) {
    let n = obs.len().min(FRAME);
    frame.clear();
    frame.extend_from_slice(&obs[..n]);
    frame.resize(FRAME, 0.0);
    frames.apply(frame);
}

/// A network run on `n` [`crate::platformer::net_infer::padded`] crops, writing its outputs;
/// shared by the two threads that split a batch.
#[derive(Clone)]
struct Network(Arc<BatchFn>);

type BatchFn = dyn Fn(&[f32], usize, &mut Scratch, &mut Vec<f32>) + Send + Sync;

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Network")
    }
}

/// Distinct crops of one frame, keyed by their top-left pixel on a dense grid.
/// Crops entirely outside the frame are all zeros, so corners are clamped to
/// the band where a crop still touches the frame: exact, and the grid stays small.
#[derive(Debug, Clone)]
struct CropTable {
    side: usize,
    lo: i32,
    span: usize,
    /// Row in `values` + 1 for each grid cell (0: not computed yet).
    slot: Vec<u32>,
    values: Vec<f32>,
    width: usize,
    /// The frame channels last with `side` zero pixels around it, so any
    /// clamped corner's crop is a copy of `side` rows.
    frame: Vec<f32>,
    /// Crops per item when a batch is shared with the helper thread.
    chunk: usize,
    net: Network,
    pending: Vec<(i32, i32)>,
    crops: Vec<f32>,
    scratch: Scratch,
    out: Vec<f32>,
}

impl CropTable {
    fn new(side: usize, width: usize, chunk: usize, net: Network) -> Self {
        let lo = -(side as i32);
        let span = OBS + side + 1;
        let framed = OBS + 2 * side;
        CropTable {
            side,
            lo,
            span,
            slot: vec![0; span * span],
            values: Vec::new(),
            width,
            frame: vec![0.0; framed * framed * STACK],
            chunk,
            net,
            pending: Vec::new(),
            crops: Vec::new(),
            scratch: Default::default(),
            out: Vec::new(),
        }
    }

    /// Takes a new frozen frame (`[STACK, OBS, OBS]`) and forgets the old one's values.
    fn set_frame(&mut self, obs: &[f32]) {
        self.slot.fill(0);
        self.values.clear();
        let framed = OBS + 2 * self.side;
        let plane = OBS * OBS;
        for y in 0..OBS {
            let row =
                &mut self.frame[((y + self.side) * framed + self.side) * STACK..][..OBS * STACK];
            for (x, px) in row.chunks_mut(STACK).enumerate() {
                for (c, v) in px.iter_mut().enumerate() {
                    *v = obs[c * plane + y * OBS + x];
                }
            }
        }
    }

    fn clamp(&self, (x, y): (i32, i32)) -> (i32, i32) {
        let hi = OBS as i32;
        (x.clamp(self.lo, hi), y.clamp(self.lo, hi))
    }

    fn cell(&self, q: (i32, i32)) -> usize {
        let (x, y) = self.clamp(q);
        (y - self.lo) as usize * self.span + (x - self.lo) as usize
    }

    /// The crop at (clamped) corner `q`, laid out as the fast networks'
    /// padded input: zeros above and left, channels last.
    fn crop_padded(&self, q: (i32, i32), dst: &mut [f32]) {
        let (side, framed) = (self.side, OBS + 2 * self.side);
        let p = padded(side);
        let (x, y) = self.clamp(q);
        let (fx, fy) = ((x - self.lo) as usize, (y - self.lo) as usize);
        for (py, row) in dst.chunks_mut(p * STACK).enumerate() {
            if py == 0 || py > side {
                row.fill(0.0);
                continue;
            }
            let (head, rest) = row.split_at_mut(STACK);
            head.fill(0.0);
            let (body, tail) = rest.split_at_mut(side * STACK);
            let at = ((fy + py - 1) * framed + fx) * STACK;
            body.copy_from_slice(&self.frame[at..at + side * STACK]);
            tail.fill(0.0);
        }
    }

    /// Computes every corner not computed yet, as one batch (split over two
    /// threads when large enough).
    fn ensure(&mut self, corners: impl Iterator<Item = (i32, i32)>) {
        self.pending.clear();
        let first = (self.values.len() / self.width) as u32;
        for q in corners {
            let c = self.cell(q);
            if self.slot[c] == 0 {
                self.slot[c] = first + self.pending.len() as u32 + 1;
                self.pending.push(q);
            }
        }
        let n = self.pending.len();
        if n == 0 {
            return;
        }
        let len = padded(self.side).pow(2) * STACK;
        let mut crops = std::mem::take(&mut self.crops);
        crops.resize(n * len, 0.0);
        for (&q, dst) in self.pending.iter().zip(crops.chunks_mut(len)) {
            self.crop_padded(q, dst);
        }
        let (width, chunk) = (self.width, self.chunk);
        if n <= chunk {
            (self.net.0)(&crops, n, &mut self.scratch, &mut self.out);
            self.values.extend_from_slice(&self.out);
            self.crops = crops;
            return;
        }
        // Shared with the helper thread, a chunk of crops at a time.
        let crops = Arc::new(crops);
        let out = Arc::new(Mutex::new(vec![0.0; n * width]));
        let (net, input, output) = (self.net.clone(), crops.clone(), out.clone());
        parallel::for_each(
            n.div_ceil(chunk),
            Arc::new(move |i| {
                let (from, to) = (i * chunk, ((i + 1) * chunk).min(n));
                SCRATCH.with_borrow_mut(|(s, buf)| {
                    (net.0)(&input[from * len..to * len], to - from, s, buf);
                    let mut output = output.lock().unwrap_or_else(PoisonError::into_inner);
                    output[from * width..to * width].copy_from_slice(buf);
                });
            }),
        );
        self.values
            .extend_from_slice(&out.lock().unwrap_or_else(PoisonError::into_inner));
        self.crops = Arc::try_unwrap(crops).unwrap_or_default();
    }

    /// Takes the values of every corner of the grid: `rows[cell]` indexes `values`.
    fn fill(&mut self, rows: &[u32], values: Vec<f32>) {
        for (s, &r) in self.slot.iter_mut().zip(rows) {
            *s = r + 1;
        }
        self.values = values;
    }

    /// Which corners of the grid cut identical crops out of `obs`: per cell
    /// (row-major) the id of its crop's content, and the first cell of each id.
    /// Frames repeat a lot (sky, ground, pipes; about 3 crops in 10 are
    /// distinct on a typical one), so scoring each distinct crop once is exact
    /// and saves most of the work. Built bottom-up, each level comparing the
    /// previous one's ids exactly: pixels, then runs of `side` pixels in a
    /// row, then columns of `side` runs.
    fn distinct(&self, obs: &[f32]) -> (Vec<u32>, Vec<u32>) {
        let (lo, span, side) = (self.lo, self.span, self.side);
        let extent = span + side - 1;
        let plane = OBS * OBS;
        let mut pixels = RowTableBuilder::<f32>::new(STACK);
        let mut pixel_ids = Vec::with_capacity(extent * extent);
        let mut px = [0.0; STACK];
        for y in 0..extent as i32 {
            for x in 0..extent as i32 {
                let (fy, fx) = (lo + y, lo + x);
                let inside = (0..OBS as i32).contains(&fy) && (0..OBS as i32).contains(&fx);
                for (c, v) in px.iter_mut().enumerate() {
                    *v = if inside {
                        obs[c * plane + fy as usize * OBS + fx as usize]
                    } else {
                        0.0
                    };
                }
                pixel_ids.push(pixels.push(&px));
            }
        }
        let mut runs = RowTableBuilder::<u32>::new(side);
        let mut run_ids = Vec::with_capacity(extent * span);
        for y in 0..extent {
            for x in 0..span {
                run_ids.push(runs.push(&pixel_ids[y * extent + x..][..side]));
            }
        }
        let mut crops = RowTableBuilder::<u32>::new(side);
        let (mut ids, mut first) = (Vec::with_capacity(span * span), Vec::new());
        let mut column = vec![0; side];
        for y in 0..span {
            for x in 0..span {
                for (i, r) in column.iter_mut().enumerate() {
                    *r = run_ids[(y + i) * span + x];
                }
                let id = crops.push(&column);
                if id as usize == first.len() {
                    first.push((y * span + x) as u32);
                }
                ids.push(id);
            }
        }
        (ids, first)
    }

    fn get(&self, q: (i32, i32)) -> &[f32] {
        let row = self.slot[self.cell(q)] as usize - 1;
        &self.values[row * self.width..(row + 1) * self.width]
    }
}

/// Up to eight crop corners, without allocating (the planner's hot path).
#[derive(Debug, Clone, Copy)]
struct Corners([(i32, i32); 8], usize);

impl std::ops::Deref for Corners {
    type Target = [(i32, i32)];
    fn deref(&self) -> &[(i32, i32)] {
        &self.0[..self.1]
    }
}

/// SAP's learned scores on a frozen observation (or an ensemble's mean).
#[derive(Debug, Clone)]
pub struct FrozenScorer {
    nets: Vec<Arc<FastScorer>>,
    positions: usize,
    side: usize,
    frames: Frames,
    layout: RegionLayout,
    obs: Vec<f32>,
    table: CropTable,
    /// A sub-region whose score is left out of every sum (the region probe).
    dropped: Option<usize>,
}

impl FrozenScorer {
    pub fn new(params: &ScoreCnnParams) -> Self {
        Self::mean_of(std::slice::from_ref(params))
    }

    /// The mean of several scorers of one shape and view (validated by the
    /// caller, [`super::net::ScoreEnsemble::validate`]); one scores as itself.
    pub fn mean_of(members: &[ScoreCnnParams]) -> Self {
        let params = &members[0];
        let nets: Vec<Arc<FastScorer>> = members
            .iter()
            .map(|p| Arc::new(FastScorer::new(p)))
            .collect();
        let width = nets[0].outputs();
        let side = params.config.side;
        let shared = nets.clone();
        let run = Network(Arc::new(move |c, n, s, out| {
            shared[0].forward_padded(c, n, s, out);
            if shared.len() > 1 {
                let mut each = Vec::new();
                for net in &shared[1..] {
                    net.forward_padded(c, n, s, &mut each);
                    add(out, &each);
                }
                mean(out, shared.len());
            }
        }));
        FrozenScorer {
            nets,
            positions: params.config.positions,
            side,
            frames: params.config.frames,
            layout: params.config.layout,
            obs: vec![0.0; FRAME],
            table: CropTable::new(side, width, SCORER_CHUNK, run),
            dropped: None,
        }
    }

    /// Leaves sub-region `region`'s score out of every step's sum (`None`:
    /// all of them in), so a planner can be asked what it would do without it.
    pub fn drop_region(&mut self, region: Option<usize>) {
        self.dropped = region;
    }

    /// Sub-regions a step's score sums.
    pub fn positions(&self) -> usize {
        self.positions
    }

    /// The crops scored for an agent centred at `(x, y)`: the eight
    /// sub-regions, or (a net with one position, the no-spatial ablation)
    /// the whole square around the agent.
    fn corners(&self, x: i32, y: i32) -> Corners {
        if self.positions == 1 {
            let h = self.side as i32 / 2;
            let mut c = [(0, 0); 8];
            c[0] = (x - h, y - h);
            Corners(c, 1)
        } else {
            Corners(self.layout.corners(x, y), 8)
        }
    }

    /// Freezes a new observation (`[4, 84, 84]`; a shorter slice reads as
    /// zeros beyond its end); forgets the old one's scores.
    pub fn set_frame(&mut self, obs: &[f32]) {
        freeze(&mut self.obs, obs, self.frames);
        self.table.set_frame(&self.obs);
    }

    /// Where this scorer's sub-regions sit.
    pub fn layout(&self) -> RegionLayout {
        self.layout
    }

    /// Side of a sub-region, observation pixels.
    pub fn side(&self) -> usize {
        self.side
    }

    fn ensure(&mut self, centres: impl Iterator<Item = (i32, i32)>) {
        let corners: Vec<(i32, i32)> = centres
            .flat_map(|(x, y)| {
                let c = self.corners(x, y);
                (0..c.1).map(move |i| c.0[i])
            })
            .collect();
        self.table.ensure(corners.into_iter());
    }

    /// The step score of `action` with the agent centred at pixel `(x, y)`:
    /// the sum over the eight sub-regions of their score for this action and position.
    fn step_score(&self, (x, y): (i32, i32), action: usize) -> f32 {
        self.corners(x, y)
            .iter()
            .enumerate()
            .filter(|&(l, _)| Some(l) != self.dropped)
            .map(|(l, &q)| self.table.get(q)[action * self.positions + l])
            .sum()
    }

    /// The eight sub-region scores per action at `(x, y)`: `[action][region]`.
    pub fn region_scores(&mut self, x: i32, y: i32, actions: usize) -> Vec<Vec<f32>> {
        self.ensure(std::iter::once((x, y)));
        let corners = self.corners(x, y);
        (0..actions)
            .map(|a| {
                corners
                    .iter()
                    .enumerate()
                    .map(|(l, &q)| self.table.get(q)[a * self.positions + l])
                    .collect()
            })
            .collect()
    }

    /// For every pixel of the frame as the agent's centre, the one-step score
    /// of each action: `[y][x][action]`, row-major (the paper's Fig. 3c takes
    /// the argmax; the heatmaps show one action).
    pub fn score_map(&mut self, actions: usize) -> Vec<f32> {
        if self.positions == 1 {
            let all: Vec<(i32, i32)> = (0..OBS as i32)
                .flat_map(|y| (0..OBS as i32).map(move |x| (x, y)))
                .collect();
            self.ensure(all.iter().copied());
            return all
                .iter()
                .flat_map(|&p| (0..actions).map(move |a| (p, a)))
                .map(|(p, a)| self.step_score(p, a))
                .collect();
        }
        // Every distinct crop that touches the frame, at once; which crops
        // repeat is found while the first layer runs over the frame.
        let (table, nets, obs) = (&mut self.table, &self.nets, &self.obs);
        let (lo, span) = (table.lo, table.span);
        let ((rows, cells), maps) = std::thread::scope(|s| {
            let distinct = s.spawn(|| table.distinct(obs));
            let maps: Vec<GridMaps> = nets
                .iter()
                .map(|n| n.grid_maps(obs, OBS, (lo, span)))
                .collect();
            (
                distinct
                    .join()
                    .unwrap_or_else(|e| std::panic::resume_unwind(e)),
                maps,
            )
        });
        let mut maps = maps.into_iter();
        let first = maps.next().expect("a scorer has a network");
        let mut extra = Vec::with_capacity(nets.len() - 1);
        for (net, m) in nets[1..].iter().zip(maps.by_ref()) {
            extra.push(net.score_grid(m, cells.clone()));
        }
        let mut grid = nets[0].score_grid(first, cells);
        if nets.len() > 1 {
            extra.iter().for_each(|g| add(&mut grid, g));
            mean(&mut grid, nets.len());
        }
        table.fill(&rows, grid);
        let mut out = Vec::with_capacity(OBS * OBS * actions);
        for y in 0..OBS as i32 {
            for x in 0..OBS as i32 {
                let rows = self.layout.corners(x, y).map(|q| self.table.get(q));
                out.extend((0..actions).map(|a| {
                    let col = a * self.positions;
                    rows.iter()
                        .enumerate()
                        .map(|(l, r)| r[col + l])
                        .sum::<f32>()
                }));
            }
        }
        out
    }
}

/// `acc += x`, element by element.
fn add(acc: &mut [f32], x: &[f32]) {
    for (a, v) in acc.iter_mut().zip(x) {
        *a += v;
    }
}

/// A sum of `n` members' scores as their mean.
fn mean(sum: &mut [f32], n: usize) {
    let n = n as f32;
    for v in sum {
        *v /= n;
    }
}

/// The best action at every pixel of a score map (`[y][x][action]`); ties go
/// to the lower action.
pub fn greedy_actions(map: &[f32], actions: usize) -> Vec<u8> {
    map.chunks(actions)
        .map(|s| {
            let mut best = 0;
            for (a, &v) in s.iter().enumerate() {
                if v > s[best] {
                    best = a;
                }
            }
            best as u8
        })
        .collect()
}

impl Scorer<Imagined> for FrozenScorer {
    fn score(&mut self, states: &[Imagined], actions: &[usize], out: &mut [f32]) {
        self.ensure(states.iter().map(Imagined::pixel));
        for ((s, &a), o) in states.iter().zip(actions).zip(out.iter_mut()) {
            *o = self.step_score(s.pixel(), a);
        }
    }
}

/// The learned dynamics on a frozen observation.
#[derive(Debug, Clone)]
pub struct FrozenDynamics {
    net: Arc<FastDynamics>,
    frames: Frames,
    /// The crop side the network was trained on (`[dynamics] side`).
    side: usize,
    obs: Vec<f32>,
    trunks: CropTable,
    codes: Vec<u32>,
    steps: Vec<u32>,
    shifts: Vec<f32>,
    scratch: Scratch,
    outs: [Vec<f32>; 2],
}

impl FrozenDynamics {
    pub fn new(params: &DynamicsCnnParams) -> Self {
        let net = Arc::new(FastDynamics::new(params));
        let width = net.hidden_len();
        let shared = net.clone();
        // Per distinct crop: the trunk, pooled, and its part of the hidden layer.
        let run = Network(Arc::new(move |c, n, s: &mut Scratch, out| {
            let mut pooled = std::mem::take(&mut s[3]);
            shared.trunk_padded(c, n, s, &mut pooled);
            shared.trunk_hidden(&pooled, n, out);
            s[3] = pooled;
        }));
        FrozenDynamics {
            net,
            frames: params.config.frames,
            side: params.config.side,
            obs: vec![0.0; FRAME],
            trunks: CropTable::new(params.config.side, width, TRUNK_CHUNK, run),
            codes: Vec::new(),
            steps: Vec::new(),
            shifts: Vec::new(),
            scratch: Default::default(),
            outs: Default::default(),
        }
    }

    /// As [`FrozenScorer::set_frame`].
    pub fn set_frame(&mut self, obs: &[f32]) {
        freeze(&mut self.obs, obs, self.frames);
        self.trunks.set_frame(&self.obs);
    }

    /// Where the crop this network reads at `pixel` starts.
    pub fn corner(&self, pixel: (i32, i32)) -> (i32, i32) {
        crop_corner(self.side, pixel)
    }
}

/// The top-left corner of the `side x side` dynamics crop centred on `pixel`:
/// training cuts its crops here and planning reads them back here.
pub fn crop_corner(side: usize, (x, y): (i32, i32)) -> (i32, i32) {
    let half = side as i32 / 2;
    (x - half, y - half)
}

/// The dynamics network's history inputs for one rollout taking `action`.
pub fn history_inputs(
    s: &Imagined,
    action: usize,
    actions: usize,
    horizon: usize,
    one_hot: &mut [f32],
    shifts: &mut [f32],
    step: &mut [f32],
) {
    one_hot.fill(0.0);
    one_hot[action.min(actions - 1)] = 1.0;
    for (k, &a) in s.actions.iter().enumerate() {
        one_hot[(k + 1) * actions + usize::from(a).min(actions - 1)] = 1.0;
    }
    for (k, d) in s.shifts.iter().enumerate() {
        shifts[2 * k] = d[0] / SHIFT_SCALE;
        shifts[2 * k + 1] = d[1] / SHIFT_SCALE;
    }
    step.fill(0.0);
    step[(s.step as usize).min(horizon - 1)] = 1.0;
}

/// Moves each rollout by its predicted shift (network units) and pushes the
/// action and shift into its history; pairs it with its done probability.
pub fn advance(
    states: &[Imagined],
    actions: &[usize],
    shifts: &[f32],
    done_logits: &[f32],
) -> Vec<(Imagined, f32)> {
    states
        .iter()
        .zip(actions)
        .enumerate()
        .map(|(i, (s, &a))| {
            let d = [
                shifts.get(2 * i).copied().unwrap_or(0.0) * SHIFT_SCALE,
                shifts.get(2 * i + 1).copied().unwrap_or(0.0) * SHIFT_SCALE,
            ];
            let logit = done_logits.get(i).copied().unwrap_or(0.0);
            let mut next = *s;
            next.x += d[0];
            next.y += d[1];
            next.actions.rotate_right(1);
            next.actions[0] = a as u8;
            next.shifts.rotate_right(1);
            next.shifts[0] = d;
            next.step += 1;
            (next, 1.0 / (1.0 + (-logit).exp()))
        })
        .collect()
}

impl Dynamics<Imagined> for FrozenDynamics {
    fn predict(&mut self, states: &[Imagined], actions: &[usize]) -> Vec<(Imagined, f32)> {
        let side = self.side;
        self.trunks
            .ensure(states.iter().map(|s| crop_corner(side, s.pixel())));
        let net = &self.net;
        let ns = 2 * HISTORY;
        let (codes, steps, shifts) = (&mut self.codes, &mut self.steps, &mut self.shifts);
        codes.clear();
        steps.clear();
        shifts.clear();
        let mut trunks = Vec::with_capacity(states.len());
        for (s, &a) in states.iter().zip(actions) {
            trunks.push(self.trunks.get(crop_corner(side, s.pixel())));
            let history = s.actions.iter().map(|&h| usize::from(h));
            codes.push(net.action_code(std::iter::once(a).chain(history)));
            steps.push(s.step);
            shifts.extend(s.shifts.iter().flat_map(|d| d.map(|v| v / SHIFT_SCALE)));
        }
        debug_assert_eq!(shifts.len(), states.len() * ns);
        let [shift_out, done_out] = &mut self.outs;
        let scratch = &mut self.scratch;
        net.heads_split(&trunks, codes, steps, shifts, scratch, shift_out, done_out);
        advance(states, actions, shift_out, done_out)
    }
}

/// The recent history of the real agent that the dynamics model reads.
#[derive(Debug, Clone)]
pub(crate) struct History<E: MarioWorld> {
    actions: [u8; HISTORY],
    shifts: [[f32; 2]; HISTORY],
    last: Option<E::State>,
}

impl<E: MarioWorld> Default for History<E> {
    fn default() -> Self {
        Self {
            actions: [0; HISTORY],
            shifts: [[0.0; 2]; HISTORY],
            last: None,
        }
    }
}

impl<E: MarioWorld> History<E> {
    /// Brings the history up to `state` (a new episode when its step is 0 or
    /// does not follow the last one seen).
    fn observe(&mut self, state: &E::State) {
        match &self.last {
            Some(last) if E::step_count(state) == E::step_count(last) + 1 => {
                let d = E::frame_shift(last, state);
                self.actions.rotate_right(1);
                self.actions[0] = E::last_action(state) as u8;
                self.shifts.rotate_right(1);
                self.shifts[0] = d;
            }
            _ => {
                self.actions = [0; HISTORY];
                self.shifts = [[0.0; 2]; HISTORY];
            }
        }
        self.last = Some(state.clone());
    }

    /// Brings the history up to `state` and returns the imagined agent
    /// there: where plans over `state`'s frozen frame start.
    pub(crate) fn start(&mut self, env: &E, state: &E::State) -> Imagined {
        self.observe(state);
        let (x, y) = env.obs_position(state);
        Imagined::new(x as f32, y as f32, self.actions, self.shifts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::net::ScoreCnnConfig;
    use rand::Rng as _;

    /// Sky with a few objects, as in a real frame: many crops repeat.
    fn sky_frame() -> Vec<f32> {
        let mut rng = sap_envs::seed::rng(3);
        let tiles: Vec<f32> = (0..21 * 21)
            .map(|_| {
                if rng.random_bool(0.1) {
                    rng.random_range(0.0..1.0)
                } else {
                    0.4
                }
            })
            .collect();
        (0..STACK * OBS * OBS)
            .map(|i| tiles[(i / OBS % OBS / 4) * 21 + i % OBS / 4])
            .collect()
    }

    #[test]
    fn the_score_map_equals_each_positions_scores_on_a_frame_that_repeats() {
        let obs = sky_frame();
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 5);
        let mut frozen = FrozenScorer::new(&p);
        frozen.set_frame(&obs);
        let (rows, first) = frozen.table.distinct(&obs);
        assert!(
            4 * first.len() < 3 * rows.len(),
            "{} of {}",
            first.len(),
            rows.len()
        );
        let map = frozen.score_map(5);
        let mut each = FrozenScorer::new(&p);
        each.set_frame(&obs);
        for y in (0..OBS as i32).step_by(3) {
            for x in 0..OBS as i32 {
                let scores = each.region_scores(x, y, 5);
                for (a, s) in scores.iter().enumerate() {
                    let want: f32 = s.iter().sum();
                    let got = map[(y as usize * OBS + x as usize) * 5 + a];
                    assert!(
                        (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                        "({x},{y}) a{a}"
                    );
                }
            }
        }
    }

    #[test]
    fn an_ensemble_scores_the_mean_of_its_members() {
        let obs = sky_frame();
        let members: Vec<ScoreCnnParams> = (0..3)
            .map(|k| ScoreCnnParams::init(&ScoreCnnConfig::default(), 10 + k))
            .collect();
        let mut mean = FrozenScorer::mean_of(&members);
        mean.set_frame(&obs);
        let map = mean.score_map(5);
        let mut each: Vec<FrozenScorer> = members.iter().map(FrozenScorer::new).collect();
        let maps: Vec<Vec<f32>> = each
            .iter_mut()
            .map(|s| {
                s.set_frame(&obs);
                s.score_map(5)
            })
            .collect();
        let close = |got: f32, want: f32| (got - want).abs() <= 1e-5 * want.abs().max(1.0);
        for (i, &got) in map.iter().enumerate() {
            let want = maps.iter().map(|m| m[i]).sum::<f32>() / 3.0;
            assert!(close(got, want), "map {i}: {got} vs {want}");
        }
        let mut spread = 0.0f32;
        for (x, y) in [(10, 40), (42, 42), (70, 12)] {
            let got = mean.region_scores(x, y, 5);
            let all: Vec<_> = each.iter_mut().map(|s| s.region_scores(x, y, 5)).collect();
            for a in 0..5 {
                for l in 0..8 {
                    let want = all.iter().map(|r| r[a][l]).sum::<f32>() / 3.0;
                    assert!(close(got[a][l], want), "({x},{y}) a{a} l{l}");
                    spread = spread.max((all[0][a][l] - all[1][a][l]).abs());
                }
            }
        }
        assert!(spread > 1e-3, "the members score alike: {spread}");
        // One member scores as itself, to the bit.
        let mut one = FrozenScorer::mean_of(&members[..1]);
        one.set_frame(&obs);
        assert_eq!(one.score_map(5), maps[0]);
    }
}
