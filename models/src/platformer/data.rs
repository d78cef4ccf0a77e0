//! Training data for the platformer's networks, cut from stored exploration
//! trajectories by the world's own observation and geometry.
//!
//! Every step's observation is rendered once from its stored step; what the
//! networks read is cut from it and kept as bytes (the frames are 8-bit gray),
//! so a full default dataset fits in memory. Steps are rendered on all cores.
//! Both Mario backends feed the same code through [`MarioSteps`].

use crate::aggregate::{AggregationData, Pad};
use crate::error::{Error, Result};
use crate::platformer::net::DynamicsCnnConfig;
use crate::platformer::net::{HISTORY, SHIFT_SCALE};
use crate::platformer::planner::{Imagined, crop_corner, history_inputs};
use crate::rows::RowTableBuilder;
use rand::Rng as _;
use sap_datasets::Trajectory;
use sap_datasets::label::{LabelConfig, label};
use sap_envs::Invalid;
use sap_envs::nes::{self, NesStep};
use sap_envs::platformer::{
    Frames, OBS, Platformer, PlatformerState, REGION_DIM, RegionLayout, STACK, crop, cut_regions,
};
use sap_envs::{Env, MarioWorld, seed};
use serde::{Deserialize, Serialize};

/// A Mario world's stored steps as the trainers read them: our engine keeps
/// whole states and re-renders them; the NES backend keeps compact records
/// ([`NesStep`]) whose observation is rebuilt from a trajectory's frames.
pub trait MarioSteps: Sync {
    type Step: Sync;
    /// The world's name in datasets, checkpoints and reports.
    const ENV: &'static str;
    fn action_count(&self) -> usize;
    /// The observation at step `j` of a trajectory's `steps`.
    fn observe(&self, steps: &[Self::Step], j: usize) -> Vec<f32>;
    fn obs_position(&self, step: &Self::Step) -> (i32, i32);
    fn frame_shift(&self, a: &Self::Step, b: &Self::Step) -> [f32; 2];
    fn x_pos(&self, step: &Self::Step) -> i32;
    /// The action applied on the step into `step` (after sticky repeats),
    /// which is what the data shows happening rather than what was asked.
    fn last_action(&self, step: &Self::Step) -> usize;
}

impl MarioSteps for Platformer {
    type Step = PlatformerState;
    const ENV: &'static str = super::ENV;

    fn action_count(&self) -> usize {
        self.spec().action_count()
    }

    fn observe(&self, steps: &[PlatformerState], j: usize) -> Vec<f32> {
        Env::observe(self, &steps[j]).data
    }

    fn obs_position(&self, step: &PlatformerState) -> (i32, i32) {
        MarioWorld::obs_position(self, step)
    }

    fn frame_shift(&self, a: &PlatformerState, b: &PlatformerState) -> [f32; 2] {
        <Platformer as MarioWorld>::frame_shift(a, b)
    }

    fn x_pos(&self, step: &PlatformerState) -> i32 {
        Platformer::x_pos(step)
    }

    fn last_action(&self, step: &PlatformerState) -> usize {
        usize::from(step.last_action)
    }
}

/// The NES backend's stored steps.
#[derive(Debug, Clone, Copy, Default)]
pub struct NesSteps;

impl MarioSteps for NesSteps {
    type Step = NesStep;
    const ENV: &'static str = super::NES_ENV;

    fn action_count(&self) -> usize {
        nes::ACTION_NAMES.len()
    }

    fn observe(&self, steps: &[NesStep], j: usize) -> Vec<f32> {
        nes::stacked_observation(steps, j)
    }

    fn obs_position(&self, step: &NesStep) -> (i32, i32) {
        step.obs_position
    }

    fn frame_shift(&self, a: &NesStep, b: &NesStep) -> [f32; 2] {
        nes::step_shift(a, b)
    }

    fn x_pos(&self, step: &NesStep) -> i32 {
        step.x_pos
    }

    fn last_action(&self, step: &NesStep) -> usize {
        usize::from(step.last_action)
    }
}

