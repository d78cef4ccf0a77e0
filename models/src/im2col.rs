//! A 3x3, stride-2, padding-1 convolution as a gather of its input patches
//! (im2col) and one matrix product. On burn's CPU backend this trains several
//! times faster than its `Conv2d` at the appendix's small sizes (per-call
//! overhead, not arithmetic, dominates there); the weights are the same
//! [`ConvParams`].

use crate::error::Result;
use crate::layer::{ConvParams, ConvStack, conv_out, to_vec};
use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::relu;

/// For each output position of a 3x3, stride-2, padding-1 convolution on a
/// `side x side` input, the 9 input positions it reads (row-major taps);
/// `side * side` stands for the zero padding.
pub(crate) fn patch_index(side: usize) -> Vec<i64> {
    let o = conv_out(side);
    let mut idx = Vec::with_capacity(o * o * 9);
    for oy in 0..o {
        for ox in 0..o {
            for ky in 0..3 {
                for kx in 0..3 {
                    let (y, x) = ((2 * oy + ky) as i64 - 1, (2 * ox + kx) as i64 - 1);
                    let inside = (0..side as i64).contains(&y) && (0..side as i64).contains(&x);
                    idx.push(if inside {
                        y * side as i64 + x
                    } else {
                        (side * side) as i64
                    });
                }
            }
        }
    }
    idx
}

/// Appends the first layer's input patches of one channels-first image
/// (`c * side * side` values): per output position, `9 * c` values in tap-major
/// order, zeros for the padding. Inputs need no gradient, so gathering them
/// outside the tensor library costs one pass over the data.
pub fn write_patches(image: &[f32], c: usize, side: usize, out: &mut Vec<f32>) {
    let plane = side * side;
    let o = conv_out(side);
    for oy in 0..o {
        for ox in 0..o {
            for ky in 0..3 {
                let y = (2 * oy + ky).wrapping_sub(1);
                for kx in 0..3 {
                    let x = (2 * ox + kx).wrapping_sub(1);
                    if y < side && x < side {
                        out.extend((0..c).map(|ch| image[ch * plane + y * side + x]));
                    } else {
                        out.extend(std::iter::repeat_n(0.0, c));
                    }
                }
            }
        }
    }
}

/// A 3x3, stride-2, padding-1 convolution on pixel-major maps `[n, side*side, c_in]`.
#[derive(Module, Debug)]
pub struct GemmConv {
    /// `[9 * c_in, c_out]`, row `tap * c_in + c`.
    weight: Param<Tensor<2>>,
    bias: Param<Tensor<1>>,
    side: usize,
}

impl GemmConv {
    pub fn new(p: &ConvParams, side: usize, device: &Device) -> Self {
        let (ci, co) = (p.c_in, p.c_out);
        GemmConv {
            weight: Param::from_tensor(Tensor::from_data(
                TensorData::new(p.tap_major(), [9 * ci, co]),
                device,
            )),
            bias: Param::from_tensor(Tensor::from_data(
                TensorData::new(p.bias.clone(), [co]),
                device,
            )),
            side,
        }
    }

    /// `[n, side*side, c_in] -> [n, out*out, c_out]`, ReLU applied.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [n, _, ci] = x.dims();
        let device = x.device();
        let o = conv_out(self.side);
        let taps = patch_index(self.side);
        let plane = (self.side * self.side) as i64;
        // One gather along the first axis of `[n * side*side + 1, c_in]` (the
        // last row is the zero padding): burn's backward of a row gather is
        // much cheaper than that of a gather inside a 3-d tensor.
        let zero = n as i64 * plane;
        let mut idx = Vec::with_capacity(n * taps.len());
        for b in 0..n as i64 {
            idx.extend(
                taps.iter()
                    .map(|&t| if t == plane { zero } else { b * plane + t }),
            );
        }
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [n * taps.len()]), &device);
        let rows: Tensor<2> = x.reshape([n * plane as usize, ci]);
        let padded = Tensor::cat(vec![rows, Tensor::zeros([1, ci], &device)], 0);
        let patches: Tensor<2> = padded.select(0, idx).reshape([n * o * o, 9 * ci]);
        let co = self.bias.val().dims()[0];
        let y = patches.matmul(self.weight.val()) + self.bias.val().unsqueeze::<2>();
        relu(y).reshape([n, o * o, co])
    }

    /// The same from the patches of each output position already gathered,
    /// `[n * out*out, 9 * c_in]` (see [`write_patches`]).
    pub fn forward_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<3> {
        let o = conv_out(self.side);
        let co = self.bias.val().dims()[0];
        let y = patches.matmul(self.weight.val()) + self.bias.val().unsqueeze::<2>();
        relu(y).reshape([n, o * o, co])
    }

    pub fn export(&self) -> Result<ConvParams> {
        let ci = self.weight.val().dims()[0] / 9;
        Ok(ConvParams::from_tap_major(
            &to_vec(self.weight.val())?,
            &to_vec(self.bias.val())?,
            ci,
        ))
    }
}

/// [`GemmConv`]s on pixel-major maps: the training path's convolutions.
#[derive(Module, Debug)]
pub struct GemmStack {
    convs: Vec<GemmConv>,
    c_in: usize,
}

impl GemmStack {
    fn chain(&self, mut x: Tensor<3>, skip: usize) -> Tensor<3> {
        for c in &self.convs[skip..] {
            x = c.forward(x);
        }
        x
    }

    /// [`ConvStack::flat`] from the first layer's patches, gathered while
    /// the batch was built (`[n * out*out, 9 * c_in]`, see [`write_patches`]).
    pub fn flat_patches(&self, patches: Tensor<2>, n: usize) -> Tensor<2> {
        let h1 = self.convs[0].forward_patches(patches, n);
        channels_first(self.chain(h1, 1))
    }

    pub fn in_channels(&self) -> usize {
        self.c_in
    }
}

impl ConvStack for GemmStack {
    fn new(convs: &[&ConvParams], c_in: usize, mut side: usize, device: &Device) -> Self {
        let convs = convs
            .iter()
            .map(|c| {
                let g = GemmConv::new(c, side, device);
                side = conv_out(side);
                g
            })
            .collect();
        GemmStack { convs, c_in }
    }

    fn flat(&self, x: Tensor<2>) -> Tensor<2> {
        channels_first(self.chain(pixel_major(x, self.c_in), 0))
    }

    fn pooled(&self, x: Tensor<2>) -> Tensor<2> {
        self.chain(pixel_major(x, self.c_in), 0)
            .max_dim(1)
            .flatten(1, 2)
    }

    fn export(&self) -> Result<Vec<ConvParams>> {
        self.convs.iter().map(GemmConv::export).collect()
    }
}

/// Channels-first images `[n, c * side * side]` as pixel-major maps `[n, side*side, c]`.
fn pixel_major(x: Tensor<2>, c: usize) -> Tensor<3> {
    let [n, d] = x.dims();
    x.reshape([n, c, d / c]).swap_dims(1, 2)
}

/// Pixel-major maps back to channels-first rows, the order the FC layer's weights use.
fn channels_first(x: Tensor<3>) -> Tensor<2> {
    let [n, p, c] = x.dims();
    x.swap_dims(1, 2).reshape([n, c * p])
}
