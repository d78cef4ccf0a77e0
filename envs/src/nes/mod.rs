//! The real Super Mario Bros as a second Mario backend, on our own in-process
//! console (`machine.rs`, `cpu.rs`, `ppu.rs`; no audio), with
//! gym-super-mario-bros 7.4.0's semantics, so the paper's own setting runs in
//! the same system. tetanes-core, cycle-accurate and several times slower,
//! is the reference the tests hold it to (the server's `nes.rs`) and its
//! palette gives the colours.
//!
//! **Frames** ([`Console`]) are nes-py's: one frame is exactly 29,781 CPU
//! cycles with the controller byte held (nes-py's bit order, which is the
//! pad's shift order), counted across frames so the boundary never drifts
//! by more than one instruction. The console is set up as nes-py's: NTSC
//! (the shipped ROM's header says PAL), power-on RAM all zeros.
//! [`Console::boot`] skips the start screen and selects the stage as
//! gym-super-mario-bros does, and [`Console::gym_step`] is its
//! raw single-stage `step`: the frame, the episode end (dying, dead or the
//! flag) and, when the episode goes on, the skipped area-change and "busy"
//! frames. [`MarioRam`] reads the same RAM addresses for `info`.
//!
//! **Agent steps** ([`NesMario`]) are the Mario-like world's wrappers, so both
//! backends look alike to SAP: the paper's five RIGHT_ONLY actions, 4 frames a
//! step (fewer when the episode ends inside it), sticky actions 0.2 drawn from
//! the reset seed, the reward the change of `x_pos`, and an observation of the
//! last four steps, each the pixel-wise max of its last two frames in gray,
//! area-averaged to 84x84, values in `[0, 1]`.
//!
//! The ROM is never part of the project: the user gives its path (see
//! [`rom_path`]); gym-super-mario-bros ships one.

use crate::Invalid;
use crate::{AgentPosition, Env, EnvError, EnvSpec, Info, Observation, Outcome};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod cpu;
mod machine;
mod ppu;

use machine::Machine;

/// The environment variable that names the ROM when no flag does.
pub const ROM_ENV: &str = "SAP_SMB_ROM";
/// CPU cycles in one nes-py frame.
pub const CYCLES_PER_FRAME: i64 = 29_781;
/// How many cycles at the end of a frame [`Draw::Tail`] draws: more than any
/// instruction (with the interrupt it may take) runs over a boundary.
const TAIL_CYCLES: u64 = 200;
pub const SCREEN_W: usize = 256;
pub const SCREEN_H: usize = 240;
/// Observation side and stack depth: the Mario-like world's.
pub use crate::platformer::{OBS, STACK};

/// The paper's actions (gym-super-mario-bros' RIGHT_ONLY, in its order).
pub const ACTION_NAMES: [&str; 5] = ["NOOP", "right", "right+A", "right+B", "right+A+B"];
const A: u8 = 0x01;
const B: u8 = 0x02;
const START: u8 = 0x08;
const RIGHT: u8 = 0x80;

/// The controller byte of each action.
pub const fn action_buttons(action: usize) -> u8 {
    match action {
        1 => RIGHT,
        2 => RIGHT | A,
        3 => RIGHT | B,
        4 => RIGHT | A | B,
        _ => 0,
    }
}

/// Problems opening the game; each says what to do about it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NesError {
    #[error(
        "no Super Mario Bros ROM given: pass --rom PATH or set {ROM_ENV} (the PyPI package \
         gym-super-mario-bros 7.4.0 ships one: `python -c \"import gym_super_mario_bros, os; \
         print(os.path.dirname(gym_super_mario_bros.__file__))\"`, then _roms/super-mario-bros.nes)"
    )]
    NoRom,
    #[error("cannot read the ROM {path}: {reason}")]
    Unreadable { path: String, reason: String },
    #[error("{0} is not a Super Mario Bros ROM: {1}")]
    NotSmb(String, String),
    #[error("unknown stage `{0}`: use smb-W-S with world W in 1..=8 and stage S in 1..=4")]
    Stage(String),
    #[error("the emulator stopped: {0}")]
    Emulator(String),
    #[error("the console stopped: {0}")]
    Console(#[from] machine::Fault),
}

