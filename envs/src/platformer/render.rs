//! Drawing the side-scroller from a snapshot: tiles and sprites of our own
//! (simple shapes, no artwork of the original game), in three themes.
//!
//! Everything is drawn as palette indices through one [`Sampler`], which says
//! which world pixel each output pixel shows: the identity for full-size colour
//! frames, a nearest-neighbour grid for the 84x84 observation. So the picture a
//! person sees and the one the agent sees are the same drawing.

use super::engine::{Kind, Layout, SCREEN_W, TILE};
use crate::level::{Theme, Tile};
use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// Height of the visible screen in pixels (the original's 240), bottom-aligned
/// with the level.
pub const SCREEN_H: i32 = 240;

/// Everything that is drawn in one frame.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Snapshot {
    /// Left edge of the screen, pixels.
    pub camera: i32,
    /// The player's sprite top-left, pixels, and pose.
    pub player: (i32, i32),
    pub facing_left: bool,
    pub sprites: Vec<Sprite>,
    /// How many of the world's tile changes had happened.
    pub changes: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sprite {
    pub kind: Kind,
    pub x: i32,
    pub y: i32,
    pub winged: bool,
}

/// Which world pixel each output pixel shows.
pub struct Sampler {
    pub xs: Vec<i32>,
    pub ys: Vec<i32>,
}

impl Sampler {
    /// `out_w x out_h` pixels showing the world rectangle at `(left, top)` of
    /// `w x h` pixels, each output pixel taking the world pixel at its centre.
    pub fn new(left: i32, top: i32, w: i32, h: i32, out_w: usize, out_h: usize) -> Self {
        let axis = |origin: i32, span: i32, n: usize| {
            (0..n as i64)
                .map(|i| origin + ((2 * i + 1) * i64::from(span) / (2 * n as i64)) as i32)
                .collect()
        };
        Sampler {
            xs: axis(left, w, out_w),
            ys: axis(top, h, out_h),
        }
    }

    /// The screen (camera view) of a level, at `out x out` pixels or full size.
    pub fn screen(layout: &Layout, camera: i32, out_w: usize, out_h: usize) -> Self {
        Self::new(camera, view_top(layout), SCREEN_W, SCREEN_H, out_w, out_h)
    }

    /// Output columns (or rows) whose world pixel lies in `[lo, hi)`.
    fn span(axis: &[i32], lo: i32, hi: i32) -> std::ops::Range<usize> {
        let a = axis.partition_point(|&v| v < lo);
        let b = axis.partition_point(|&v| v < hi);
        a..b
    }
}

/// World `y` of the screen's top: the screen shows the bottom 240 pixels.
pub fn view_top(layout: &Layout) -> i32 {
    layout.height_px() - SCREEN_H
}

/// Draws `snap` as palette indices into `out` (`xs.len() * ys.len()`).
pub fn draw(
    layout: &Layout,
    changes: &[(u32, Tile)],
    snap: &Snapshot,
    s: &Sampler,
    out: &mut [u8],
) {
    let n = (snap.changes as usize).min(changes.len());
    draw_tiles(layout, &changes[..n], s, out);
    draw_sprites(snap, s, out);
}

/// Draws the level's tiles after `changes` (the background of a frame).
pub fn draw_tiles(layout: &Layout, changes: &[(u32, Tile)], s: &Sampler, out: &mut [u8]) {
    let w = s.xs.len();
    let atlas = atlas();
    // Which tile column and pixel each output column shows, once per frame.
    let first_col = s.xs.first().map_or(0, |x| x.div_euclid(TILE));
    let cols: Vec<(usize, usize)> =
        s.xs.iter()
            .map(|&x| {
                (
                    (x.div_euclid(TILE) - first_col) as usize,
                    x.rem_euclid(TILE) as usize,
                )
            })
            .collect();
    let span = cols.last().map_or(0, |c| c.0 + 1);
    // Where each output column reads in a row of `span` tiles' pixels.
    let offsets: Vec<usize> = cols.iter().map(|&(c, px)| c * 16 + px).collect();
    let mut row_tiles: Vec<&[u8; 256]> = Vec::with_capacity(span);
    // One pixel row across all of `row_tiles`.
    let mut pixels = vec![SKY; span * 16];
    let mut last_row = i32::MIN;
    for (j, &y) in s.ys.iter().enumerate() {
        let (row, py) = (y.div_euclid(TILE), y.rem_euclid(TILE) as usize);
        if row != last_row {
            last_row = row;
            row_tiles.clear();
            row_tiles.extend((0..span as i32).map(|c| {
                let tile = layout.tile_after(changes, first_col + c, row);
                &atlas.tiles[tile.unwrap_or(Tile::Empty) as usize]
            }));
        }
        for (dst, t) in pixels.chunks_exact_mut(16).zip(&row_tiles) {
            dst.copy_from_slice(&t[py * 16..py * 16 + 16]);
        }
        let line = &mut out[j * w..(j + 1) * w];
        for (o, &at) in line.iter_mut().zip(&offsets) {
            *o = pixels[at];
        }
    }
}

