//! The deterministic side-scroller: tiles, enemies and the player, one frame at
//! a time, integer arithmetic only (see [`super::physics`] for the units).
//!
//! Everything that changes lives in [`World`], which is small and serialisable:
//! the player, the camera, the *active* enemies (spawned when the camera comes
//! near, as in the original game, and dropped once far behind), the changed
//! tiles (used blocks, collected coins) and counters. The level itself is shared
//! and never changes, so a state can be stored per step and replayed exactly.
//!
//! What each glyph does is listed in the platformer module's docs.

use super::physics::{Body, Buttons, Physics, SUB};
use crate::level::{Cell, Level, Thing, Tile};
use serde::{Deserialize, Serialize};

/// Side of a tile, in pixels.
pub const TILE: i32 = 16;
/// Width of the visible screen, in pixels (the original's 256).
pub const SCREEN_W: i32 = 256;
/// The camera keeps the player at most this far right of its left edge.
pub const SCROLL_X: i32 = 112;
/// Enemies spawn once their column is this close to the screen's right edge.
const SPAWN_AHEAD: i32 = 2 * TILE;
/// ... and are dropped this far left of the screen, or below the level.
const DESPAWN_BEHIND: i32 = 4 * TILE;
/// The player's hitbox inside its 16x16 sprite.
const HIT_X0: i32 = 2;
const HIT_X1: i32 = 14;
/// Stomps need the player's feet at most this far into the enemy's top.
const STOMP_DEPTH: i32 = 8;

/// What ended an episode, or that it goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    #[default]
    Alive,
    Dead,
    Flag,
}

impl Status {
    pub fn name(self) -> &'static str {
        match self {
            Status::Alive => "alive",
            Status::Dead => "dead",
            Status::Flag => "flag",
        }
    }
}

/// Kinds of moving things.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Kind {
    Goomba,
    GreenKoopa,
    RedKoopa,
    /// A koopa's shell: still when `vx == 0`, else sliding.
    Shell,
    Spiky,
    Piranha,
    PiranhaDown,
    Bullet,
    HammerBro,
    Lakitu,
    LiftHorizontal,
    LiftVertical,
}

impl Kind {
    /// Sprite height in pixels (all are 16 wide, lifts 48).
    pub fn height(self) -> i32 {
        match self {
            Kind::GreenKoopa | Kind::RedKoopa | Kind::HammerBro | Kind::Lakitu => 24,
            Kind::Piranha | Kind::PiranhaDown => 24,
            Kind::LiftHorizontal | Kind::LiftVertical => 8,
            _ => 16,
        }
    }

    pub fn width(self) -> i32 {
        if self.is_lift() { 3 * TILE } else { TILE }
    }

    pub fn is_lift(self) -> bool {
        matches!(self, Kind::LiftHorizontal | Kind::LiftVertical)
    }

    /// Walks along the ground under gravity.
    fn walks(self) -> bool {
        matches!(
            self,
            Kind::Goomba | Kind::GreenKoopa | Kind::RedKoopa | Kind::Shell | Kind::Spiky
        )
    }

    /// Can be stomped from above (spiked and plant enemies cannot).
    fn stompable(self) -> bool {
        !matches!(self, Kind::Spiky | Kind::Piranha | Kind::PiranhaDown) && !self.is_lift()
    }
}

/// One active moving thing. Positions are the sprite's top-left, in [`SUB`] units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Entity {
    pub kind: Kind,
    pub x: i32,
    pub y: i32,
    pub vx: i32,
    pub vy: i32,
    pub winged: bool,
    /// Frame counter of the entity's own cycle (plants, lifts, hops, cannons' bullets).
    pub timer: u32,
    /// Anchor of periodic motion: a lift's centre, a plant's pipe mouth (pixels).
    pub home: i32,
    /// Defeated; removed at the end of the frame.
    pub gone: bool,
}