/// Side of the whole agent-centred view (the 3x3 sub-regions, centre
/// included) that the no-spatial ablation and behaviour cloning read.
pub const WHOLE: usize = 36;
/// Numbers in the whole view: four stacked frames of `WHOLE x WHOLE`.
pub const WHOLE_DIM: usize = sap_envs::platformer::STACK * WHOLE * WHOLE;

/// What the scorers (SAP and its no-spatial ablation) read of each step
/// (`[view]`), where the paper's text and the authors' code differ; the
/// trained net records it, so planning and the explorer read the same. The
/// default is the authors' view, which measured better here
/// (docs/research-log.md); [`ViewConfig::PAPER`] is the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewConfig {
    /// `"stack"`: the paper's four stacked frames; `"newest"`: the authors'
    /// code reads the newest frame only (`prior_learning/mario/preprocess.py`).
    pub frames: Frames,
    /// `"window"`: the paper's 36x36 window of 12x12 blocks without the centre
    /// block; `"canvas"`: the authors' 30x30 canvas of 12x12 blocks 9 pixels
    /// apart, which overlap and reach into the centre.
    pub layout: RegionLayout,
}

impl ViewConfig {
    /// The paper's text: four stacked frames in the 36x36 window.
    pub const PAPER: Self = Self {
        frames: Frames::Stack,
        layout: RegionLayout::Window,
    };
}

impl Default for ViewConfig {
    fn default() -> Self {
        Self {
            frames: Frames::Newest,
            layout: RegionLayout::Canvas,
        }
    }
}

/// What a scorer reads of one step: the eight sub-regions (SAP) or the whole view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewKind {
    Regions,
    Whole,
}

impl ViewKind {
    pub fn rows_per_step(self) -> usize {
        match self {
            ViewKind::Regions => 8,
            ViewKind::Whole => 1,
        }
    }

    pub fn row_dim(self) -> usize {
        match self {
            ViewKind::Regions => REGION_DIM,
            ViewKind::Whole => WHOLE_DIM,
        }
    }

    /// Cuts this view of `obs` with the agent centred at `(cx, cy)` (the
    /// sub-regions placed by `layout`).
    pub fn cut(self, obs: &[f32], layout: RegionLayout, (cx, cy): (i32, i32), out: &mut [f32]) {
        match self {
            ViewKind::Regions => cut_regions(obs, layout, cx, cy, out),
            ViewKind::Whole => {
                let h = WHOLE as i32 / 2;
                crop(obs, cx - h, cy - h, WHOLE, out)
            }
        }
    }
}

/// The action the world applied at step `j` of `t`.
pub fn applied_action<W: MarioSteps>(w: &W, t: &Trajectory<W::Step>, j: usize) -> usize {
    w.last_action(&t.states[j + 1])
}

/// A gray value in `[0, 1]` as the byte it was made from.
fn byte(v: f32) -> u8 {
    (v * 255.0).round().clamp(0.0, 255.0) as u8
}

/// `f(item, out)` for every item, on all cores, each writing `width` bytes;
/// the results in item order.
fn render_all<T: Sync>(items: &[T], width: usize, f: &(dyn Fn(&T, &mut [u8]) + Sync)) -> Vec<u8> {
    let mut out = vec![0u8; items.len() * width];
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        for (chunk, dst) in items.chunks(per).zip(out.chunks_mut(per * width)) {
            s.spawn(move || {
                for (item, o) in chunk.iter().zip(dst.chunks_mut(width)) {
                    f(item, o);
                }
            });
        }
    });
    out
}

/// Renders step `j` of `steps` and cuts `kind`'s view of it, as bytes.
fn view_bytes<W: MarioSteps>(
    w: &W,
    (steps, j): (&[W::Step], usize),
    kind: ViewKind,
    view: ViewConfig,
    out: &mut [u8],
) {
    let mut obs = w.observe(steps, j);
    view.frames.apply(&mut obs);
    let mut v = vec![0.0; kind.row_dim() * kind.rows_per_step()];
    kind.cut(&obs, view.layout, w.obs_position(&steps[j]), &mut v);
    for (o, x) in out.iter_mut().zip(v) {
        *o = byte(x);
    }
}