/// The ROM's path: `flag` if given, else [`ROM_ENV`].
pub fn rom_path(flag: Option<&Path>) -> Result<PathBuf, NesError> {
    match flag {
        Some(p) => Ok(p.to_path_buf()),
        None => std::env::var_os(ROM_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .ok_or(NesError::NoRom),
    }
}

/// A checked ROM image (shared by every console of a run).
#[derive(Debug, Clone)]
pub struct Rom(Arc<Vec<u8>>);

impl Rom {
    /// The iNES header must say NROM with 32 KiB of program and 8 KiB of
    /// character memory: what Super Mario Bros is.
    pub fn from_bytes(name: &str, bytes: Vec<u8>) -> Result<Self, NesError> {
        let bad = |why: &str| NesError::NotSmb(name.to_string(), why.to_string());
        if bytes.len() < 16 || &bytes[..4] != b"NES\x1a" {
            return Err(bad("no iNES header"));
        }
        let mapper = (bytes[6] >> 4) | (bytes[7] & 0xf0);
        if bytes[4] != 2 || bytes[5] != 1 || mapper != 0 {
            return Err(bad(&format!(
                "{} x 16 KiB program, {} x 8 KiB character memory, mapper {mapper} \
                 (Super Mario Bros: 2, 1, mapper 0)",
                bytes[4], bytes[5]
            )));
        }
        if bytes.len() < 16 + 2 * 16384 + 8192 {
            return Err(bad("shorter than its header says"));
        }
        Ok(Rom(Arc::new(bytes)))
    }

    /// The iNES image.
    pub fn bytes(&self) -> &[u8] {
        &self.0
    }

    pub fn read(path: &Path) -> Result<Self, NesError> {
        let bytes = std::fs::read(path).map_err(|e| NesError::Unreadable {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_bytes(&path.display().to_string(), bytes)
    }
}

/// A stage as gym-super-mario-bros names it: world, stage and the area the
/// game loads for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stage {
    pub world: u8,
    pub stage: u8,
}

impl Stage {
    /// `smb-1-1` .. `smb-8-4`.
    pub fn parse(name: &str) -> Result<Self, NesError> {
        let bad = || NesError::Stage(name.to_string());
        let rest = name.strip_prefix("smb-").ok_or_else(bad)?;
        let (w, s) = rest.split_once('-').ok_or_else(bad)?;
        let world: u8 = w.parse().map_err(|_| bad())?;
        let stage: u8 = s.parse().map_err(|_| bad())?;
        if !(1..=8).contains(&world) || !(1..=4).contains(&stage) {
            return Err(bad());
        }
        Ok(Stage { world, stage })
    }

    pub fn name(self) -> String {
        format!("smb-{}-{}", self.world, self.stage)
    }

    /// The area number: worlds 1, 2, 4 and 7 have an extra area (the pipe
    /// intro) before their stages 2-4.
    pub fn area(self) -> u8 {
        if matches!(self.world, 1 | 2 | 4 | 7) && self.stage >= 2 {
            self.stage + 1
        } else {
            self.stage
        }
    }
}

/// gym-super-mario-bros' reads of the game's RAM.
#[derive(Debug, Clone, Copy)]
pub struct MarioRam<'a>(pub &'a [u8]);

impl MarioRam<'_> {
    fn digits(&self, at: usize, n: usize) -> u32 {
        self.0[at..at + n]
            .iter()
            .fold(0, |v, &d| v * 10 + u32::from(d))
    }
    pub fn x_pos(&self) -> i32 {
        i32::from(self.0[0x6d]) * 256 + i32::from(self.0[0x86])
    }
    pub fn y_pos(&self) -> i32 {
        let pixel = i32::from(self.0[0x3b8]);
        if self.0[0xb5] < 1 {
            255 + (255 - pixel)
        } else {
            255 - pixel
        }
    }
    pub fn life(&self) -> u8 {
        self.0[0x75a]
    }
    pub fn status(&self) -> &'static str {
        match self.0[0x756] {
            0 => "small",
            1 => "tall",
            _ => "fireball",
        }
    }
    pub fn world(&self) -> u8 {
        self.0[0x75f] + 1
    }
    pub fn stage(&self) -> u8 {
        self.0[0x75c] + 1
    }
    pub fn time(&self) -> u32 {
        self.digits(0x7f8, 3)
    }
    pub fn coins(&self) -> u32 {
        self.digits(0x7ed, 2)
    }
    pub fn score(&self) -> u32 {
        self.digits(0x7de, 6)
    }
    fn player_state(&self) -> u8 {
        self.0[0x0e]
    }
    pub fn is_dying(&self) -> bool {
        self.player_state() == 0x0b || self.0[0xb5] > 1
    }
    pub fn is_dead(&self) -> bool {
        self.player_state() == 0x06
    }
    fn is_busy(&self) -> bool {
        matches!(self.player_state(), 0x00..=0x05 | 0x07)
    }
    fn is_world_over(&self) -> bool {
        self.0[0x770] == 2
    }
    fn is_stage_over(&self) -> bool {
        // The first enemy slot holding the flagpole or Bowser decides, as in
        // gym-super-mario-bros.
        self.0[0x16..=0x1a]
            .iter()
            .find(|&&t| t == 0x2d || t == 0x31)
            .is_some_and(|_| self.0[0x1d] == 3)
    }
    pub fn flag_get(&self) -> bool {
        self.is_world_over() || self.is_stage_over()
    }
    /// The single-stage episode's end.
    pub fn done(&self) -> bool {
        self.is_dying() || self.is_dead() || self.flag_get()
    }
    /// Whether Mario stands on something (the game's float state 0).
    pub fn on_ground(&self) -> bool {
        self.0[0x1d] == 0
    }
    /// Mario's top edge in the game's vertical coordinate (down the screen).
    pub fn player_top(&self) -> i32 {
        i32::from(self.0[0xce])
    }
    /// Whether the metatile at level pixel `x` and game row coordinate `y`
    /// is solid, from the game's two-screen block buffer ($0500): anything
    /// but air and coins. Outside the buffer's rows: air above, solid below
    /// the bottom (so a pit reads as no floor only where the buffer says so).
    pub fn solid_at(&self, x: i32, y: i32) -> bool {
        // Row 0 spans y 16..32 (Mario standing on the ground has y 176,
        // the ground's first row is 11).
        let row = (y - 16).div_euclid(16);
        if !(0..13).contains(&row) || x < 0 {
            return false;
        }
        let page = (x / 256) % 2;
        let col = (x % 256) / 16;
        let v = self.0[0x500 + (page * 0xd0 + row * 16 + col) as usize];
        !matches!(v, 0x00 | 0xc2 | 0xc3)
    }
    /// Mario's centre on the screen, picture pixels (column, row). His
    /// 32-pixel box has its feet at row coordinate + 32 (measured on the
    /// emulator's picture: small Mario standing has y 176 and is drawn on
    /// rows 192-207); small Mario is its lower half.
    pub fn screen_centre(&self) -> (i32, i32) {
        let height = if self.0[0x754] == 0 { 32 } else { 16 };
        (
            i32::from(self.0[0x3ad]) + 8,
            self.player_top() + 32 - height / 2,
        )
    }
    /// The camera's left edge, level pixels: where Mario is in the level
    /// less where he is on the screen (the game never scrolls vertically in
    /// a stage, so the screen's top is the level's).
    pub fn camera(&self) -> i32 {
        self.x_pos() - i32::from(self.0[0x3ad])
    }
    /// Mario's centre in the 84x84 observation (column, row).
    pub fn obs_position(&self) -> (i32, i32) {
        let (x, y) = self.screen_centre();
        (
            x * OBS as i32 / SCREEN_W as i32,
            (y * OBS as i32).div_euclid(SCREEN_H as i32),
        )
    }
    /// Active enemies' `(level x, y)`, the game's five slots.
    pub fn enemies(&self) -> impl Iterator<Item = (i32, i32)> + '_ {
        (0..5).filter(|&i| self.0[0x0f + i] != 0).map(|i| {
            (
                i32::from(self.0[0x6e + i]) * 256 + i32::from(self.0[0x87 + i]),
                i32::from(self.0[0xcf + i]),
            )
        })
    }
}

