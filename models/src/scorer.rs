//! SAP's scoring function `S(W_l(s), a)` and its no-spatial ablation, as one
//! network type.
//!
//! With `spatial = true` (SAP) one MLP is applied to every sub-region of the
//! agent-centred view and outputs an `actions x regions` score matrix; the
//! step's score is the sum over sub-regions `l` of entry `(a, l)`: the row of
//! the agent's action and the column of the sub-region's relative position.
//! With `spatial = false` (`sap-nospatial`) one MLP reads the whole view and
//! outputs one score per action. Training, planning and the explorer only see
//! the step scores and per-region contributions this module returns.

use crate::aggregate::AggregationData;
use crate::aggregate::{TrainConfig, TrainReport, Trainer, fit_aggregation};
use crate::error::{Error, Result};
use crate::layer::{LayerParams, read_f32};
use crate::mlp::Mlp;
use crate::rows::RowTable;
use burn::prelude::*;
use sap_datasets::Trajectory;
use sap_envs::ViewShape;
use sap_envs::{ContingentView, Invalid, seed};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScorerConfig {
    /// Score each sub-region separately (SAP), or the whole view (`sap-nospatial`).
    pub spatial: bool,
    /// Hidden layer widths (gridworld appendix: 32 then 16, ReLU).
    pub hidden: Vec<usize>,
}

impl Default for ScorerConfig {
    fn default() -> Self {
        Self {
            spatial: true,
            hidden: vec![32, 16],
        }
    }
}

/// How a view is laid out as network input, shared by training and inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScoreLayout {
    pub view: ViewShape,
    pub actions: usize,
    pub spatial: bool,
}

impl ScoreLayout {
    /// Network input rows per step: one per sub-region, or one for the whole view.
    pub fn rows_per_step(&self) -> usize {
        if self.spatial { self.view.regions } else { 1 }
    }

    pub fn row_dim(&self) -> usize {
        if self.spatial {
            self.view.region_dim
        } else {
            self.view.len()
        }
    }

    pub fn outputs(&self) -> usize {
        if self.spatial {
            self.actions * self.view.regions
        } else {
            self.actions
        }
    }

    /// Output column read for input row `k` of a step taken with action `a`.
    pub fn column(&self, k: usize, a: usize) -> usize {
        if self.spatial {
            a * self.view.regions + k
        } else {
            a
        }
    }

    pub fn dims(&self, hidden: &[usize]) -> Vec<usize> {
        let mut d = vec![self.row_dim()];
        d.extend_from_slice(hidden);
        d.push(self.outputs());
        d
    }
}

/// A trained (or freshly initialised) scorer, ready for inference.
#[derive(Debug, Clone)]
pub struct ScoringNet {
    pub config: ScorerConfig,
    pub layout: ScoreLayout,
    /// Scores are learned on labels divided by this; outputs are multiplied back.
    pub label_scale: f32,
    mlp: Mlp,
    device: Device,
}

impl ScoringNet {
    pub fn new(config: ScorerConfig, layout: ScoreLayout, label_scale: f32, mlp: Mlp) -> Self {
        Self {
            config,
            layout,
            label_scale,
            mlp: mlp.valid(),
            device: Device::flex(),
        }
    }

    pub fn from_params(
        config: ScorerConfig,
        layout: ScoreLayout,
        label_scale: f32,
        params: &[LayerParams],
    ) -> Self {
        let device = Device::flex();
        let mlp = Mlp::from_params(params, &device);
        Self {
            config,
            layout,
            label_scale,
            mlp,
            device,
        }
    }

    pub fn params(&self) -> Result<Vec<LayerParams>> {
        self.mlp.to_params()
    }

    /// Per-region, per-action contributions for `n` views (`views.len() = n * view.len()`):
    /// `[n, rows_per_step, actions]`, in label units. For the no-spatial net
    /// there is one "region", the whole view.
    pub fn region_scores(&self, views: &[f32]) -> Vec<f32> {
        let l = self.layout;
        let n = views.len() / l.view.len().max(1);
        if n == 0 {
            return vec![];
        }
        let k = l.rows_per_step();
        // The network runs once per distinct row (see `RowTable`).
        let table = crate::rows::RowTable::build(views, l.row_dim());
        let distinct = table.distinct();
        let x = Tensor::<2>::from_data(
            TensorData::new(table.rows, [distinct, l.row_dim()]),
            &self.device,
        );
        let out = read_f32(self.mlp.forward(x));
        let cols = l.outputs();
        let mut scores = Vec::with_capacity(n * k * l.actions);
        for (row, &id) in table.ids.iter().enumerate() {
            for a in 0..l.actions {
                scores.push(out[id as usize * cols + l.column(row % k, a)] * self.label_scale);
            }
        }
        scores
    }

    /// One view's scores per action and region, `[action][region]` (the
    /// explorer's table of a placed agent).
    pub fn by_action(&self, view: &[f32]) -> Vec<Vec<f32>> {
        let scores = self.region_scores(view);
        let (a, k) = (self.layout.actions, self.layout.rows_per_step());
        (0..a)
            .map(|action| (0..k).map(|r| scores[r * a + action]).collect())
            .collect()
    }

