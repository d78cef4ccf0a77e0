//! The Mario networks for training: those of [`super::net`] over
//! [`GemmStack`] (each convolution a gather and one matrix product), which
//! burn trains several times faster here than its `Conv2d`. The weights
//! export to the same parameters; `net_paths` tests that every path agrees.

use super::net::{DynamicsCnn, ScoreCnn};
use crate::aggregate::{Prepare, RowNet};
use crate::im2col::GemmStack;
use burn::prelude::*;

/// The scoring CNN (any side: the 12x12 sub-region net or the 36x36 whole-view net).
pub type ScoreNet = ScoreCnn<GemmStack>;

/// The dynamics CNN.
pub type DynamicsNet = DynamicsCnn<GemmStack>;

impl ScoreNet {
    /// The forward pass from the first layer's patches (`[n * out*out, 9 * c]`).
    pub fn forward_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<2> {
        self.head(self.convs.flat_patches(patches, n))
    }
}

/// Rows reach the network as first-layer patches, gathered while the batch is built.
impl RowNet for ScoreNet {
    fn prepare(&self) -> Prepare {
        Prepare::Patches {
            channels: self.convs.in_channels(),
        }
    }

    fn forward_rows(&self, x: Tensor<2>) -> Tensor<2> {
        let [rows, d] = x.dims();
        let c = self.convs.in_channels();
        let patches = x.reshape([rows * (d / (9 * c)), 9 * c]);
        self.forward_patches(patches, rows)
    }
}