/// What the stage set-up and gym-super-mario-bros' `step` need of a console:
/// nes-py frames and the game's RAM. The fast core ([`Console`]) and the
/// cycle-accurate reference (tetanes-core, in the server's `nes.rs`) both run them, so the
/// parity tests compare the cores and nothing else.
pub trait Frames {
    /// One nes-py frame with `buttons` held, drawn as `draw` says (the game
    /// runs the same either way).
    fn run_frame(&mut self, buttons: u8, draw: Draw) -> Result<(), NesError>;
    fn wram(&self) -> &[u8];
    fn poke(&mut self, at: usize, value: u8);
}

/// How much of a frame to draw. A picture read after frame `f` holds the
/// pixels of the last PPU frame's worth of dots, which reach back a few
/// dots into frame `f - 1` (a frame after one that ran over its boundary is
/// that much shorter), so the frame before a looked-at one draws its tail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draw {
    Off,
    Tail,
    On,
}

fn write_stage(c: &mut impl Frames, stage: Stage) {
    c.poke(0x75f, stage.world - 1);
    c.poke(0x75c, stage.stage - 1);
    c.poke(0x760, stage.area() - 1);
}

/// Skips the start screen and selects `stage`, as gym-super-mario-bros' reset.
pub fn start_stage(c: &mut impl Frames, stage: Stage) -> Result<(), NesError> {
    c.run_frame(START, Draw::On)?;
    c.run_frame(0, Draw::On)?;
    // Bounded: the game's clock starts within a few hundred frames.
    let mut budget = 10_000;
    while MarioRam(c.wram()).time() == 0 {
        c.run_frame(START, Draw::On)?;
        write_stage(c, stage);
        c.run_frame(0, Draw::On)?;
        c.poke(0x7a0, 0);
        budget -= 1;
        if budget == 0 {
            return Err(NesError::Emulator("the game never started".into()));
        }
    }
    let mut last = MarioRam(c.wram()).time();
    while MarioRam(c.wram()).time() >= last {
        last = MarioRam(c.wram()).time();
        c.run_frame(START, Draw::On)?;
        c.run_frame(0, Draw::On)?;
        budget -= 1;
        if budget == 0 {
            return Err(NesError::Emulator("the game clock never ran".into()));
        }
    }
    Ok(())
}

/// gym-super-mario-bros' single-stage `step` on one frame: returns whether
/// the episode ended; if not, runs out the area-change timer and the frames
/// in which Mario is busy, as it does (drawn when the step's frame is).
pub fn gym_step(c: &mut impl Frames, buttons: u8, draw: Draw) -> Result<bool, NesError> {
    c.run_frame(buttons, draw)?;
    if MarioRam(c.wram()).done() {
        return Ok(true);
    }
    let timer = c.wram()[0x6de];
    if timer > 1 && timer < 255 {
        c.poke(0x6de, 1);
    }
    let mut budget = 100_000;
    while MarioRam(c.wram()).is_busy() || MarioRam(c.wram()).is_world_over() {
        c.poke(0x7a0, 0);
        c.run_frame(0, draw)?;
        budget -= 1;
        if budget == 0 {
            return Err(NesError::Emulator("Mario stayed busy".into()));
        }
    }
    Ok(false)
}

