//! SAP's scorer, the dynamics model and RUDDER trained on exploration data.

use super::config::ReacherExperiment;
use super::{dynamics, rudder};
use crate::aggregate::{AggregationData, TrainReport, fit_aggregation};
use crate::error::Result;
use crate::mlp::Mlp;
use crate::rows::RowTableBuilder;
use crate::scorer::{ScoreLayout, ScoringNet};
use crate::supervised::SupervisedReport;
use burn::prelude::*;
use sap_datasets::{Dataset, Trajectory};
use sap_envs::reacher::{Reacher, ReacherState};
use sap_envs::{ContingentView, Env, seed};

/// The aggregation problem of a scorer of `layout` on `trajectories`: the
/// views are 0/1 voxels, so their sub-regions are kept as bytes and only
/// the distinct ones (most are empty space or solid table) at all.
pub fn aggregation(
    env: &Reacher,
    trajectories: &[Trajectory<ReacherState>],
    layout: &ScoreLayout,
) -> AggregationData<u8> {
    let mut table = RowTableBuilder::<u8>::new(layout.row_dim());
    let mut view = vec![0.0; layout.view.len()];
    let mut bytes = vec![0u8; layout.view.len()];
    let (mut step_actions, mut offsets) = (vec![], vec![0]);
    for t in trajectories {
        for (state, &a) in t.states.iter().zip(&t.actions) {
            env.write_view(state, &mut view);
            // A byte reads back as byte / 255 (`RowValue for u8`): solid is 255.
            for (b, v) in bytes.iter_mut().zip(&view) {
                *b = if *v > 0.5 { 255 } else { 0 };
            }
            for row in bytes.chunks(layout.row_dim()) {
                table.push(row);
            }
            step_actions.push(a);
        }
        offsets.push(step_actions.len());
    }
    AggregationData {
        table: table.finish(),
        rows_per_step: layout.rows_per_step(),
        actions: layout.actions,
        step_actions,
        offsets,
        labels: trajectories.iter().map(|t| t.terminal_reward).collect(),
        pad: None,
    }
}

/// Trains SAP's scorer (or, with `spatial = false`, the no-spatial one) on
/// data collected in `env`.
pub fn train_scorer(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(ScoringNet, TrainReport)> {
    let layout = ScoreLayout {
        view: env.view_shape(),
        actions: env.spec().action_count(),
        spatial: exp.scorer_net.spatial,
    };
    let agg = aggregation(env, &data.trajectories, &layout);
    let model = Mlp::init(
        &layout.dims(&exp.scorer_net.hidden),
        seed::derive(seed, "reacher/scorer/init"),
        &Device::flex().autodiff(),
    );
    let (mlp, scale, report) = fit_aggregation(model, &agg, &exp.scorer, seed, progress)?;
    Ok((
        ScoringNet::new(exp.scorer_net.clone(), layout, scale, mlp),
        report,
    ))
}

/// Trains RUDDER's LSTM on `data` (collected in `env`).
pub fn train_rudder(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(rudder::RudderParams, SupervisedReport)> {
    let sequences = rudder::sequences(env, &data.trajectories);
    rudder::train_rudder(&sequences, &exp.rudder_net, &exp.rudder, seed, progress)
}

/// Trains the dynamics model on `data` (collected in `env`).
pub fn train_dynamics(
    data: &Dataset<ReacherState>,
    env: &Reacher,
    exp: &ReacherExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(dynamics::VoxelDynamicsParams, SupervisedReport)> {
    dynamics::train_dynamics(
        env,
        &dynamics::transitions(&data.trajectories),
        &exp.dynamics_net,
        &exp.dynamics,
        seed,
        progress,
    )
}