/// Enemy speeds and cycles, in [`SUB`] units and frames. Not measured; chosen to
/// feel like the original (goombas and koopas walk at about half a pixel a
/// frame, shells slide at three, a plant shows itself every few seconds).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Creatures {
    pub walk_speed: i32,
    pub shell_speed: i32,
    pub bullet_speed: i32,
    pub lakitu_speed: i32,
    pub gravity: i32,
    pub max_fall: i32,
    /// A winged enemy's hop speed.
    pub hop_speed: i32,
    /// Frames a piranha plant stays hidden, then up (it takes 24 frames to rise or sink).
    pub plant_hidden: u32,
    pub plant_shown: u32,
    /// A plant stays hidden while the player is this close to its pipe (pixels).
    pub plant_shy: i32,
    /// Frames between bullets from one cannon.
    pub cannon_period: u32,
    /// A cannon holds fire while the player is this close (pixels).
    pub cannon_shy: i32,
    /// Frames a lift takes for a full back-and-forth, and how far it goes each way (pixels).
    pub lift_period: u32,
    pub lift_range: i32,
    /// Frames between a hammer bro's hops.
    pub hop_period: u32,
    /// Frames after a kick during which the shell cannot hurt the kicker.
    pub kick_grace: u32,
}

impl Default for Creatures {
    fn default() -> Self {
        Self {
            walk_speed: 0x800,
            shell_speed: 0x3000,
            bullet_speed: 0x1800,
            lakitu_speed: 0x1000,
            gravity: 0x700,
            max_fall: 0x4000,
            hop_speed: 0x3000,
            plant_hidden: 90,
            plant_shown: 90,
            plant_shy: 40,
            cannon_period: 180,
            cannon_shy: 3 * TILE,
            lift_period: 192,
            lift_range: 3 * TILE,
            hop_period: 120,
            kick_grace: 8,
        }
    }
}

/// Everything about a running episode that changes, besides the level.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct World {
    pub body: Body,
    /// Left edge of the screen, in pixels; it only moves right.
    pub camera: i32,
    pub entities: Vec<Entity>,
    /// Index into [`Layout::spawns`] of the next thing to spawn.
    pub next_spawn: u32,
    /// Tiles changed so far, in order: (cell index, new tile).
    pub changes: Vec<(u32, Tile)>,
    pub frame: u32,
    pub coins: u32,
    pub status: Status,
    /// Frames left in which a just-kicked shell spares the player.
    pub grace: u32,
    /// The lift the player stands on, as an index into `entities`.
    pub riding: Option<u32>,
}

/// A level prepared for play: the immutable part of the world.
#[derive(Debug, Clone)]
pub struct Layout {
    pub level: Level,
    /// Tiles, row-major, for collision lookups.
    pub tiles: Vec<Tile>,
    /// Things to spawn, ordered by column: (column, row, thing).
    pub spawns: Vec<(i32, i32, Thing)>,
    /// Cannon tops: (column, row).
    pub cannons: Vec<(i32, i32)>,
    /// Column of the exit: the `F` mark, else the flagpole, else the last column.
    pub exit_column: i32,
    /// Where the player starts: sprite left and top, in pixels.
    pub start: (i32, i32),
}

impl Layout {
    pub fn new(level: Level) -> Self {
        let w = level.width;
        let tiles: Vec<Tile> = level.cells.iter().map(|c| c.tile()).collect();
        let mut spawns = Vec::new();
        let mut cannons = Vec::new();
        let mut exit = None;
        let mut pole = None;
        for col in 0..w {
            for row in 0..level.height {
                let (c, r) = (col as i32, row as i32);
                match level.at(row, col) {
                    Cell::Thing(Thing::Exit) => exit = exit.or(Some(c)),
                    Cell::Thing(Thing::Start) => {}
                    Cell::Thing(t) => spawns.push((c, r, t)),
                    Cell::Tile(Tile::Flagpole) => pole = pole.or(Some(c)),
                    Cell::Tile(Tile::CannonTop) => cannons.push((c, r)),
                    Cell::Tile(_) => {}
                }
            }
        }
        let (row, col) = level.start();
        let exit_column = exit.or(pole).unwrap_or(w as i32 - 1);
        Layout {
            start: (col as i32 * TILE + 8, row as i32 * TILE),
            tiles,
            spawns,
            cannons,
            exit_column,
            level,
        }
    }