/// The game on our own console (`machine.rs`): nes-py's frames, exact CPU
/// timing, pictures only when asked for.
#[derive(Debug, Clone)]
pub struct Console {
    machine: Machine,
    /// The CPU cycle at which the current nes-py frame ends: frames are
    /// counted from power-on, so an instruction that runs over the boundary
    /// is paid back by the next frame and the boundary never drifts.
    frame_end: u64,
    stage: Stage,
}

/// A console's saved state: a few KiB, shared until restored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConsoleState {
    state: Arc<machine::State>,
    frame_end: u64,
}

/// Each palette entry's gray level times 1024 (ITU-R 601 luma, as the Atari
/// wrappers' gray), so a gray frame reads one number per pixel.
fn luma_table() -> &'static [u32; 512] {
    static TABLE: std::sync::OnceLock<[u32; 512]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let palette = tetanes_core::ppu::Ppu::NTSC_PALETTE;
        std::array::from_fn(|i| {
            let q = &palette[i * 3..i * 3 + 3];
            306 * u32::from(q[0]) + 601 * u32::from(q[1]) + 117 * u32::from(q[2])
        })
    })
}

impl Console {
    /// Powers on with `rom`, skips the start screen and selects `stage`:
    /// the state every episode starts from.
    pub fn boot(rom: &Rom, stage: Stage) -> Result<Self, NesError> {
        let cart = Arc::new(machine::Cart::from_ines(&rom.0)?);
        let machine = Machine::power_on(cart);
        let frame_end = machine.state.cpu.cycles;
        let mut c = Console {
            machine,
            frame_end,
            stage,
        };
        start_stage(&mut c, stage)?;
        Ok(c)
    }

    pub fn stage(&self) -> Stage {
        self.stage
    }

    pub fn ram(&self) -> MarioRam<'_> {
        MarioRam(&self.machine.state.ram)
    }

    /// One nes-py frame with `buttons` held, drawn.
    pub fn frame(&mut self, buttons: u8) -> Result<(), NesError> {
        self.run_frame(buttons, Draw::On)
    }

    /// gym-super-mario-bros' `step` on one frame (see [`gym_step`]).
    pub fn gym_step(&mut self, buttons: u8) -> Result<bool, NesError> {
        gym_step(self, buttons, Draw::On)
    }

    pub fn save(&self) -> Result<ConsoleState, NesError> {
        Ok(ConsoleState {
            state: Arc::new(self.machine.state.clone()),
            frame_end: self.frame_end,
        })
    }

    /// Restores a saved state. The screen comes back blank, as tetanes-core's
    /// does (the data were made with it): a picture read one frame later shows
    /// palette colour 0 in the few dots the frame before would have drawn.
    pub fn restore(&mut self, state: &ConsoleState) -> Result<(), NesError> {
        self.machine.state.clone_from(&state.state);
        self.machine.screen.fill(0);
        self.frame_end = state.frame_end;
        Ok(())
    }

    /// The picture as drawn so far, RGB (tetanes-core's palette).
    pub fn picture(&self) -> RgbImage {
        picture_of(&self.machine.screen[..])
    }

    /// The picture in gray, area-averaged to 84x84.
    fn gray_frame(&self, out: &mut [u8]) {
        gray_frame(&self.machine.screen[..], out);
    }

    /// The picture as drawn so far: palette indices (tetanes-core's frame buffer's layout).
    pub fn screen(&self) -> &[u16] {
        &self.machine.screen[..]
    }
}

/// A screen of palette indices (`SCREEN_W x SCREEN_H`) in RGB, tetanes-core's palette.
pub fn picture_of(screen: &[u16]) -> RgbImage {
    let palette = tetanes_core::ppu::Ppu::NTSC_PALETTE;
    let mut img = RgbImage::new(SCREEN_W as u32, SCREEN_H as u32);
    for (p, &c) in img.pixels_mut().zip(screen) {
        let i = usize::from(c) * 3;
        p.0 = [palette[i], palette[i + 1], palette[i + 2]];
    }
    img
}