/// The aggregation problem of the appendix: one labelled, down-sampled sample
/// per trajectory (see [`sap_datasets::label`]), its steps' views as rows.
pub fn score_data<W: MarioSteps>(
    env: &W,
    trajectories: &[Trajectory<W::Step>],
    labels: &LabelConfig,
    (kind, view): (ViewKind, ViewConfig),
    seed: u64,
) -> Result<AggregationData<u8>> {
    labels.validate()?;
    let progress = |a: &W::Step, b: &W::Step| (env.x_pos(b) - env.x_pos(a)) as f32;
    let samples = label(trajectories, progress, labels, seed);
    let steps: Vec<(usize, usize)> = samples
        .iter()
        .flat_map(|s| s.steps.iter().map(move |&j| (s.trajectory, j)))
        .collect();
    let width = kind.row_dim() * kind.rows_per_step();
    let mut builder = RowTableBuilder::new(kind.row_dim());
    // In blocks, so only one block's repeated rows are ever held.
    const BLOCK: usize = 8192;
    for block in steps.chunks(BLOCK) {
        let bytes = render_all(block, width, &|&(i, j), out| {
            view_bytes(env, (&trajectories[i].states, j), kind, view, out)
        });
        for row in bytes.chunks(kind.row_dim()) {
            builder.push(row);
        }
    }
    let mut offsets = vec![0];
    for s in &samples {
        offsets.push(offsets.last().copied().unwrap_or(0) + s.steps.len());
    }
    // The authors' padding: a black crop (zeros) in every sub-region.
    let pad = (labels.pad_to > 0).then(|| Pad {
        to: labels.pad_to,
        row: builder.add(&vec![0u8; kind.row_dim()]),
    });
    Ok(AggregationData {
        pad,
        table: builder.finish(),
        rows_per_step: kind.rows_per_step(),
        actions: env.action_count(),
        step_actions: steps
            .iter()
            .map(|&(i, j)| applied_action(env, &trajectories[i], j) as u16)
            .collect(),
        offsets,
        labels: samples.iter().map(|s| s.label).collect(),
    })
}

/// Supervised examples for the dynamics network: the frame of step `t` stays
/// frozen while the agent moves on for `k` more steps, as in planning; the
/// network sees the crop cut at the agent's position after those `k` steps
/// (in frame-`t` coordinates), its recent history and `k`, and must predict
/// the next shift and whether the episode ends.
#[derive(Debug, Clone, Default)]
pub struct DynamicsData {
    pub crop_len: usize,
    /// `n x crop_len` bytes.
    pub crops: Vec<u8>,
    pub actions: Vec<f32>,
    pub shifts: Vec<f32>,
    pub step: Vec<f32>,
    /// Next shift in network units, `n x 2`.
    pub target: Vec<f32>,
    /// 1 when the episode ended with this step.
    pub done: Vec<f32>,
}

impl DynamicsData {
    pub fn len(&self) -> usize {
        self.done.len()
    }

    pub fn is_empty(&self) -> bool {
        self.done.is_empty()
    }
}

/// The imagined state of trajectory step `t + k` over the frame of step `t`,
/// built exactly as the planner builds its own.
fn imagined_at<W: MarioSteps>(env: &W, t: &Trajectory<W::Step>, at: usize, k: usize) -> Imagined {
    let (x, y) = env.obs_position(&t.states[at]);
    let shift = |j: usize| env.frame_shift(&t.states[j], &t.states[j + 1]);
    let (mut px, mut py) = (x as f32, y as f32);
    for j in at..at + k {
        let d = shift(j);
        px += d[0];
        py += d[1];
    }
    let now = at + k;
    let mut actions = [0u8; HISTORY];
    let mut shifts = [[0.0f32; 2]; HISTORY];
    for i in 0..HISTORY {
        if let Some(j) = now.checked_sub(i + 1) {
            actions[i] = applied_action(env, t, j) as u8;
            shifts[i] = shift(j);
        }
    }
    let mut s = Imagined::new(px, py, actions, shifts);
    s.step = k as u32;
    s
}

