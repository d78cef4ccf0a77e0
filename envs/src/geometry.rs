//! The one sub-region geometry: a square window around the agent, split into
//! `blocks x blocks` square sub-regions of `block x block` cells each (the
//! paper's `W_l`). The gridworld uses 3x3 blocks of one cell; the Mario-like
//! world uses 3x3 blocks of 12 pixels without the centre; the reacher uses
//! its cube, [`Window3d`]: 3x3x3 blocks of 5x5x5 voxels without the centre.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window2d {
    /// Sub-regions per axis; odd, so that the agent sits in the middle one.
    pub blocks: usize,
    /// Side of one sub-region, in cells (or pixels).
    pub block: usize,
    /// Leave out the middle sub-region (where the agent itself is drawn).
    pub skip_centre: bool,
}

impl Window2d {
    /// Side of the whole window.
    pub fn side(&self) -> usize {
        self.blocks * self.block
    }

    /// Number of sub-regions `L`.
    pub fn regions(&self) -> usize {
        self.blocks * self.blocks - usize::from(self.skip_centre)
    }

    /// Offsets `(dy, dx)` in blocks of each sub-region from the middle one,
    /// in the order sub-regions are numbered (row-major).
    pub fn offsets(&self) -> Vec<(i32, i32)> {
        let r = (self.blocks / 2) as i32;
        let mut out = Vec::with_capacity(self.regions());
        for dy in -r..=r {
            for dx in -r..=r {
                if !(self.skip_centre && dy == 0 && dx == 0) {
                    out.push((dy, dx));
                }
            }
        }
        out
    }

    /// Index of the sub-region at block offset `(dy, dx)`, if it is one.
    pub fn region_at(&self, dy: i32, dx: i32) -> Option<usize> {
        self.offsets().iter().position(|&o| o == (dy, dx))
    }

    /// Numbers per sub-region for a plane with `channels` values per cell.
    pub fn region_dim(&self, channels: usize) -> usize {
        self.block * self.block * channels
    }

    /// Cuts the window centred on cell `(cy, cx)` out of a channels-last plane
    /// (`h x w x channels`, row-major) and writes it sub-region by sub-region,
    /// each row-major and channels-last. Cells outside the plane read `fill`
    /// (one value per channel), so crops at the edge keep their shape.
    #[allow(clippy::too_many_arguments)]
    pub fn write_hwc(
        &self,
        plane: &[f32],
        h: usize,
        w: usize,
        channels: usize,
        cy: i32,
        cx: i32,
        fill: &[f32],
        out: &mut [f32],
    ) {
        debug_assert_eq!(plane.len(), h * w * channels);
        debug_assert_eq!(fill.len(), channels);
        debug_assert_eq!(out.len(), self.regions() * self.region_dim(channels));
        let b = self.block as i32;
        let half = (self.side() / 2) as i32;
        let r = (self.blocks / 2) as i32;
        let mut o = 0;
        for (dy, dx) in self.offsets() {
            let y0 = cy - half + (dy + r) * b;
            let x0 = cx - half + (dx + r) * b;
            for y in y0..y0 + b {
                for x in x0..x0 + b {
                    let cell = &mut out[o..o + channels];
                    if y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w {
                        let i = (y as usize * w + x as usize) * channels;
                        cell.copy_from_slice(&plane[i..i + channels]);
                    } else {
                        cell.copy_from_slice(fill);
                    }
                    o += channels;
                }
            }
        }
    }
}

/// The window as a cube around the agent's voxel, split into `blocks^3`
/// cubes of `block^3` voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window3d {
    /// Sub-regions per axis; odd, so that the agent sits in the middle one.
    pub blocks: usize,
    /// Side of one sub-region, in voxels.
    pub block: usize,
    /// Leave out the middle sub-region (the one the agent is in).
    pub skip_centre: bool,
}

impl Window3d {
    /// Side of the whole cube.
    pub fn side(&self) -> usize {
        self.blocks * self.block
    }

    pub fn regions(&self) -> usize {
        self.blocks.pow(3) - usize::from(self.skip_centre)
    }

    /// Voxels per sub-region.
    pub fn region_dim(&self) -> usize {
        self.block.pow(3)
    }

    /// Offsets `[dx, dy, dz]` in blocks of each sub-region from the middle
    /// one, in the order sub-regions are numbered (z slowest, x fastest).
    pub fn offsets(&self) -> Vec<[i32; 3]> {
        let r = (self.blocks / 2) as i32;
        let mut out = Vec::with_capacity(self.regions());
        for dz in -r..=r {
            for dy in -r..=r {
                for dx in -r..=r {
                    if !(self.skip_centre && [dx, dy, dz] == [0, 0, 0]) {
                        out.push([dx, dy, dz]);
                    }
                }
            }
        }
        out
    }

    pub fn region_at(&self, offset: [i32; 3]) -> Option<usize> {
        self.offsets().iter().position(|&o| o == offset)
    }