/// A screen of palette indices in gray, area-averaged to `OBS` x `OBS`.
pub fn gray_frame(screen: &[u16], out: &mut [u8]) {
    let luma = luma_table();
    let span = |i: usize, n: usize| (i * n / OBS, ((i + 1) * n / OBS).max(i * n / OBS + 1));
    for oy in 0..OBS {
        let (y0, y1) = span(oy, SCREEN_H);
        for ox in 0..OBS {
            let (x0, x1) = span(ox, SCREEN_W);
            let mut sum = 0u32;
            for y in y0..y1 {
                for &c in &screen[y * SCREEN_W + x0..y * SCREEN_W + x1] {
                    sum += luma[usize::from(c) & 511];
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as u32 * 1024;
            out[oy * OBS + ox] = ((sum + n / 2) / n) as u8;
        }
    }
}

impl Frames for Console {
    fn run_frame(&mut self, buttons: u8, draw: Draw) -> Result<(), NesError> {
        self.machine.state.buttons = buttons;
        self.frame_end += CYCLES_PER_FRAME as u64;
        if draw == Draw::Tail {
            self.machine.drawing = false;
            self.machine.run_to(self.frame_end - TAIL_CYCLES)?;
        }
        self.machine.drawing = draw != Draw::Off;
        Ok(self.machine.run_to(self.frame_end)?)
    }

    fn wram(&self) -> &[u8] {
        &self.machine.state.ram
    }

    fn poke(&mut self, at: usize, value: u8) {
        self.machine.state.ram[at] = value;
    }
}

/// One frame's RAM facts the parity check compares: `[x_pos, y_pos, done, flag]`.
pub type FrameRow = [i64; 4];

/// Runs controller bytes frame by frame from the start of `stage`, as
/// gym-super-mario-bros' raw single-stage env steps them (restarting after
/// each episode end), drawn as `draw` says; returns each frame's row and the
/// frames per second.
pub fn run_frames(
    rom: &Rom,
    stage: Stage,
    frames: &[u8],
    draw: Draw,
) -> Result<(Vec<FrameRow>, f64), NesError> {
    let mut console = Console::boot(rom, stage)?;
    let start = console.save()?;
    let mut rows = Vec::with_capacity(frames.len());
    let t = std::time::Instant::now();
    for &b in frames {
        let done = gym_step(&mut console, b, draw)?;
        let ram = console.ram();
        rows.push([
            i64::from(ram.x_pos()),
            i64::from(ram.y_pos()),
            i64::from(done),
            i64::from(ram.flag_get()),
        ]);
        if done {
            console.restore(&start)?;
        }
    }
    Ok((
        rows,
        frames.len() as f64 / t.elapsed().as_secs_f64().max(1e-9),
    ))
}

/// Right held, with A pressed for 20 frames out of every 80: on 1-1 a run
/// that climbs the first pipes and dies, again and again (the parity test's
/// and the benchmark's fixed input).
pub fn jumping_run(n: usize) -> Vec<u8> {
    (0..n)
        .map(|i| {
            if (i / 40) % 2 == 1 && i % 40 < 20 {
                RIGHT | A
            } else {
                RIGHT
            }
        })
        .collect()
}

/// Knobs of the agent-step wrappers (the Mario-like world's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NesConfig {
    pub frames_per_step: u32,
    pub sticky: f64,
    pub max_steps: u32,
}

impl Default for NesConfig {
    fn default() -> Self {
        let p = crate::platformer::PlatformerConfig::default();
        Self {
            frames_per_step: p.frames_per_step,
            sticky: p.sticky,
            max_steps: p.max_steps,
        }
    }
}

impl NesConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        crate::platformer::validate_wrappers(self.frames_per_step, self.sticky, self.max_steps)
    }
}

/// An episode's state: the console, the step count, the sticky-action
/// stream and the four gray frames of the observation stack.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NesState {
    pub console: ConsoleState,
    pub step: u32,
    pub seed: u64,
    pub last_action: u8,
    /// Whether the last step ended the episode (dying, dead or the flag).
    pub ended: bool,
    pub flag: bool,
    /// `[4][84][84]` gray levels, oldest first.
    pub frames: Vec<u8>,
    pub x_pos: i32,
    pub y_pos: i32,
    /// The game's 2 KiB of RAM after the step (what exploration policies read).
    pub ram: Vec<u8>,
}

impl NesState {
    pub fn ram(&self) -> MarioRam<'_> {
        MarioRam(&self.ram)
    }
}

/// What the trajectory store keeps of one NES step: the newest frame of the
/// observation stack and what the trainers read. The emulator state and the
/// three older frames are left out (7 KB a step instead of 52 KB), so a
/// million steps of exploration fit in memory; [`stacked_observation`]
/// rebuilds the observation from a trajectory's frames.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NesStep {
    /// `[84][84]` gray levels.
    pub frame: Vec<u8>,
    pub x_pos: i32,
    pub y_pos: i32,
    pub obs_position: (i32, i32),
    pub last_action: u8,
    pub step: u32,
    pub flag: bool,
}

impl NesStep {
    pub fn of(state: &NesState) -> Self {
        NesStep {
            frame: state.frames[(STACK - 1) * OBS * OBS..].to_vec(),
            x_pos: state.x_pos,
            y_pos: state.y_pos,
            obs_position: state.ram().obs_position(),
            last_action: state.last_action,
            step: state.step,
            flag: state.flag,
        }
    }
}

/// The observation at step `j` of a trajectory of [`NesStep`]s: its frame and
/// the three before, the first repeated before the start (as an episode's
/// stack begins), so it equals [`NesMario`]'s observation of that step.
pub fn stacked_observation(steps: &[NesStep], j: usize) -> Vec<f32> {
    let mut data = Vec::with_capacity(STACK * OBS * OBS);
    for k in 0..STACK {
        let i = (j + k).saturating_sub(STACK - 1);
        data.extend(steps[i].frame.iter().map(|&g| f32::from(g) / 255.0));
    }
    data
}

/// Motion between two positions in observation pixels (`y_pos` counts up).
fn shift(x0: i32, y0: i32, x1: i32, y1: i32) -> [f32; 2] {
    [
        (x1 - x0) as f32 * OBS as f32 / SCREEN_W as f32,
        (y0 - y1) as f32 * OBS as f32 / SCREEN_H as f32,
    ]
}

/// [`crate::MarioWorld::frame_shift`] between two stored steps.
pub fn step_shift(a: &NesStep, b: &NesStep) -> [f32; 2] {
    shift(a.x_pos, a.y_pos, b.x_pos, b.y_pos)
}