    pub fn width_px(&self) -> i32 {
        self.level.width as i32 * TILE
    }

    pub fn height_px(&self) -> i32 {
        self.level.height as i32 * TILE
    }

    /// A fresh world at the start of the level.
    pub fn start_world(&self, creatures: &Creatures) -> World {
        let (x, y) = self.start;
        let mut world = World {
            body: Body::standing(x * SUB, y * SUB),
            camera: 0,
            entities: Vec::new(),
            next_spawn: 0,
            changes: Vec::new(),
            frame: 0,
            coins: 0,
            status: Status::Alive,
            grace: 0,
            riding: None,
        };
        world.camera = (x - SCROLL_X).clamp(0, self.max_camera());
        // Standing if the start is right on top of something solid.
        let feet = y + TILE;
        let cols = [
            (x + HIT_X0).div_euclid(TILE),
            (x + HIT_X1 - 1).div_euclid(TILE),
        ];
        world.body.on_ground =
            feet % TILE == 0 && cols.iter().any(|&c| self.solid(&world, c, feet / TILE));
        self.spawn(&mut world, creatures);
        world
    }

    fn max_camera(&self) -> i32 {
        (self.width_px() - SCREEN_W).max(0)
    }

    /// The start world with the camera at `camera`, every creature where it
    /// starts (as a still scene of the level draws them) and the player at
    /// rest with its sprite's top-left at level pixel `(x, y)`: the world a
    /// placed agent would be in. `None` where the player's body would be
    /// inside something solid.
    pub fn placed_world(
        &self,
        creatures: &Creatures,
        camera: i32,
        (x, y): (i32, i32),
    ) -> Option<World> {
        let cols = [
            (x + HIT_X0).div_euclid(TILE),
            (x + HIT_X1 - 1).div_euclid(TILE),
        ];
        let rows = [(y + 2).div_euclid(TILE), (y + TILE - 1).div_euclid(TILE)];
        let mut world = self.start_world(creatures);
        if cols
            .iter()
            .any(|&c| rows.iter().any(|&r| self.solid(&world, c, r)))
        {
            return None;
        }
        world.camera = camera.clamp(0, self.max_camera());
        world.entities = self.all_things(&world, creatures);
        world.next_spawn = self.spawns.len() as u32;
        world.body = Body::standing(x * SUB, y * SUB);
        let feet = y + TILE;
        world.body.on_ground =
            feet % TILE == 0 && cols.iter().any(|&c| self.solid(&world, c, feet / TILE));
        Some(world)
    }

    /// The tile at a cell in `world` (changed tiles first), `None` outside the level.
    pub fn tile(&self, world: &World, col: i32, row: i32) -> Option<Tile> {
        self.tile_after(&world.changes, col, row)
    }

    /// The tile at a cell after the given changes.
    pub fn tile_after(&self, changes: &[(u32, Tile)], col: i32, row: i32) -> Option<Tile> {
        if col < 0 || row < 0 || col >= self.level.width as i32 || row >= self.level.height as i32 {
            return None;
        }
        let i = (row as usize * self.level.width + col as usize) as u32;
        let changed = changes.iter().rev().find(|(j, _)| *j == i).map(|c| c.1);
        Some(changed.unwrap_or(self.tiles[i as usize]))
    }

    /// Whether a cell blocks movement. Outside the level, the sides are walls,
    /// above is open sky and below is the pit.
    fn solid(&self, world: &World, col: i32, row: i32) -> bool {
        if col < 0 || col >= self.level.width as i32 {
            return true;
        }
        self.tile(world, col, row).is_some_and(is_solid)
    }

    fn set_tile(&self, world: &mut World, col: i32, row: i32, tile: Tile) {
        let i = (row as usize * self.level.width + col as usize) as u32;
        world.changes.push((i, tile));
    }