/// How the dynamics examples are drawn (`[dynamics_data]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamicsDataConfig {
    /// Copies of each example whose step ends the episode: 1 in the paper's
    /// text, 2 (the default) in the authors' code
    /// (`dynamics/mario/preprocess.py`), which raises the share of deaths the
    /// done head learns from.
    pub done_copies: usize,
}

impl Default for DynamicsDataConfig {
    fn default() -> Self {
        Self { done_copies: 2 }
    }
}

impl DynamicsDataConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=16).contains(&self.done_copies) {
            return Err(Invalid(format!(
                "done_copies = {} is outside 1..=16",
                self.done_copies
            )));
        }
        Ok(())
    }
}

/// `samples` examples drawn uniformly over steps and look-ahead `k < horizon`
/// (uniform over the valid `(step, k)` pairs, as the authors enumerate
/// them), each one that ends the episode repeated `done_copies` times.
pub fn dynamics_data<W: MarioSteps>(
    env: &W,
    trajectories: &[Trajectory<W::Step>],
    (config, draw): (&DynamicsCnnConfig, &DynamicsDataConfig),
    samples: usize,
    seed: u64,
) -> Result<DynamicsData> {
    draw.validate()?;
    let total: usize = trajectories.iter().map(|t| t.len()).sum();
    if total == 0 {
        return Err(Error::data("the dataset has no steps"));
    }
    let mut starts = Vec::with_capacity(trajectories.len() + 1);
    starts.push(0);
    for t in trajectories {
        starts.push(starts.last().copied().unwrap_or(0) + t.len());
    }
    let mut rng = seed::rng(seed::derive(seed, "dynamics/data"));
    let mut picks = Vec::with_capacity(samples);
    while picks.len() < samples {
        let g = rng.random_range(0..total);
        let i = starts.partition_point(|&s| s <= g) - 1;
        let at = g - starts[i];
        let k = rng.random_range(0..config.horizon);
        if at + k < trajectories[i].len() {
            picks.push((i, at, k));
        }
    }
    let ends = |&(i, at, k): &(usize, usize, usize)| {
        let t = &trajectories[i];
        at + k + 1 == t.len() && t.terminated
    };
    // Copies go right after their example, so the hold-out share (the last
    // examples) holds them in proportion.
    let picks: Vec<_> = picks
        .into_iter()
        .flat_map(|p| std::iter::repeat_n(p, if ends(&p) { draw.done_copies } else { 1 }))
        .collect();
    let (na, ns, nh) = (config.actions_len(), config.shifts_len(), config.horizon);
    let mut d = DynamicsData {
        crop_len: config.crop_len(),
        ..Default::default()
    };
    for &(i, at, k) in &picks {
        let t = &trajectories[i];
        let s = imagined_at(env, t, at, k);
        let now = at + k;
        let a = applied_action(env, t, now);
        let base = d.actions.len();
        d.actions.resize(base + na, 0.0);
        d.shifts.resize(d.shifts.len() + ns, 0.0);
        d.step.resize(d.step.len() + nh, 0.0);
        let n = d.done.len();
        history_inputs(
            &s,
            a,
            config.actions,
            config.horizon,
            &mut d.actions[base..],
            &mut d.shifts[n * ns..],
            &mut d.step[n * nh..],
        );
        let next = env.frame_shift(&t.states[now], &t.states[now + 1]);
        d.target
            .extend([next[0] / SHIFT_SCALE, next[1] / SHIFT_SCALE]);
        d.done.push(f32::from(u8::from(ends(&(i, at, k)))));
    }
    let side = config.side;
    d.crops = render_all(&picks, d.crop_len, &|&(i, at, k), out| {
        let t = &trajectories[i];
        let mut obs = env.observe(&t.states, at);
        config.frames.apply(&mut obs);
        let (x0, y0) = crop_corner(side, imagined_at(env, t, at, k).pixel());
        let mut v = vec![0.0; out.len()];
        crop(&obs, x0, y0, side, &mut v);
        for (o, x) in out.iter_mut().zip(v) {
            *o = byte(x);
        }
    });
    Ok(d)
}

/// Behaviour cloning's examples: the whole agent-centred view of a step and
/// the action applied there.
#[derive(Debug, Clone, Default)]
pub struct CloneData {
    /// `n x WHOLE_DIM` bytes.
    pub views: Vec<u8>,
    pub actions: Vec<u8>,
}