/// Super Mario Bros on the emulator, one stage, the agent-step wrappers.
#[derive(Debug, Clone)]
pub struct NesMario {
    config: NesConfig,
    spec: EnvSpec,
    console: Console,
    start: ConsoleState,
    /// The start state's picture (a saved state holds no frame buffer).
    start_frame: Vec<u8>,
    x_start: i32,
    y_start: i32,
    start_ram: Vec<u8>,
    state: Option<NesState>,
    /// Whether steps draw their observation frames (see
    /// [`MarioWorld::without_pictures`]).
    pictures: bool,
}

impl NesMario {
    pub fn new(rom: &Rom, stage: Stage, config: NesConfig) -> Result<Self, NesError> {
        config.validate().map_err(|e| NesError::Emulator(e.0))?;
        let console = Console::boot(rom, stage)?;
        let start = console.save()?;
        let (x_start, y_start) = (console.ram().x_pos(), console.ram().y_pos());
        let start_ram = console.ram().0.to_vec();
        let mut probe = console.clone();
        probe.frame(0)?;
        let mut start_frame = vec![0; OBS * OBS];
        probe.gray_frame(&mut start_frame);
        Ok(NesMario {
            config,
            spec: EnvSpec {
                name: "nes".into(),
                action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
                observation_shape: vec![STACK, OBS, OBS],
            },
            console,
            start,
            start_frame,
            x_start,
            y_start,
            start_ram,
            state: None,
            pictures: true,
        })
    }

    pub fn config(&self) -> &NesConfig {
        &self.config
    }

    /// The same stage under other agent-step wrappers, without booting again.
    pub fn with_config(&self, config: NesConfig) -> Result<Self, NesError> {
        config.validate().map_err(|e| NesError::Emulator(e.0))?;
        Ok(NesMario {
            config,
            state: None,
            ..self.clone()
        })
    }

    pub fn stage(&self) -> Stage {
        self.console.stage()
    }

    /// The state an episode with `seed` starts in.
    pub fn start_state(&self, seed: u64) -> NesState {
        NesState {
            console: self.start.clone(),
            step: 0,
            seed,
            last_action: 0,
            ended: false,
            flag: false,
            frames: self.start_frame.repeat(STACK),
            x_pos: self.x_start,
            y_pos: self.y_start,
            ram: self.start_ram.clone(),
        }
    }

    /// The frames of one agent step with `buttons` from `state` (which the
    /// console holds): the pixel-wise max of its last two frames in gray.
    /// Only those are drawn (and the tail of the one before them).
    fn step_frames(&mut self, state: &mut NesState, buttons: u8) -> Result<Vec<u8>, NesError> {
        let mut last = vec![0u8; OBS * OBS];
        let mut before = vec![0u8; OBS * OBS];
        let frames = self.config.frames_per_step;
        let draw = |f: u32| match frames - f {
            1 | 2 => Draw::On,
            3 => Draw::Tail,
            _ => Draw::Off,
        };
        for f in 0..frames {
            let mut ended = gym_step(&mut self.console, buttons, draw(f))?;
            if ended && draw(f) != Draw::On {
                // The episode ended in a frame nobody was to look at: the
                // step again from its start (the console held `state`), drawn.
                self.console.restore(&state.console)?;
                for _ in 0..f {
                    gym_step(&mut self.console, buttons, Draw::On)?;
                }
                ended = gym_step(&mut self.console, buttons, Draw::On)?;
            }
            if f + 2 == frames {
                self.console.gray_frame(&mut before);
            }
            if ended || f + 1 == frames {
                self.console.gray_frame(&mut last);
                if f + 2 < frames || frames < 2 {
                    before.copy_from_slice(&last);
                }
                state.ended = ended;
                break;
            }
        }
        for (l, b) in last.iter_mut().zip(&before) {
            *l = (*l).max(*b);
        }
        Ok(last)
    }

    /// The console's own picture at the end of the step from `before` to
    /// `after`: that step's frames re-run on a copy, drawn (a saved state
    /// holds no frame buffer, and one blank frame after `after` shows the
    /// camera a frame later). `None` unless the re-run lands on `after`'s RAM.
    pub fn render_step(&self, before: &NesState, after: &NesState) -> Option<RgbImage> {
        if after.step != before.step + 1 {
            return None;
        }
        let mut c = self.console.clone();
        c.restore(&before.console).ok()?;
        let buttons = action_buttons(usize::from(after.last_action));
        for _ in 0..self.config.frames_per_step {
            if gym_step(&mut c, buttons, Draw::On).ok()? {
                break;
            }
        }
        (c.ram().0 == after.ram.as_slice()).then(|| c.picture())
    }