    /// Advances one frame with the given buttons held.
    pub fn frame(&self, world: &mut World, physics: &Physics, creatures: &Creatures, b: Buttons) {
        if world.status != Status::Alive {
            return;
        }
        world.frame = world.frame.wrapping_add(1);
        let carried = self.move_entities(world, creatures);
        self.move_player(world, physics, b, carried);
        self.collect_coins(world);
        self.interact(world, physics, creatures);
        self.fire_cannons(world, creatures);
        self.spawn(world, creatures);
        let x = world.body.x / SUB;
        if x + HIT_X1 >= self.exit_column * TILE + 8 {
            world.status = Status::Flag;
        } else if world.body.y / SUB >= self.height_px() {
            world.status = Status::Dead;
        }
    }

    fn move_player(&self, world: &mut World, physics: &Physics, b: Buttons, carried: (i32, i32)) {
        let mut body = world.body;
        if world.riding.is_some() {
            body.x += carried.0;
            body.y += carried.1;
        }
        physics.control(&mut body, b);
        // Horizontal, then vertical, each against the tiles.
        body.x += body.vx;
        let (top, bottom) = (body.y / SUB, (body.y / SUB) + TILE);
        let rows = (top + 2).div_euclid(TILE)..=(bottom - 3).div_euclid(TILE);
        if body.vx > 0 {
            let col = (body.x / SUB + HIT_X1 - 1).div_euclid(TILE);
            if rows.clone().any(|r| self.solid(world, col, r)) {
                body.x = (col * TILE - HIT_X1) * SUB;
                body.vx = 0;
            }
        } else if body.vx < 0 {
            let col = (body.x / SUB + HIT_X0).div_euclid(TILE);
            if rows.clone().any(|r| self.solid(world, col, r)) {
                body.x = ((col + 1) * TILE - HIT_X0) * SUB;
                body.vx = 0;
            }
        }
        // The screen's left edge is a wall.
        if body.x / SUB + HIT_X0 < world.camera {
            body.x = (world.camera - HIT_X0) * SUB;
            body.vx = body.vx.max(0);
        }
        let feet_before = feet_of(body.y);
        body.y += body.vy;
        let (x0, x1) = (body.x / SUB + HIT_X0, body.x / SUB + HIT_X1 - 1);
        let cols = [x0.div_euclid(TILE), x1.div_euclid(TILE)];
        let mut landed = false;
        world.riding = None;
        if body.vy >= 0 {
            let feet = feet_of(body.y);
            let row = (feet - 1).div_euclid(TILE);
            let surface = row * TILE;
            let lands_on = |c: i32| match self.tile(world, c, row) {
                Some(Tile::Platform) => feet_before <= surface,
                Some(t) => is_solid(t),
                None => false,
            };
            if feet_before <= surface + 4 && cols.iter().any(|&c| lands_on(c)) {
                body.y = (surface - TILE) * SUB;
                let spring = cols
                    .iter()
                    .any(|&c| self.tile(world, c, row) == Some(Tile::SpringTop));
                physics.land(&mut body);
                if spring {
                    body.vy = -physics.spring_speed;
                    body.jumping = true;
                    body.on_ground = false;
                    body.class = 0;
                }
                landed = true;
            } else if let Some(i) = self.lift_under(world, x0, x1, feet_before, feet) {
                let lift = world.entities[i];
                body.y = lift.y - TILE * SUB;
                physics.land(&mut body);
                world.riding = Some(i as u32);
                landed = true;
            }
        } else {
            let head = body.y / SUB;
            let row = head.div_euclid(TILE);
            let bumps = |c: i32| {
                self.tile(world, c, row)
                    .is_some_and(|t| is_solid(t) || is_hidden(t))
            };
            if cols.iter().any(|&c| bumps(c)) {
                body.y = (row + 1) * TILE * SUB;
                body.vy = 0;
                body.jumping = false;
                // The block under the player's middle takes the bump, else the other one.
                let mid = (body.x / SUB + TILE / 2).div_euclid(TILE);
                let col = if bumps(mid) {
                    mid
                } else if bumps(cols[0]) {
                    cols[0]
                } else {
                    cols[1]
                };
                world.body = body;
                self.bump(world, col, row);
                body = world.body;
            }
        }
        if !landed {
            physics.leave_ground(&mut body);
        }
        physics.gravity(&mut body, b.a);
        world.body = body;
        let target = body.x / SUB - SCROLL_X;
        world.camera = world.camera.max(target.min(self.max_camera()));
    }