/// Draws the snapshot's sprites and the player over a drawn background.
pub fn draw_sprites(snap: &Snapshot, s: &Sampler, out: &mut [u8]) {
    let atlas = atlas();
    let plants = |k: Kind| matches!(k, Kind::Piranha | Kind::PiranhaDown);
    // Plants are drawn under the pipe: only over sky.
    for sp in snap.sprites.iter().filter(|sp| plants(sp.kind)) {
        blit(atlas.sprite(sp.kind), sp.x, sp.y, false, s, out, true);
    }
    for sp in snap.sprites.iter().filter(|sp| !plants(sp.kind)) {
        if sp.kind.is_lift() {
            fill(sp.x, sp.y, sp.kind.width(), sp.kind.height(), LIFT, s, out);
        } else {
            blit(atlas.sprite(sp.kind), sp.x, sp.y, false, s, out, false);
            if sp.winged {
                blit(&atlas.wing, sp.x - 4, sp.y, false, s, out, false);
            }
        }
    }
    let (px, py) = snap.player;
    blit(&atlas.player, px, py, snap.facing_left, s, out, false);
}

fn fill(x: i32, y: i32, w: i32, h: i32, c: u8, s: &Sampler, out: &mut [u8]) {
    let n = s.xs.len();
    for j in Sampler::span(&s.ys, y, y + h) {
        for i in Sampler::span(&s.xs, x, x + w) {
            out[j * n + i] = c;
        }
    }
}

/// Draws a sprite's non-transparent pixels; `behind` draws only over sky.
fn blit(p: &Pattern, x: i32, y: i32, mirror: bool, s: &Sampler, out: &mut [u8], behind: bool) {
    let n = s.xs.len();
    for j in Sampler::span(&s.ys, y, y + p.h) {
        let py = (s.ys[j] - y) as usize;
        for i in Sampler::span(&s.xs, x, x + p.w) {
            let mut px = (s.xs[i] - x) as usize;
            if mirror {
                px = p.w as usize - 1 - px;
            }
            let c = p.data[py * p.w as usize + px];
            let o = &mut out[j * n + i];
            if c != CLEAR && (!behind || *o == SKY) {
                *o = c;
            }
        }
    }
}

/// A colour picture of palette indices.
pub fn to_rgb(indices: &[u8], w: usize, h: usize, theme: Theme) -> RgbImage {
    let pal = palette(theme);
    let mut img = RgbImage::new(w as u32, h as u32);
    for (px, &c) in img.pixels_mut().zip(indices) {
        *px = Rgb(pal[c as usize]);
    }
    img
}

/// Gray level (0..=255) of every palette index, ITU-R 601 luma as OpenCV's
/// RGB-to-gray conversion in the Atari wrappers. Indices past the palette are 0.
pub fn gray_table(theme: Theme) -> [u8; 256] {
    let pal = palette(theme);
    let mut out = [0; 256];
    for (o, [r, g, b]) in out.iter_mut().zip(pal) {
        let y = 0.299 * f32::from(r) + 0.587 * f32::from(g) + 0.114 * f32::from(b);
        *o = y.round().clamp(0.0, 255.0) as u8;
    }
    out
}