    /// Writes the cube centred on voxel `centre`, sub-region after
    /// sub-region, each `[z][y][x]`: 1 where `solid` says so, else 0.
    /// `solid` answers for every voxel, inside the world or not, so the
    /// cube keeps its shape at the world's edges.
    pub fn write(&self, solid: impl Fn([i32; 3]) -> bool, centre: [i32; 3], out: &mut [f32]) {
        debug_assert_eq!(out.len(), self.regions() * self.region_dim());
        let b = self.block as i32;
        let half = (self.side() / 2) as i32;
        let r = (self.blocks / 2) as i32;
        let mut o = 0;
        for d in self.offsets() {
            let lo: [i32; 3] = std::array::from_fn(|k| centre[k] - half + (d[k] + r) * b);
            for z in lo[2]..lo[2] + b {
                for y in lo[1]..lo[1] + b {
                    for x in lo[0]..lo[0] + b {
                        out[o] = if solid([x, y, z]) { 1.0 } else { 0.0 };
                        o += 1;
                    }
                }
            }
        }
    }

    /// Writes the whole cube centred on `centre` as one `[z][y][x]` block of
    /// `side()^3` values, the centre included: the learned dynamics' input,
    /// where a convolution needs the voxels in their places.
    pub fn write_whole(&self, solid: impl Fn([i32; 3]) -> bool, centre: [i32; 3], out: &mut [f32]) {
        let side = self.side() as i32;
        debug_assert_eq!(out.len(), (side * side * side) as usize);
        let lo = centre.map(|c| c - side / 2);
        let mut o = 0;
        for z in lo[2]..lo[2] + side {
            for y in lo[1]..lo[1] + side {
                for x in lo[0]..lo[0] + side {
                    out[o] = if solid([x, y, z]) { 1.0 } else { 0.0 };
                    o += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cube_is_cut_around_the_centre_voxel() {
        let win = Window3d {
            blocks: 3,
            block: 5,
            skip_centre: true,
        };
        assert_eq!((win.side(), win.regions(), win.region_dim()), (15, 26, 125));
        // One solid voxel 4 ahead in +y: in the region straight ahead, at its
        // centre in x and z, in its second row along y.
        let mut out = vec![0.0; 26 * 125];
        win.write(|v| v == [10, 14, 10], [10, 10, 10], &mut out);
        let ahead = win.region_at([0, 1, 0]).expect("a region");
        let at = ahead * 125 + (2 * 5 + 1) * 5 + 2;
        assert_eq!(out[at], 1.0);
        assert_eq!(out.iter().sum::<f32>(), 1.0);
        assert_eq!(win.region_at([0, 0, 0]), None, "the centre is left out");
        assert_eq!(win.offsets()[0], [-1, -1, -1]);
        // The whole cube holds the same voxel at its place, z slowest.
        let mut whole = vec![0.0; 15 * 15 * 15];
        win.write_whole(|v| v == [10, 14, 10], [10, 10, 10], &mut whole);
        assert_eq!(whole[(7 * 15 + 11) * 15 + 7], 1.0);
        assert_eq!(whole.iter().sum::<f32>(), 1.0);
    }

    fn plane(h: usize, w: usize) -> Vec<f32> {
        (0..h * w).map(|i| i as f32).collect()
    }

    #[test]
    fn three_by_three_of_single_cells_reads_the_neighbourhood() {
        let win = Window2d {
            blocks: 3,
            block: 1,
            skip_centre: false,
        };
        assert_eq!(win.regions(), 9);
        let p = plane(4, 5);
        let mut out = vec![0.0; 9];
        win.write_hwc(&p, 4, 5, 1, 1, 2, &[-1.0], &mut out);
        assert_eq!(out, vec![1.0, 2.0, 3.0, 6.0, 7.0, 8.0, 11.0, 12.0, 13.0]);
        assert_eq!(win.region_at(0, 1), Some(5));
        assert_eq!(win.region_at(-1, 0), Some(1));
    }

    #[test]
    fn crops_at_the_edge_are_filled() {
        let win = Window2d {
            blocks: 3,
            block: 1,
            skip_centre: false,
        };
        let p = plane(3, 3);
        let mut out = vec![0.0; 9];
        win.write_hwc(&p, 3, 3, 1, 0, 0, &[-1.0], &mut out);
        assert_eq!(out, vec![-1.0, -1.0, -1.0, -1.0, 0.0, 1.0, -1.0, 3.0, 4.0]);
    }

    #[test]
    fn skipping_the_centre_leaves_eight_blocks_of_pixels() {
        let win = Window2d {
            blocks: 3,
            block: 2,
            skip_centre: true,
        };
        assert_eq!(win.regions(), 8);
        assert_eq!(win.region_at(0, 0), None);
        let p = plane(6, 6);
        let mut out = vec![0.0; 8 * 4];
        // Centre (3, 3): the window spans rows/cols 0..6.
        win.write_hwc(&p, 6, 6, 1, 3, 3, &[0.0], &mut out);
        // First block: top-left 2x2.
        assert_eq!(&out[0..4], &[0.0, 1.0, 6.0, 7.0]);
        // Fourth block (dy 0, dx -1): rows 2..4, cols 0..2.
        assert_eq!(&out[12..16], &[12.0, 13.0, 18.0, 19.0]);
        // Last block: bottom-right.
        assert_eq!(&out[28..32], &[28.0, 29.0, 34.0, 35.0]);
    }

    #[test]
    fn channels_stay_together() {
        let win = Window2d {
            blocks: 1,
            block: 1,
            skip_centre: false,
        };
        let p: Vec<f32> = (0..2 * 2 * 3).map(|i| i as f32).collect();
        let mut out = vec![0.0; 3];
        win.write_hwc(&p, 2, 2, 3, 1, 0, &[9.0; 3], &mut out);
        assert_eq!(out, vec![6.0, 7.0, 8.0]);
    }
}