    /// The lift whose top the player's feet crossed this frame.
    fn lift_under(&self, world: &World, x0: i32, x1: i32, before: i32, feet: i32) -> Option<usize> {
        world.entities.iter().position(|e| {
            let (ex, ey) = (e.x / SUB, e.y / SUB);
            e.kind.is_lift()
                && x1 >= ex
                && x0 < ex + e.kind.width()
                && before <= ey + 2
                && feet >= ey
        })
    }

    /// A block hit from below: used blocks pay out, enemies on top are knocked out.
    fn bump(&self, world: &mut World, col: i32, row: i32) {
        let Some(tile) = self.tile(world, col, row) else {
            return;
        };
        let (becomes, coin) = match tile {
            Tile::QuestionCoin | Tile::BrickCoin | Tile::BrickCoins | Tile::HiddenCoin => {
                (Some(Tile::Used), true)
            }
            Tile::QuestionPowerup
            | Tile::BrickPowerup
            | Tile::BrickOneUp
            | Tile::BrickStar
            | Tile::BrickVine
            | Tile::HiddenOneUp => (Some(Tile::Used), false),
            _ => (None, false),
        };
        if let Some(t) = becomes {
            self.set_tile(world, col, row, t);
        }
        world.coins += u32::from(coin);
        let (left, top) = (col * TILE, row * TILE);
        for e in world.entities.iter_mut() {
            let (ex, feet) = (e.x / SUB, e.y / SUB + e.kind.height());
            if e.kind.walks() && (feet - top).abs() <= 2 && ex + TILE > left && ex < left + TILE {
                e.bumped();
            }
        }
        world.entities.retain(|e| !e.gone);
    }

    fn collect_coins(&self, world: &mut World) {
        let (x, y) = (world.body.x / SUB, world.body.y / SUB);
        for row in [y.div_euclid(TILE), (y + TILE - 1).div_euclid(TILE)] {
            for col in [
                (x + HIT_X0).div_euclid(TILE),
                (x + HIT_X1 - 1).div_euclid(TILE),
            ] {
                if self.tile(world, col, row) == Some(Tile::Coin) {
                    self.set_tile(world, col, row, Tile::Empty);
                    world.coins += 1;
                }
            }
        }
    }

    /// Moves every active thing; returns how far the lift being ridden moved.
    fn move_entities(&self, world: &mut World, c: &Creatures) -> (i32, i32) {
        let mut carried = (0, 0);
        let player_x = world.body.x / SUB + TILE / 2;
        let riding = world.riding;
        let mut entities = std::mem::take(&mut world.entities);
        for (i, e) in entities.iter_mut().enumerate() {
            e.timer = e.timer.wrapping_add(1);
            let before = (e.x, e.y);
            match e.kind {
                k if k.walks() => self.walk(world, e, c),
                Kind::Piranha | Kind::PiranhaDown => {
                    let near = (player_x - (e.x / SUB + TILE / 2)).abs() < c.plant_shy;
                    if near && plant_rise(e.timer, c) == 0 {
                        e.timer = 0;
                    }
                    let rise = plant_rise(e.timer, c);
                    e.y = if e.kind == Kind::Piranha {
                        (e.home - rise) * SUB
                    } else {
                        (e.home - 24 + rise) * SUB
                    };
                }
                Kind::Bullet => e.x += e.vx,
                Kind::HammerBro => {
                    if e.timer % c.hop_period == 0 && e.vy == 0 {
                        e.vy = -c.hop_speed;
                    }
                    self.fall(world, e, c);
                }
                Kind::Lakitu => {
                    let dx = player_x - (e.x / SUB + TILE / 2);
                    e.x += dx.signum() * c.lakitu_speed.min(dx.abs() * SUB);
                }
                Kind::LiftHorizontal | Kind::LiftVertical => {
                    let offset = triangle(e.timer, c.lift_period, c.lift_range);
                    if e.kind == Kind::LiftHorizontal {
                        e.x = (e.home + offset) * SUB;
                    } else {
                        e.y = (e.home + offset) * SUB;
                    }
                }
                _ => {}
            }
            if riding == Some(i as u32) {
                carried = (e.x - before.0, e.y - before.1);
            }
        }
        // Sliding shells knock out what they touch.
        for i in 0..entities.len() {
            if entities[i].kind != Kind::Shell || entities[i].vx == 0 {
                continue;
            }
            let shell = entities[i].hitbox();
            for (j, other) in entities.iter_mut().enumerate() {
                if j != i && !other.kind.is_lift() && overlap(shell, other.hitbox()) {
                    other.knock_out();
                }
            }
        }
        let left = world.camera - DESPAWN_BEHIND;
        let bottom = self.height_px();
        let right = world.camera + SCREEN_W + DESPAWN_BEHIND;
        let keep = |e: &Entity| {
            let (x, y) = (e.x / SUB, e.y / SUB);
            !e.gone
                && x + e.kind.width() >= left
                && y < bottom
                && (e.kind != Kind::Bullet || x < right)
        };
        if riding.is_some_and(|i| !entities.get(i as usize).is_some_and(keep)) {
            world.riding = None;
        }
        // Keep the ridden lift's index valid across removals.
        if let Some(i) = world.riding {
            let before = entities.get(..i as usize).unwrap_or(&[]);
            let removed = before.iter().filter(|e| !keep(e)).count();
            world.riding = Some(i.saturating_sub(removed as u32));
        }
        entities.retain(keep);
        world.entities = entities;
        carried
    }