// Palette slots. Sprites use the same colours in every theme; terrain changes.
const CLEAR: u8 = 0;
const SKY: u8 = 1;
const GROUND: u8 = 2;
const GROUND_DARK: u8 = 3;
const GROUND_LIGHT: u8 = 4;
const BRICK: u8 = 5;
const MORTAR: u8 = 6;
const QUESTION: u8 = 7;
const MARK: u8 = 8;
const USED: u8 = 9;
const BLOCK: u8 = 10;
const BLOCK_LIGHT: u8 = 11;
const BLOCK_DARK: u8 = 12;
const PIPE: u8 = 13;
const PIPE_LIGHT: u8 = 14;
const PIPE_DARK: u8 = 15;
const COIN: u8 = 16;
const CANNON: u8 = 17;
const CANNON_DARK: u8 = 18;
const PLATFORM: u8 = 19;
const DECOR: u8 = 20;
const POLE: u8 = 21;
const SPRING: u8 = 22;
const RED: u8 = 23;
const SKIN: u8 = 24;
const BLUE: u8 = 25;
const BROWN: u8 = 26;
const DARK: u8 = 27;
const GREEN: u8 = 28;
const SHELL_RED: u8 = 29;
const WHITE: u8 = 30;
const PLANT: u8 = 31;
const LIFT: u8 = 32;
const BLACK: u8 = 33;
pub const PALETTE: usize = 34;

fn palette(theme: Theme) -> [[u8; 3]; PALETTE] {
    // Terrain per theme: sky, ground (base, dark, light), brick, mortar,
    // block (base, light, dark), decor.
    let terrain: [[u8; 3]; 10] = match theme {
        Theme::Overground => [
            [120, 170, 250],
            [190, 100, 40],
            [110, 50, 20],
            [240, 180, 130],
            [200, 80, 30],
            [70, 30, 10],
            [180, 110, 60],
            [240, 190, 150],
            [90, 50, 20],
            [150, 200, 250],
        ],
        Theme::Underground => [
            [10, 10, 20],
            [40, 110, 150],
            [10, 40, 70],
            [120, 200, 230],
            [30, 90, 140],
            [5, 20, 40],
            [60, 120, 160],
            [140, 200, 230],
            [20, 50, 80],
            [30, 40, 60],
        ],
        Theme::Castle => [
            [20, 20, 20],
            [150, 150, 150],
            [70, 70, 70],
            [220, 220, 220],
            [120, 120, 130],
            [50, 50, 60],
            [170, 170, 170],
            [230, 230, 230],
            [90, 90, 90],
            [60, 40, 40],
        ],
    };
    let mut p = [[0u8; 3]; PALETTE];
    p[CLEAR as usize] = terrain[0];
    p[SKY as usize] = terrain[0];
    p[GROUND as usize] = terrain[1];
    p[GROUND_DARK as usize] = terrain[2];
    p[GROUND_LIGHT as usize] = terrain[3];
    p[BRICK as usize] = terrain[4];
    p[MORTAR as usize] = terrain[5];
    p[BLOCK as usize] = terrain[6];
    p[BLOCK_LIGHT as usize] = terrain[7];
    p[BLOCK_DARK as usize] = terrain[8];
    p[DECOR as usize] = terrain[9];
    p[QUESTION as usize] = [250, 170, 40];
    p[MARK as usize] = [120, 50, 0];
    p[USED as usize] = [140, 90, 60];
    p[PIPE as usize] = [60, 180, 60];
    p[PIPE_LIGHT as usize] = [170, 240, 120];
    p[PIPE_DARK as usize] = [10, 70, 20];
    p[COIN as usize] = [255, 215, 0];
    p[CANNON as usize] = [60, 60, 70];
    p[CANNON_DARK as usize] = [15, 15, 20];
    p[PLATFORM as usize] = [230, 120, 60];
    p[POLE as usize] = [200, 230, 200];
    p[SPRING as usize] = [230, 60, 60];
    p[RED as usize] = [220, 30, 30];
    p[SKIN as usize] = [250, 200, 150];
    p[BLUE as usize] = [40, 60, 200];
    p[BROWN as usize] = [150, 75, 30];
    p[DARK as usize] = [40, 20, 10];
    p[GREEN as usize] = [30, 160, 40];
    p[SHELL_RED as usize] = [200, 40, 60];
    p[WHITE as usize] = [255, 255, 255];
    p[PLANT as usize] = [240, 60, 80];
    p[LIFT as usize] = [240, 160, 80];
    p[BLACK as usize] = [0, 0, 0];
    p
}