/// `samples` steps drawn uniformly from the trajectories (all of them when
/// there are fewer).
pub fn clone_data<W: MarioSteps>(
    env: &W,
    trajectories: &[Trajectory<W::Step>],
    samples: usize,
    seed: u64,
) -> CloneData {
    let mut all: Vec<(usize, usize)> = trajectories
        .iter()
        .enumerate()
        .flat_map(|(i, t)| (0..t.len()).map(move |j| (i, j)))
        .collect();
    if all.len() > samples {
        let mut rng = seed::rng(seed::derive(seed, "bc/data"));
        // A partial Fisher-Yates shuffle: the first `samples` are a uniform draw.
        for k in 0..samples {
            let r = rng.random_range(k..all.len());
            all.swap(k, r);
        }
        all.truncate(samples);
    }
    CloneData {
        views: render_all(&all, WHOLE_DIM, &|&(i, j), out| {
            view_bytes(
                env,
                (&trajectories[i].states, j),
                ViewKind::Whole,
                ViewConfig::PAPER,
                out,
            )
        }),
        actions: all
            .iter()
            .map(|&(i, j)| applied_action(env, &trajectories[i], j) as u8)
            .collect(),
    }
}

/// Mario RUDDER's sequences: per trajectory every `stride`-th step's crop of
/// the newest frame around the agent (bytes) and the action applied there,
/// and the distance the trajectory reached.
#[derive(Debug, Clone, Default)]
pub struct RudderSequences {
    pub crop_len: usize,
    pub crops: Vec<u8>,
    pub actions: Vec<u8>,
    /// Sequence `i` is steps `starts[i]..starts[i + 1]`.
    pub starts: Vec<usize>,
    pub returns: Vec<f32>,
}

impl RudderSequences {
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    /// Sequence `i`'s crops and actions.
    pub fn sequence(&self, i: usize) -> (&[u8], &[u8]) {
        let (a, b) = (self.starts[i], self.starts[i + 1]);
        (
            &self.crops[a * self.crop_len..b * self.crop_len],
            &self.actions[a..b],
        )
    }

    /// Sequences `idx` padded to the longest: their real steps' crops
    /// `[real, crop_len]`, where each padded slot (`[n * steps]`) reads its
    /// crop's features from (`real` for the zero row past a sequence's end),
    /// the action one-hots `[n, steps, actions]` and the real lengths. Only
    /// real steps go through the CNN.
    pub fn batch(&self, idx: &[usize], device: &burn::prelude::Device) -> RudderBatch {
        use burn::prelude::{Int, Tensor, TensorData};
        const ACTIONS: usize = 5;
        let lens: Vec<usize> = idx
            .iter()
            .map(|&i| self.starts[i + 1] - self.starts[i])
            .collect();
        let (n, w) = (idx.len(), self.crop_len);
        let steps = lens.iter().copied().max().unwrap_or(0).max(1);
        let real: usize = lens.iter().sum();
        let mut crops = Vec::with_capacity(real * w);
        let mut slots = vec![real as i64; n * steps];
        let mut hot = vec![0.0; n * steps * ACTIONS];
        for (j, &i) in idx.iter().enumerate() {
            let (c, a) = self.sequence(i);
            for (t, &a) in a.iter().enumerate() {
                slots[j * steps + t] = (crops.len() / w.max(1)) as i64;
                crops.extend(c[t * w..(t + 1) * w].iter().map(|&b| f32::from(b) / 255.0));
                hot[(j * steps + t) * ACTIONS + usize::from(a).min(ACTIONS - 1)] = 1.0;
            }
        }
        RudderBatch {
            crops: Tensor::from_data(TensorData::new(crops, [real, w]), device),
            slots: Tensor::<1, Int>::from_data(TensorData::new(slots, [n * steps]), device),
            actions: Tensor::from_data(TensorData::new(hot, [n, steps, ACTIONS]), device),
            lens,
        }
    }
}