    /// A walker's step: gravity, ground, walls, ledges (red koopas turn at them).
    fn walk(&self, world: &World, e: &mut Entity, c: &Creatures) {
        let on_ground = self.fall(world, e, c);
        if e.winged && on_ground {
            e.vy = -c.hop_speed;
        }
        if e.vx == 0 {
            return;
        }
        let (x, y) = (e.x / SUB, e.y / SUB);
        let feet_row = (y + e.kind.height()).div_euclid(TILE);
        let body_row = (y + e.kind.height() - 1).div_euclid(TILE);
        let ahead = if e.vx > 0 { x + TILE } else { x - 1 };
        let col = ahead.div_euclid(TILE);
        let ledge = e.kind == Kind::RedKoopa
            && on_ground
            && !e.winged
            && !self.solid(
                world,
                (x + if e.vx > 0 { TILE } else { 0 }).div_euclid(TILE),
                feet_row,
            );
        if self.solid(world, col, body_row) || ledge {
            e.vx = -e.vx;
        } else {
            e.x += e.vx;
        }
    }

    /// Gravity and landing on solid tiles; whether the thing stands on ground.
    fn fall(&self, world: &World, e: &mut Entity, c: &Creatures) -> bool {
        e.vy = (e.vy + c.gravity).min(c.max_fall);
        let x = e.x / SUB;
        let feet = (e.y + e.vy + e.kind.height() * SUB + SUB - 1).div_euclid(SUB);
        let row = (feet - 1).div_euclid(TILE);
        let cols = [(x + 2).div_euclid(TILE), (x + TILE - 3).div_euclid(TILE)];
        if e.vy > 0 && cols.iter().any(|&col| self.solid(world, col, row)) {
            e.y = (row * TILE - e.kind.height()) * SUB;
            e.vy = 0;
            true
        } else {
            e.y += e.vy;
            false
        }
    }