    /// Step scores for every action: `[n, actions]`.
    pub fn step_scores(&self, views: &[f32]) -> Vec<f32> {
        let l = self.layout;
        let k = l.rows_per_step();
        let per_region = self.region_scores(views);
        per_region
            .chunks(k * l.actions)
            .flat_map(|step| {
                (0..l.actions).map(move |a| (0..k).map(|r| step[r * l.actions + a]).sum::<f32>())
            })
            .collect()
    }
}

/// A scoring net bound to a world: scores states by cutting their views with
/// the world's own geometry. This is SAP's `Scorer` for the planner.
#[derive(Debug, Clone)]
pub struct ViewScorer<E> {
    env: E,
    net: ScoringNet,
    views: Vec<f32>,
}

impl<E: sap_envs::ContingentView> ViewScorer<E> {
    pub fn new(env: E, net: ScoringNet) -> Result<Self> {
        let want = ScoreLayout {
            view: env.view_shape(),
            actions: env.spec().action_count(),
            spatial: net.layout.spatial,
        };
        if want != net.layout {
            return Err(Error::data(format!(
                "scorer was trained for {:?}, this world has {:?}",
                net.layout, want
            )));
        }
        Ok(Self {
            env,
            net,
            views: vec![],
        })
    }
}

impl<E: sap_envs::ContingentView> crate::plan::Scorer<E::State> for ViewScorer<E> {
    fn score(&mut self, states: &[E::State], actions: &[usize], out: &mut [f32]) {
        let v = self.net.layout.view.len();
        let a = self.net.layout.actions;
        self.views.resize(states.len() * v, 0.0);
        for (s, chunk) in states.iter().zip(self.views.chunks_mut(v)) {
            self.env.write_view(s, chunk);
        }
        let scores = self.net.step_scores(&self.views);
        for (i, (&act, o)) in actions.iter().zip(out.iter_mut()).enumerate() {
            *o = scores[i * a + act];
        }
    }
}

/// Agent-centred views of every step of every trajectory, cut once by the world.
#[derive(Debug, Clone)]
pub struct ViewDataset {
    pub view: sap_envs::ViewShape,
    pub actions: usize,
    /// `steps x view.len()`.
    pub views: Vec<f32>,
    pub step_actions: Vec<u16>,
    /// Trajectory `i` owns steps `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<usize>,
    pub labels: Vec<f32>,
}

impl ViewDataset {
    /// Views of the state before each action; labels are the terminal rewards.
    pub fn from_trajectories<E: ContingentView>(
        env: &E,
        trajectories: &[Trajectory<E::State>],
    ) -> Self {
        let labels = trajectories.iter().map(|t| t.terminal_reward).collect();
        Self::with_labels(env, trajectories, labels)
    }

    /// As [`ViewDataset::from_trajectories`] with labels of the caller's (e.g. a relabelling).
    pub fn with_labels<E: ContingentView>(
        env: &E,
        trajectories: &[Trajectory<E::State>],
        labels: Vec<f32>,
    ) -> Self {
        let view = env.view_shape();
        let steps: usize = trajectories.iter().map(|t| t.len()).sum();
        let mut views = vec![0.0; steps * view.len()];
        let mut step_actions = Vec::with_capacity(steps);
        let mut offsets = vec![0];
        let mut s = 0;
        for t in trajectories {
            for (state, &a) in t.states.iter().zip(&t.actions) {
                env.write_view(state, &mut views[s * view.len()..(s + 1) * view.len()]);
                step_actions.push(a);
                s += 1;
            }
            offsets.push(s);
        }
        Self {
            view,
            actions: env.spec().action_count(),
            views,
            step_actions,
            offsets,
            labels,
        }
    }

    /// The aggregation problem for a scorer of `layout`.
    pub fn aggregation(&self, layout: &ScoreLayout) -> AggregationData {
        AggregationData {
            table: RowTable::build(&self.views, layout.row_dim()),
            rows_per_step: layout.rows_per_step(),
            actions: self.actions,
            step_actions: self.step_actions.clone(),
            offsets: self.offsets.clone(),
            labels: self.labels.clone(),
            pad: None,
        }
    }
}

/// `config` as the `[scorer]` fit of a world whose scorer is this MLP: valid,
/// and stepped by burn (the hand-written step is the Mario CNN's).
pub fn validate_training(config: &TrainConfig) -> Result<(), Invalid> {
    config.validate()?;
    if config.trainer == Trainer::Hand {
        return Err(Invalid(
            "trainer = \"hand\" exists for the platformer's scoring CNN only".into(),
        ));
    }
    Ok(())
}

/// Trains an MLP scorer on `data`. `progress(iteration, running loss)` is
/// called every `log_every` iterations (for logs and progress bars).
pub fn train_scorer(
    data: &ViewDataset,
    scorer: &ScorerConfig,
    config: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoringNet, TrainReport)> {
    let layout = ScoreLayout {
        view: data.view,
        actions: data.actions,
        spatial: scorer.spatial,
    };
    let model = Mlp::init(
        &layout.dims(&scorer.hidden),
        seed::derive(seed, "scorer/init"),
        &Device::flex().autodiff(),
    );
    let agg = data.aggregation(&layout);
    let (mlp, scale, report) = fit_aggregation(model, &agg, config, seed, progress)?;
    Ok((ScoringNet::new(scorer.clone(), layout, scale, mlp), report))
}
