//! Each Mario network has one architecture (its config and weights in
//! [`super::net`]) and up to four ways to run it: burn's `Conv2d` (the plain
//! reference), the im2col path that trains ([`super::net_train`]), the
//! hand-written training step ([`super::net_grad`], the scorer's) and the
//! tensor-free inference that plans ([`super::net_infer`]). On random
//! weights and inputs every path gives the reference's outputs, and every
//! trainable path exports the weights it was built from.

use super::net::{
    DynamicsCnn, DynamicsCnnConfig, DynamicsCnnParams, RudderCnnConfig, RudderCnnParams, ScoreCnn,
    ScoreCnnConfig, ScoreCnnParams,
};
use super::net_grad::ScoreGrad;
use super::net_infer::{DynamicsInputs, FastDynamics, FastRudderCnn, FastScorer};
use super::net_train::{DynamicsNet, ScoreNet};
use super::rudder::RudderCnnNet;
use crate::aggregate::RowNet;
use crate::layer::{Conv2dStack, ConvStack, linear_module, to_vec};
use burn::prelude::*;
use burn::tensor::activation::relu;
use rand::Rng as _;

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = sap_envs::seed::rng(seed);
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

fn rows(v: &[f32], n: usize) -> Tensor<2> {
    Tensor::from_data(
        TensorData::new(v.to_vec(), [n, v.len() / n]),
        &Device::flex(),
    )
}

fn read(t: Tensor<2>) -> Vec<f32> {
    to_vec(t).expect("f32")
}

/// `path`'s outputs equal the reference's to rounding (relative to the largest).
fn agrees(path: &str, got: &[f32], reference: &[f32]) {
    assert_eq!(got.len(), reference.len(), "{path}: output count");
    let scale = reference.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
    for (i, (x, y)) in got.iter().zip(reference).enumerate() {
        assert!(
            (x - y).abs() <= 1e-4 * scale,
            "{path} #{i}: {x} vs the reference's {y}"
        );
    }
}

#[test]
fn the_scoring_cnns_four_paths_agree() {
    let d = Device::flex();
    // The sub-region net and the whole-view net (no-spatial's shape).
    for (side, positions) in [(12, 8), (36, 1)] {
        let config = ScoreCnnConfig {
            side,
            positions,
            ..Default::default()
        };
        let p = ScoreCnnParams::init(&config, side as u64);
        let n = 7;
        let x = random(n * config.input_len(), 1);
        let reference = ScoreCnn::<Conv2dStack>::new(&p, &d);
        let want = read(reference.forward(rows(&x, n)));
        assert_eq!(want.len(), n * config.outputs());

        let gemm = ScoreNet::new(&p, &d);
        agrees("im2col", &read(gemm.forward(rows(&x, n))), &want);
        // Training feeds it first-layer patches gathered per row.
        let prepare = RowNet::prepare(&gemm);
        let mut patches = Vec::new();
        for row in x.chunks(config.input_len()) {
            prepare.apply(row, &mut patches);
        }
        let fed = read(RowNet::forward_rows(&gemm, rows(&patches, n)));
        agrees("im2col on patches", &fed, &want);

        let hand = ScoreGrad::new(&p);
        agrees("hand-written", &hand.forward(&patches, n), &want);

        let mut fast = FastScorer::new(&p);
        let mut out = Vec::new();
        fast.forward(&x, n, &mut out);
        agrees("inference", &out, &want);

        assert_eq!(reference.export(&config).expect("exports"), p);
        assert_eq!(gemm.export(&config).expect("exports"), p);
        assert_eq!(hand.export().expect("exports"), p);
    }
}

#[test]
fn the_dynamics_cnns_three_paths_agree() {
    let d = Device::flex();
    let c = DynamicsCnnConfig::default();
    let p = DynamicsCnnParams::init(&c, 5);
    let n = 6;
    let crops = random(n * c.crop_len(), 6);
    let actions = random(n * c.actions_len(), 7);
    let shifts = random(n * c.shifts_len(), 8);
    let step = random(n * c.horizon, 9);
    let t = |v: &[f32]| rows(v, n);

    let reference = DynamicsCnn::<Conv2dStack>::new(&p, &d);
    let trunk = read(reference.trunk(t(&crops)));
    let (shift, done) = reference.forward(t(&crops), t(&actions), t(&shifts), t(&step));
    let (shift, done) = (read(shift), read(done));
    assert_eq!((trunk.len(), shift.len(), done.len()), (n * 64, 2 * n, n));

    let gemm = DynamicsNet::new(&p, &d);
    agrees("im2col trunk", &read(gemm.trunk(t(&crops))), &trunk);
    let (s, k) = gemm.forward(t(&crops), t(&actions), t(&shifts), t(&step));
    agrees("im2col shift", &read(s), &shift);
    agrees("im2col done", &read(k), &done);

    let mut fast = FastDynamics::new(&p);
    let (mut f_trunk, mut f_shift, mut f_done) = (vec![], vec![], vec![]);
    fast.trunk(&crops, n, &mut f_trunk);
    agrees("inference trunk", &f_trunk, &trunk);
    let inputs = DynamicsInputs {
        actions: &actions,
        shifts: &shifts,
        step: &step,
    };
    fast.heads(&f_trunk, &inputs, n, &mut f_shift, &mut f_done);
    agrees("inference shift", &f_shift, &shift);
    agrees("inference done", &f_done, &done);

    assert_eq!(reference.export(&c).expect("exports"), p);
    assert_eq!(gemm.export(&c).expect("exports"), p);
}

#[test]
fn the_rudder_cnns_three_paths_agree() {
    let d = Device::flex();
    let c = RudderCnnConfig::default();
    let p = RudderCnnParams::init(&c, 4);
    let n = 5;
    let crops = random(n * c.crop_len(), 2);
    let convs: Vec<_> = p.convs.iter().collect();
    let reference = Conv2dStack::new(&convs, 1, c.side, &d);
    let fc = linear_module(&p.fc, &d);
    let want = read(relu(fc.forward(reference.flat(rows(&crops, n)))));
    assert_eq!(want.len(), n * c.features);

    let gemm = RudderCnnNet::new(&p, &d);
    agrees("im2col", &read(gemm.features(rows(&crops, n))), &want);
    let mut out = Vec::new();
    FastRudderCnn::new(&p).forward(&crops, n, &mut out);
    agrees("inference", &out, &want);

    assert_eq!(reference.export().expect("exports"), p.convs);
    assert_eq!(gemm.export(&c).expect("exports"), p);
}