    /// The player against every active thing: stomps, kicks, and deaths.
    fn interact(&self, world: &mut World, physics: &Physics, c: &Creatures) {
        world.grace = world.grace.saturating_sub(1);
        let b = world.body;
        let (px, py) = (b.x / SUB, b.y / SUB);
        let player = (px + HIT_X0, py + 2, px + HIT_X1, py + TILE);
        let feet = py + TILE;
        let mut bounce = false;
        let mut dead = false;
        for e in world.entities.iter_mut() {
            if e.kind.is_lift() || !e.visible() || !overlap(player, e.hitbox()) {
                continue;
            }
            let top = e.y / SUB;
            let from_above = b.vy > 0 && feet - top <= STOMP_DEPTH;
            match e.kind {
                Kind::Shell if e.vx == 0 => {
                    if from_above {
                        bounce = true;
                    }
                    let dir = if b.x + 8 * SUB < e.x + 8 * SUB { 1 } else { -1 };
                    e.vx = dir * c.shell_speed;
                    e.x += dir * 4 * SUB;
                    world.grace = c.kick_grace;
                }
                _ if from_above && e.kind.stompable() => {
                    bounce = true;
                    e.stomp();
                }
                Kind::Shell if world.grace > 0 => {}
                _ => dead = true,
            }
        }
        world.entities.retain(|e| !e.gone);
        if dead && !bounce {
            world.status = Status::Dead;
        } else if bounce {
            world.body.vy = -physics.stomp_bounce;
            world.body.jumping = true;
            world.body.on_ground = false;
        }
    }

    fn fire_cannons(&self, world: &mut World, c: &Creatures) {
        let player_x = world.body.x / SUB;
        for &(col, row) in &self.cannons {
            let x = col * TILE;
            let on_screen = x >= world.camera && x < world.camera + SCREEN_W;
            let phase = world.frame.wrapping_add(col as u32 * 37) % c.cannon_period;
            if on_screen && phase == 0 && (player_x - x).abs() > c.cannon_shy {
                let dir = if player_x < x { -1 } else { 1 };
                world.entities.push(Entity {
                    kind: Kind::Bullet,
                    x: (x + dir * TILE) * SUB,
                    y: row * TILE * SUB,
                    vx: dir * c.bullet_speed,
                    vy: 0,
                    winged: false,
                    timer: 0,
                    home: 0,
                    gone: false,
                });
            }
        }
    }

    /// The active things and, where they will appear, those not spawned yet
    /// (to draw a whole level).
    pub fn all_things(&self, world: &World, c: &Creatures) -> Vec<Entity> {
        let pending = self.spawns.iter().skip(world.next_spawn as usize);
        let later = pending.filter_map(|&(col, row, t)| Entity::spawned(t, col, row, c));
        world.entities.iter().copied().chain(later).collect()
    }

    /// Brings in the things whose column the screen has come near.
    fn spawn(&self, world: &mut World, c: &Creatures) {
        let reach = world.camera + SCREEN_W + SPAWN_AHEAD;
        while let Some(&(col, row, thing)) = self.spawns.get(world.next_spawn as usize) {
            if col * TILE > reach {
                break;
            }
            world.next_spawn += 1;
            if let Some(e) = Entity::spawned(thing, col, row, c) {
                world.entities.push(e);
            }
        }
    }
}

/// One past the lowest pixel row a 16-pixel-tall body at `y` (sub-pixel
/// units) covers: a body a fraction of a pixel into the ground touches it.
fn feet_of(y: i32) -> i32 {
    (y + TILE * SUB + SUB - 1).div_euclid(SUB)
}

/// Whether a tile blocks movement (from every side; platforms only from above).
pub fn is_solid(t: Tile) -> bool {
    t.supports() && t != Tile::Platform
}

/// Invisible blocks: passable, but a head-bump from below reveals them.
fn is_hidden(t: Tile) -> bool {
    matches!(t, Tile::HiddenCoin | Tile::HiddenOneUp)
}

/// How far a piranha plant stands out of its pipe at a point in its cycle.
fn plant_rise(timer: u32, c: &Creatures) -> i32 {
    let t = timer % (c.plant_hidden + c.plant_shown + 48);
    if t < c.plant_hidden {
        0
    } else if t < c.plant_hidden + 24 {
        (t - c.plant_hidden) as i32
    } else if t < c.plant_hidden + 24 + c.plant_shown {
        24
    } else {
        (c.plant_hidden + c.plant_shown + 48 - t) as i32
    }
}

/// A symmetric back-and-forth: 0 at t = 0, +range at a quarter, -range at three quarters.
fn triangle(timer: u32, period: u32, range: i32) -> i32 {
    let p = period.max(4) as i32;
    let t = (timer % period.max(4)) as i32;
    let q = p / 4;
    if t < q {
        range * t / q
    } else if t < 3 * q {
        range * (2 * q - t) / q
    } else {
        range * (t - 4 * q) / q
    }
}