    /// One agent step from `state` (which the console must hold).
    fn advance_state(&mut self, state: &mut NesState, action: usize) -> Result<Outcome, NesError> {
        let action = if crate::seed::sticky(state.seed, state.step, self.config.sticky) {
            usize::from(state.last_action)
        } else {
            action
        };
        let buttons = action_buttons(action);
        let x0 = state.x_pos;
        if self.pictures {
            let last = self.step_frames(state, buttons)?;
            state.frames.drain(..OBS * OBS);
            state.frames.extend_from_slice(&last);
        } else {
            for _ in 0..self.config.frames_per_step {
                state.ended = gym_step(&mut self.console, buttons, Draw::Off)?;
                if state.ended {
                    break;
                }
            }
        }
        let ram = self.console.ram();
        state.x_pos = ram.x_pos();
        state.y_pos = ram.y_pos();
        state.flag = ram.flag_get();
        state.ram.clear();
        state.ram.extend_from_slice(ram.0);
        state.step += 1;
        state.last_action = action as u8;
        state.console = self.console.save()?;
        let (terminated, truncated) = self.status(state);
        Ok(Outcome {
            reward: (state.x_pos - x0) as f32,
            terminated,
            truncated,
        })
    }
}

/// The screen rows of the status bar (score, coins, world, time), above
/// anything in a stage.
const HUD_ROWS: u32 = 32;

/// A picture of the part of a stage an episode saw, the real game's stand-in
/// for a whole-level picture: the console's screens stitched as its camera
/// scrolled. Each level column comes from the first screen that showed it
/// with Mario elsewhere (else from the first that showed it at all), so the
/// picture is the stage as it came into view and Mario is drawn by whoever
/// shows the episode. `states` are `env`'s; the status bar is left out.
pub fn panorama(env: &NesMario, states: &[NesState]) -> Result<RgbImage, NesError> {
    // A screen is drawn one blank frame after its state, when the camera
    // may have moved on a few pixels: room for that, cropped at the end.
    const SLACK: i32 = 64;
    let widest = states.iter().map(|s| s.ram().camera()).max().unwrap_or(0);
    let width = widest.max(0) + SCREEN_W as i32 + SLACK;
    let mut out = RgbImage::new(width as u32, SCREEN_H as u32);
    // Per level column: 0 unseen, 1 taken with Mario in it, 2 without.
    let mut taken = vec![0u8; width as usize];
    let mut right = SCREEN_W as i32;
    let mut console = env.console.clone();
    for s in states {
        // The frame buffer is not in a saved state: one blank frame draws it.
        console.restore(&s.console)?;
        console.frame(0)?;
        let ram = console.ram();
        let camera = ram.camera().clamp(0, width - SCREEN_W as i32);
        let mario = ram.camera() + ram.screen_centre().0;
        let screen = console.picture();
        right = right.max(camera + SCREEN_W as i32);
        for sx in 0..SCREEN_W as i32 {
            let x = camera + sx;
            let quality = if (x - mario).abs() <= 10 { 1 } else { 2 };
            if taken[x as usize] >= quality {
                continue;
            }
            taken[x as usize] = quality;
            for y in 0..SCREEN_H as u32 {
                // The status bar is the screen's, not the stage's: its
                // rows are the backdrop (the top-left pixel).
                let from = if y < HUD_ROWS { (0, 0) } else { (sx as u32, y) };
                out.put_pixel(x as u32, y, *screen.get_pixel(from.0, from.1));
            }
        }
    }
    Ok(image::imageops::crop_imm(&out, 0, 0, right as u32, SCREEN_H as u32).to_image())
}

impl crate::MarioWorld for NesMario {
    fn obs_position(&self, state: &NesState) -> (i32, i32) {
        state.ram().obs_position()
    }

    fn frame_shift(a: &NesState, b: &NesState) -> [f32; 2] {
        shift(a.x_pos, a.y_pos, b.x_pos, b.y_pos)
    }

    fn x_pos(state: &NesState) -> i32 {
        state.x_pos
    }

    fn last_action(state: &NesState) -> usize {
        usize::from(state.last_action)
    }

    fn step_count(state: &NesState) -> u32 {
        state.step
    }

    fn reached_flag(state: &NesState) -> bool {
        state.flag
    }

    fn without_sticky(&self) -> Self {
        let mut copy = self.clone();
        copy.config.sticky = 0.0;
        copy
    }

    fn without_pictures(&self) -> Self {
        let mut copy = self.clone();
        copy.pictures = false;
        copy
    }

    /// An agent step is ~1 ms of emulation.
    const PLAN_THREADS: usize = 2;

    fn picture_position(state: &NesState) -> ([f32; 2], i32) {
        let ram = state.ram();
        let (x, y) = ram.screen_centre();
        ([(ram.camera() + x) as f32, y as f32], ram.camera())
    }

    fn level_name(&self) -> String {
        self.stage().name()
    }

    fn picture_point(&self, state: &NesState, x: f32, y: f32) -> [f32; 2] {
        [
            state.ram().camera() as f32 + (x + 0.5) * SCREEN_W as f32 / OBS as f32,
            (y + 0.5) * SCREEN_H as f32 / OBS as f32,
        ]
    }
}

impl Env for NesMario {
    type State = NesState;

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> (Observation, Info) {
        let state = self.start_state(seed);
        let out = (self.observe(&state), self.info(&state));
        self.state = Some(state);
        out
    }

    fn advance(&mut self, action: usize) -> Result<Outcome, EnvError> {
        crate::ready_to_advance(self, action)?;
        let mut state = self.state.take().ok_or(EnvError::NotReset)?;
        let restored = self.console.restore(&state.console);
        let out = restored.and_then(|()| self.advance_state(&mut state, action));
        match out {
            Ok(o) => {
                self.state = Some(state);
                Ok(o)
            }
            Err(e) => {
                self.state = Some(state);
                Err(EnvError::ForeignState(e.to_string()))
            }
        }
    }