/// A batch of [`RudderSequences::batch`].
#[derive(Debug)]
pub struct RudderBatch {
    pub crops: burn::prelude::Tensor<2>,
    pub slots: burn::prelude::Tensor<1, burn::prelude::Int>,
    pub actions: burn::prelude::Tensor<3>,
    pub lens: Vec<usize>,
}

/// The newest frame of an observation (`[4, 84, 84]`), `side` square with its
/// corner at `(x0, y0)`; pixels outside the frame read 0.
pub fn crop_newest(obs: &[f32], (x0, y0): (i32, i32), side: usize, out: &mut [f32]) {
    let plane = OBS * OBS;
    let newest = &obs[(STACK - 1) * plane..STACK * plane];
    for (dy, row) in out.chunks_mut(side).enumerate().take(side) {
        let y = y0 + dy as i32;
        for (dx, v) in row.iter_mut().enumerate() {
            let x = x0 + dx as i32;
            *v = if (0..OBS as i32).contains(&x) && (0..OBS as i32).contains(&y) {
                newest[y as usize * OBS + x as usize]
            } else {
                0.0
            };
        }
    }
}

/// [`RudderSequences`] of the first `samples` trajectories.
pub fn rudder_data<W: MarioSteps>(
    env: &W,
    trajectories: &[Trajectory<W::Step>],
    config: &crate::platformer::net::RudderCnnConfig,
    samples: usize,
) -> RudderSequences {
    let (side, stride) = (config.side, config.lstm.stride.max(1));
    let trajs = &trajectories[..trajectories.len().min(samples)];
    let mut steps = vec![];
    let mut starts = vec![0];
    for (i, t) in trajs.iter().enumerate() {
        steps.extend((0..t.len()).step_by(stride).map(|j| (i, j)));
        starts.push(steps.len());
    }
    let crops = render_all(&steps, side * side, &|&(i, j), out| {
        let t = &trajs[i];
        let obs = env.observe(&t.states, j);
        let mut v = vec![0.0; side * side];
        let at = crop_corner(side, env.obs_position(&t.states[j]));
        crop_newest(&obs, at, side, &mut v);
        for (o, x) in out.iter_mut().zip(v) {
            *o = byte(x);
        }
    });
    RudderSequences {
        crop_len: side * side,
        crops,
        actions: steps
            .iter()
            .map(|&(i, j)| applied_action(env, &trajs[i], j) as u8)
            .collect(),
        starts,
        returns: trajs.iter().map(|t| t.terminal_reward).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::collect::collect_data;
    use crate::platformer::collect::dataset_world;
    use crate::platformer::config::PlatformerExperiment;
    use sap_datasets::platformer::RunnerConfig;

    #[test]
    fn dynamics_examples_follow_the_agent_across_the_frozen_frame() {
        let exp = PlatformerExperiment {
            explore: RunnerConfig {
                trajectories: 6,
                ..Default::default()
            },
            ..Default::default()
        };
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = collect_data(&exp, level, 2, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("world");
        let t = &data.trajectories[0];
        assert!(t.len() > 12);
        // With k = 0 the imagined agent is where the observation draws it.
        let (x, y) = env.obs_position(&t.states[5].world);
        let s = imagined_at(&env, t, 5, 0);
        assert_eq!((s.x, s.y), (x as f32, y as f32));
        assert_eq!(s.actions[0] as usize, applied_action(&env, t, 4));
        // After k steps on the frozen frame it has moved by the level shifts,
        // which match the screen positions up to the camera's scrolling.
        let s3 = imagined_at(&env, t, 5, 3);
        let scroll = (t.states[8].world.camera - t.states[5].world.camera) as f32 * 84.0 / 256.0;
        let (x8, _) = env.obs_position(&t.states[8].world);
        assert!(
            (s3.x - (x8 as f32 + scroll)).abs() <= 1.5,
            "{} vs {}",
            s3.x,
            x8 as f32 + scroll
        );
        assert_eq!(s3.step, 3);
        let config = DynamicsCnnConfig::default();
        let draw = DynamicsDataConfig { done_copies: 1 };
        let d =
            dynamics_data(&env, &data.trajectories, (&config, &draw), 300, 4).expect("examples");
        assert_eq!(d.len(), 300);
        assert_eq!(d.crops.len(), 300 * config.crop_len());
        assert_eq!(d.actions.len(), 300 * config.actions_len());
        // Each example's step one-hot and current action one-hot have one 1.
        for i in 0..300 {
            assert_eq!(d.step[i * 10..(i + 1) * 10].iter().sum::<f32>(), 1.0);
            assert_eq!(d.actions[i * 20..i * 20 + 5].iter().sum::<f32>(), 1.0);
        }
        let ends = d.done.iter().filter(|&&x| x > 0.5).count();
        assert!(ends < 300, "done is rare");
        assert_eq!(
            dynamics_data(&env, &data.trajectories, (&config, &draw), 300, 4)
                .expect("again")
                .crops,
            d.crops,
            "seeded"
        );
        // The authors' draw repeats each example that ends the episode.
        let once = dynamics_data(&env, &data.trajectories, (&config, &draw), 4000, 4).expect("x1");
        let twice = DynamicsDataConfig { done_copies: 2 };
        let d2 = dynamics_data(&env, &data.trajectories, (&config, &twice), 4000, 4).expect("x2");
        let ends = once.done.iter().filter(|&&x| x > 0.5).count();
        assert!(ends > 0, "the draw holds an episode's end");
        assert_eq!(d2.len(), 4000 + ends);
        assert_eq!(d2.done.iter().filter(|&&x| x > 0.5).count(), 2 * ends);
        // Each copy follows its example: the first half of the draw holds
        // about half of the ends (the hold-out share is cut from the end).
        let half = d2.done[..d2.len() / 2].iter().filter(|&&x| x > 0.5).count();
        assert!(
            half > 0 && half < 2 * ends,
            "{half} of {} ends in the first half",
            2 * ends
        );
        for (i, w) in d2.done.windows(2).enumerate() {
            if w[0] > 0.5 && (i == 0 || d2.done[i - 1] < 0.5) {
                assert!(w[1] > 0.5, "a copy follows example {i}");
            }
        }
        // Newest-frame crops repeat one frame in every channel.
        let newest = DynamicsCnnConfig {
            frames: Frames::Newest,
            ..config.clone()
        };
        let dn = dynamics_data(&env, &data.trajectories, (&newest, &draw), 20, 4).expect("new");
        let plane = config.side * config.side;
        for c in dn.crops.chunks(config.crop_len()) {
            assert_eq!(c[..plane], c[3 * plane..]);
        }
        assert!(
            d.crops
                .chunks(config.crop_len())
                .any(|c| c[..plane] != c[3 * plane..]),
            "stacked crops differ across frames"
        );
    }

    #[test]
    fn the_view_switches_change_the_scorer_rows() {
        let exp = PlatformerExperiment {
            explore: RunnerConfig {
                trajectories: 3,
                ..Default::default()
            },
            ..Default::default()
        };
        let level = sap_datasets::levels::shipped("train").expect("shipped");
        let data = collect_data(&exp, level, 1, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("world");
        let rows = |view: ViewConfig| {
            score_data(
                &env,
                &data.trajectories,
                &exp.label,
                (ViewKind::Regions, view),
                3,
            )
            .expect("rows")
        };
        let paper = rows(ViewConfig::PAPER);
        let newest = ViewConfig {
            frames: Frames::Newest,
            ..ViewConfig::PAPER
        };
        let n = rows(newest);
        assert_eq!(n.step_actions, paper.step_actions, "the same samples");
        let plane = 144;
        let channels_equal = |d: &AggregationData<u8>| {
            d.table
                .rows
                .chunks(d.table.row_dim)
                .all(|r| (1..4).all(|c| r[c * plane..(c + 1) * plane] == r[..plane]))
        };
        assert!(channels_equal(&n));
        assert!(!channels_equal(&paper), "stacked frames differ");
        let canvas = ViewConfig {
            layout: RegionLayout::Canvas,
            ..ViewConfig::PAPER
        };
        let c = rows(canvas);
        assert_eq!(c.offsets, paper.offsets);
        assert_ne!(c.table.rows, paper.table.rows, "other crops");
    }
}