struct Pattern {
    w: i32,
    h: i32,
    data: Vec<u8>,
}

impl Pattern {
    fn new(w: i32, h: i32, f: impl Fn(i32, i32) -> u8) -> Self {
        let data = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f(x, y));
        Pattern {
            w,
            h,
            data: data.collect(),
        }
    }
}

struct Atlas {
    /// One 16x16 pattern per [`Tile`], indexed by its discriminant.
    tiles: Vec<[u8; 256]>,
    player: Pattern,
    wing: Pattern,
    sprites: Vec<(Kind, Pattern)>,
}

impl Atlas {
    fn sprite(&self, kind: Kind) -> &Pattern {
        let found = self.sprites.iter().find(|(k, _)| *k == kind);
        found.map_or(&self.wing, |(_, p)| p)
    }
}

fn atlas() -> &'static Atlas {
    static ATLAS: OnceLock<Atlas> = OnceLock::new();
    ATLAS.get_or_init(build_atlas)
}

fn ellipse(x: i32, y: i32, cx2: i32, cy2: i32, rx2: i32, ry2: i32) -> bool {
    // Centre and radii in half pixels, so shapes can be centred between pixels.
    let (dx, dy) = ((2 * x + 1 - cx2) as i64, (2 * y + 1 - cy2) as i64);
    let (rx, ry) = (rx2 as i64, ry2 as i64);
    dx * dx * ry * ry + dy * dy * rx * rx <= rx * rx * ry * ry
}

fn bevel(x: i32, y: i32, base: u8, light: u8, dark: u8) -> u8 {
    if x == 0 || y == 0 {
        light
    } else if x == 15 || y == 15 {
        dark
    } else {
        base
    }
}

/// A question mark, 6x8, drawn in the middle of a block.
const QUESTION_MARK: [&str; 8] = [
    ".####.", "##..##", "....##", "...##.", "..##..", "..##..", "......", "..##..",
];

fn tile_pattern(t: Tile) -> [u8; 256] {
    let f = |x: i32, y: i32| -> u8 {
        match t {
            Tile::Empty | Tile::HiddenCoin | Tile::HiddenOneUp => SKY,
            Tile::Ground => {
                if y == 15 || x == 15 || (x + 3 * y) % 13 == 0 {
                    GROUND_DARK
                } else if y == 0 || x == 0 {
                    GROUND_LIGHT
                } else {
                    GROUND
                }
            }
            Tile::Block => bevel(x, y, BLOCK, BLOCK_LIGHT, BLOCK_DARK),
            Tile::Brick
            | Tile::BrickCoin
            | Tile::BrickCoins
            | Tile::BrickPowerup
            | Tile::BrickOneUp
            | Tile::BrickStar
            | Tile::BrickVine => {
                let seam = if (y / 4) % 2 == 0 { 7 } else { 15 };
                if y % 4 == 3 || x == seam {
                    MORTAR
                } else {
                    BRICK
                }
            }
            Tile::QuestionCoin | Tile::QuestionPowerup => {
                let (mx, my) = (x - 5, y - 4);
                let mark = (0..6).contains(&mx)
                    && (0..8).contains(&my)
                    && QUESTION_MARK[my as usize].as_bytes()[mx as usize] == b'#';
                if mark {
                    MARK
                } else {
                    bevel(x, y, QUESTION, COIN, MARK)
                }
            }
            Tile::Used => {
                if (x == 2 || x == 13) && (y == 2 || y == 13) {
                    DARK
                } else {
                    bevel(x, y, USED, BLOCK_LIGHT, DARK)
                }
            }
            Tile::Coin => {
                if ellipse(x, y, 16, 16, 8, 12) {
                    COIN
                } else {
                    SKY
                }
            }
            Tile::PipeTopLeft | Tile::PipeDownMouthLeft => pipe(x, true, y == 0 || y == 15),
            Tile::PipeTopRight | Tile::PipeDownMouthRight => pipe(x, false, y == 0 || y == 15),
            Tile::PipeLeft | Tile::PipeDownLeft => pipe(x, true, false),
            Tile::PipeRight | Tile::PipeDownRight => pipe(x, false, false),
            Tile::CannonTop => {
                if ellipse(x, y, 16, 16, 10, 10) {
                    CANNON_DARK
                } else {
                    bevel(x, y, CANNON, PIPE_DARK.min(CANNON), CANNON_DARK)
                }
            }
            Tile::CannonBody => {
                if x % 5 == 2 {
                    CANNON_DARK
                } else {
                    CANNON
                }
            }
            Tile::Platform => match y {
                0..=4 => PLATFORM,
                5 => DARK,
                _ => SKY,
            },
            Tile::Background => {
                if x % 8 == 0 {
                    DECOR
                } else {
                    SKY
                }
            }
            Tile::Flagpole => {
                if (7..9).contains(&x) {
                    POLE
                } else {
                    SKY
                }
            }
            Tile::SpringTop | Tile::SpringBottom => {
                if y % 4 < 2 && (2..14).contains(&x) {
                    SPRING
                } else if (5..11).contains(&x) {
                    DARK
                } else {
                    SKY
                }
            }
        }
    };
    let mut out = [SKY; 256];
    for y in 0..16 {
        for x in 0..16 {
            out[(y * 16 + x) as usize] = f(x, y);
        }
    }
    out
}