    fn state(&self) -> Option<&NesState> {
        self.state.as_ref()
    }

    fn set_state(&mut self, state: &NesState) -> Result<(), EnvError> {
        if state.frames.len() != STACK * OBS * OBS || state.ram.len() != 2048 {
            return Err(EnvError::ForeignState(
                "its frame stack is not 4 x 84 x 84 or its RAM not 2 KiB".into(),
            ));
        }
        self.console
            .restore(&state.console)
            .map_err(|e| EnvError::ForeignState(e.to_string()))?;
        self.state = Some(state.clone());
        Ok(())
    }

    fn observe(&self, state: &NesState) -> Observation {
        Observation {
            shape: vec![STACK, OBS, OBS],
            data: state.frames.iter().map(|&g| f32::from(g) / 255.0).collect(),
        }
    }

    fn info(&self, state: &NesState) -> Info {
        let mut info = Info::new();
        info.insert("x_pos".into(), state.x_pos.into());
        info.insert("y_pos".into(), state.y_pos.into());
        info.insert("flag_get".into(), state.flag.into());
        info.insert("step".into(), state.step.into());
        info.insert("distance".into(), (state.x_pos - self.x_start).into());
        // gym-super-mario-bros' other keys, from the same RAM.
        let ram = state.ram();
        info.insert("life".into(), ram.life().into());
        info.insert("status".into(), ram.status().into());
        info.insert("time".into(), ram.time().into());
        info.insert("world".into(), ram.world().into());
        info.insert("stage".into(), ram.stage().into());
        info.insert("coins".into(), ram.coins().into());
        info.insert("score".into(), ram.score().into());
        info.insert("level".into(), self.stage().name().into());
        info
    }

    fn agent_position(&self, state: &NesState) -> AgentPosition {
        AgentPosition {
            x: state.x_pos + 8,
            y: state.y_pos,
            z: 0,
        }
    }

    fn status(&self, state: &NesState) -> (bool, bool) {
        (
            state.ended,
            !state.ended && state.step >= self.config.max_steps,
        )
    }

    fn render_state(&self, state: &NesState) -> RgbImage {
        // The console's own picture of `state`: drawn by one more blank
        // frame on a copy (the frame buffer is not part of a saved state).
        let mut c = self.console.clone();
        if c.restore(&state.console).and_then(|()| c.frame(0)).is_err() {
            return RgbImage::new(SCREEN_W as u32, SCREEN_H as u32);
        }
        c.picture()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_parse_and_name_their_areas() {
        let s = Stage::parse("smb-1-2").expect("a stage");
        assert_eq!((s.world, s.stage, s.area()), (1, 2, 3));
        assert_eq!(Stage::parse("smb-5-1").map(Stage::area), Ok(1));
        assert_eq!(
            Stage::parse("smb-8-4").map(Stage::name),
            Ok("smb-8-4".into())
        );
        for bad in [
            "smb-0-1",
            "smb-9-1",
            "smb-1-5",
            "smb-1",
            "mario-1-1",
            "smb-a-b",
        ] {
            assert!(
                matches!(Stage::parse(bad), Err(NesError::Stage(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn a_rom_must_look_like_super_mario_bros() {
        let mut smb = b"NES\x1a\x02\x01\x01\x00".to_vec();
        smb.resize(16 + 2 * 16384 + 8192, 0);
        assert!(Rom::from_bytes("ok", smb.clone()).is_ok());
        let mut mmc1 = smb.clone();
        mmc1[6] = 0x10;
        let e = Rom::from_bytes("zelda", mmc1).expect_err("mapper 1");
        assert!(e.to_string().contains("mapper 1"), "{e}");
        assert!(Rom::from_bytes("short", smb[..100].to_vec()).is_err());
        assert!(Rom::from_bytes("text", b"hello".to_vec()).is_err());
        assert!(matches!(
            Rom::read(Path::new("/nonexistent/smb.nes")),
            Err(NesError::Unreadable { .. })
        ));
    }

    #[test]
    fn the_ram_reads_are_gym_super_mario_bros() {
        let mut ram = vec![0u8; 2048];
        ram[0x6d] = 2;
        ram[0x86] = 17;
        ram[0xb5] = 1;
        ram[0x3b8] = 176;
        ram[0x7f8..0x7fb].copy_from_slice(&[3, 9, 8]);
        let r = MarioRam(&ram);
        assert_eq!((r.x_pos(), r.y_pos(), r.time()), (529, 79, 398));
        assert!(!r.done());
        ram[0xb5] = 0;
        assert_eq!(MarioRam(&ram).y_pos(), 334, "above the screen");
        ram[0xb5] = 2;
        assert!(MarioRam(&ram).done(), "below the screen: falling in a pit");
        ram[0xb5] = 1;
        ram[0x18] = 0x31;
        ram[0x1d] = 3;
        assert!(MarioRam(&ram).flag_get() && MarioRam(&ram).done());
    }

    #[test]
    fn actions_are_right_only_in_the_papers_order() {
        let bytes: Vec<u8> = (0..5).map(action_buttons).collect();
        assert_eq!(bytes, [0, 0x80, 0x81, 0x82, 0x83]);
    }
}