impl Entity {
    /// The entity for a level's thing at a cell, standing on the cell's floor.
    fn spawned(thing: Thing, col: i32, row: i32, c: &Creatures) -> Option<Entity> {
        let (kind, winged) = match thing {
            Thing::Start | Thing::Exit => return None,
            Thing::Goomba => (Kind::Goomba, false),
            Thing::WingedGoomba => (Kind::Goomba, true),
            Thing::GreenKoopa => (Kind::GreenKoopa, false),
            Thing::WingedGreenKoopa => (Kind::GreenKoopa, true),
            Thing::RedKoopa => (Kind::RedKoopa, false),
            Thing::WingedRedKoopa => (Kind::RedKoopa, true),
            Thing::Spiky => (Kind::Spiky, false),
            Thing::WingedSpiky => (Kind::Spiky, true),
            Thing::HammerBro => (Kind::HammerBro, false),
            Thing::Lakitu => (Kind::Lakitu, false),
            Thing::Piranha => (Kind::Piranha, false),
            Thing::PiranhaDown => (Kind::PiranhaDown, false),
            Thing::LiftHorizontal => (Kind::LiftHorizontal, false),
            Thing::LiftVertical => (Kind::LiftVertical, false),
        };
        let (x, y, home) = match kind {
            // Plants sit centred on a two-tile pipe, hidden inside it.
            Kind::Piranha => (col * TILE + 8, (row + 1) * TILE, (row + 1) * TILE),
            Kind::PiranhaDown => (col * TILE + 8, row * TILE - 24, row * TILE),
            Kind::LiftHorizontal => (col * TILE, row * TILE + 8, col * TILE),
            Kind::LiftVertical => (col * TILE, row * TILE + 8, row * TILE + 8),
            Kind::Lakitu => (col * TILE, row * TILE, 0),
            _ => (col * TILE, (row + 1) * TILE - kind.height(), 0),
        };
        let vx = if kind.walks() { -c.walk_speed } else { 0 };
        Some(Entity {
            kind,
            x: x * SUB,
            y: y * SUB,
            vx,
            vy: 0,
            winged,
            timer: 0,
            home,
            gone: false,
        })
    }

    /// Hitbox in pixels: `(x0, y0, x1, y1)`, half-open.
    fn hitbox(&self) -> (i32, i32, i32, i32) {
        let (x, y) = (self.x / SUB, self.y / SUB);
        (
            x + 2,
            y + 4,
            x + self.kind.width() - 2,
            y + self.kind.height(),
        )
    }

    /// Plants inside their pipe neither show nor hurt.
    fn visible(&self) -> bool {
        let y = self.y / SUB;
        match self.kind {
            Kind::Piranha => y < self.home,
            Kind::PiranhaDown => y > self.home - 24,
            _ => true,
        }
    }

    /// What a stomp does: wings come off first; goombas and the like are
    /// defeated; a koopa retreats into its shell; a sliding shell stops.
    fn stomp(&mut self) {
        if self.winged {
            self.winged = false;
            self.vy = 0;
            return;
        }
        match self.kind {
            Kind::GreenKoopa | Kind::RedKoopa => {
                self.kind = Kind::Shell;
                self.y += 8 * SUB;
                self.vx = 0;
            }
            Kind::Shell => self.vx = 0,
            _ => self.gone = true,
        }
    }

    /// Hit by a sliding shell: defeated outright.
    fn knock_out(&mut self) {
        self.gone = true;
    }

    /// Bumped from below: koopas flip into their shells, the rest are defeated.
    fn bumped(&mut self) {
        match self.kind {
            Kind::GreenKoopa | Kind::RedKoopa => {
                self.kind = Kind::Shell;
                self.y += 8 * SUB;
                self.vx = 0;
                self.winged = false;
            }
            _ => self.gone = true,
        }
    }
}

fn overlap(a: (i32, i32, i32, i32), b: (i32, i32, i32, i32)) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}