fn pipe(x: i32, left: bool, lip: bool) -> u8 {
    let edge = if left { x == 0 } else { x == 15 };
    if edge || lip {
        PIPE_DARK
    } else if left && (3..6).contains(&x) {
        PIPE_LIGHT
    } else {
        PIPE
    }
}

/// A plant's two leaves either side of its stem.
fn leaf(x: i32, y: i32) -> bool {
    (15..18).contains(&y) && (2..14).contains(&x) && !(7..=8).contains(&x)
}

fn build_atlas() -> Atlas {
    let tiles = ALL_TILES.iter().map(|&t| tile_pattern(t)).collect();
    let player = Pattern::new(16, 16, |x, y| match y {
        0..=3 if (3..13).contains(&x) => RED,
        4..=7 if (3..12).contains(&x) => {
            if x == 9 && y == 5 {
                DARK
            } else {
                SKIN
            }
        }
        8..=12 if (2..14).contains(&x) => {
            if (5..11).contains(&x) {
                BLUE
            } else {
                RED
            }
        }
        13..=15 if (2..7).contains(&x) || (9..14).contains(&x) => BROWN,
        _ => CLEAR,
    });
    let wing = Pattern::new(6, 8, |x, y| if x >= y / 2 && y < 6 { WHITE } else { CLEAR });
    let walker = |shell: u8| {
        Pattern::new(16, 24, move |x, y| {
            if y < 8 && ellipse(x, y, 22, 8, 8, 8) {
                if x == 12 && y == 3 { DARK } else { SKIN }
            } else if (8..21).contains(&y) && ellipse(x, y - 8, 16, 13, 14, 12) {
                if y == 14 { WHITE } else { shell }
            } else if y >= 20 && ((2..7).contains(&x) || (9..14).contains(&x)) {
                SKIN
            } else {
                CLEAR
            }
        })
    };
    let shell = Pattern::new(16, 16, |x, y| {
        if ellipse(x, y, 16, 18, 15, 13) {
            if y == 10 { WHITE } else { GREEN }
        } else {
            CLEAR
        }
    });
    let goomba = Pattern::new(16, 16, |x, y| {
        if y < 12 && ellipse(x, y, 16, 14, 16, 14) {
            if (y == 5 || y == 6) && (x == 5 || x == 10) {
                DARK
            } else if (4..8).contains(&y) && ((4..7).contains(&x) || (9..12).contains(&x)) {
                WHITE
            } else {
                BROWN
            }
        } else if y >= 12 && ((1..7).contains(&x) || (9..15).contains(&x)) {
            DARK
        } else {
            CLEAR
        }
    });
    let spiky = Pattern::new(16, 16, |x, y| {
        if y < 5 && x % 4 == 1 && y >= 1 {
            WHITE
        } else if ellipse(x, y, 16, 20, 15, 11) {
            SHELL_RED
        } else {
            CLEAR
        }
    });
    let plant = Pattern::new(16, 24, |x, y| {
        if y < 12 && ellipse(x, y, 16, 12, 14, 12) {
            if (x + y) % 5 == 0 { WHITE } else { PLANT }
        } else if y >= 12 && ((7..9).contains(&x) || leaf(x, y)) {
            GREEN
        } else {
            CLEAR
        }
    });
    let plant_down = Pattern::new(16, 24, |x, y| plant.data[((23 - y) * 16 + x) as usize]);
    let bullet = Pattern::new(16, 16, |x, y| {
        if ellipse(x, y, 16, 16, 15, 12) {
            if (5..7).contains(&x) && (5..8).contains(&y) {
                WHITE
            } else {
                BLACK
            }
        } else {
            CLEAR
        }
    });
    let hammer = Pattern::new(16, 24, |x, y| {
        if y < 4 && (3..13).contains(&x) {
            BLACK
        } else {
            walker(GREEN).data[(y * 16 + x) as usize]
        }
    });
    let lakitu = Pattern::new(16, 24, |x, y| {
        if y >= 12 && ellipse(x, y - 12, 16, 12, 16, 12) {
            WHITE
        } else if y < 12 && ellipse(x, y, 16, 14, 10, 12) {
            if y < 4 { GREEN } else { SKIN }
        } else {
            CLEAR
        }
    });
    let sprites = vec![
        (Kind::Goomba, goomba),
        (Kind::GreenKoopa, walker(GREEN)),
        (Kind::RedKoopa, walker(SHELL_RED)),
        (Kind::Shell, shell),
        (Kind::Spiky, spiky),
        (Kind::Piranha, plant),
        (Kind::PiranhaDown, plant_down),
        (Kind::Bullet, bullet),
        (Kind::HammerBro, hammer),
        (Kind::Lakitu, lakitu),
    ];
    Atlas {
        tiles,
        player,
        wing,
        sprites,
    }
}

/// Every tile, in discriminant order (so `tile as usize` indexes the atlas).
const ALL_TILES: [Tile; 31] = [
    Tile::Empty,
    Tile::Ground,
    Tile::Block,
    Tile::Brick,
    Tile::BrickCoin,
    Tile::BrickCoins,
    Tile::BrickPowerup,
    Tile::BrickOneUp,
    Tile::BrickStar,
    Tile::BrickVine,
    Tile::QuestionCoin,
    Tile::QuestionPowerup,
    Tile::HiddenCoin,
    Tile::HiddenOneUp,
    Tile::Used,
    Tile::Coin,
    Tile::PipeTopLeft,
    Tile::PipeTopRight,
    Tile::PipeLeft,
    Tile::PipeRight,
    Tile::PipeDownMouthLeft,
    Tile::PipeDownMouthRight,
    Tile::PipeDownLeft,
    Tile::PipeDownRight,
    Tile::CannonTop,
    Tile::CannonBody,
    Tile::Platform,
    Tile::Background,
    Tile::Flagpole,
    Tile::SpringTop,
    Tile::SpringBottom,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atlas_follows_tile_order() {
        for (i, t) in ALL_TILES.iter().enumerate() {
            assert_eq!(*t as usize, i);
        }
    }

    #[test]
    fn themes_differ_in_gray_and_sprites_stay_visible() {
        let gray = |t: Theme, c: u8| i32::from(gray_table(t)[c as usize]);
        assert!((gray(Theme::Overground, SKY) - gray(Theme::Underground, SKY)).abs() > 70);
        for theme in [Theme::Overground, Theme::Underground, Theme::Castle] {
            // The player and a goomba stand out from the sky.
            assert!(
                (gray(theme, RED) - gray(theme, SKY)).abs() > 25,
                "{theme:?}"
            );
            assert!(
                (gray(theme, BROWN) - gray(theme, SKY)).abs() > 25,
                "{theme:?}"
            );
        }
    }

    #[test]
    fn sampler_maps_centres_and_spans() {
        let s = Sampler::new(0, 0, 256, 240, 84, 84);
        assert_eq!(s.xs[0], 1);
        assert_eq!(*s.xs.last().expect("84"), 254);
        let span = Sampler::span(&s.xs, 16, 32);
        assert!(span.len() == 5 || span.len() == 6, "{span:?}");
        let full = Sampler::new(10, 0, 4, 1, 4, 1);
        assert_eq!(full.xs, vec![10, 11, 12, 13]);
    }
}
