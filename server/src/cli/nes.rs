//! The NES backend's commands: `sap collect` and `sap play --env nes`
//! (`train` and `eval` are the platformer's, generic over the backend), and
//! the references the parity tests and `sap bench` hold our console to:
//! gym-super-mario-bros 7.4.0 run by a Python that has it (`nes_trace.py`,
//! embedded), and the cycle-accurate tetanes-core in-process ([`Tetanes`]).

use crate::args::{Common, bar};
use crate::run::create_out;
use anyhow::{Context, Result, bail};
use sap_envs::nes::{
    CYCLES_PER_FRAME, Console, Draw, FrameRow, Frames, NesError, Rom, Stage, action_buttons,
    start_stage,
};
use sap_models::platformer as plat;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use tetanes_core::control_deck::{Config, ControlDeck, HeadlessMode};
use tetanes_core::input::{JoypadBtnState, Player};
use tetanes_core::prelude::{NesRegion, RamState};
use tetanes_core::video::VideoFilter;

const SCRIPT: &str = include_str!("nes_trace.py");

/// Runs controller bytes through gym-super-mario-bros' raw stage env with
/// `python`: each frame's `[x_pos, y_pos, done, flag]` and its frames per second.
pub fn gym_trace(python: &str, stage: Stage, frames: &[u8]) -> Result<(Vec<FrameRow>, f64)> {
    let mut child = Command::new(python)
        .args(["-W", "ignore", "-c", SCRIPT])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {python}"))?;
    let req = serde_json::json!({"world": stage.world, "stage": stage.stage, "frames": frames});
    child
        .stdin
        .take()
        .context("the reference's stdin")?
        .write_all(req.to_string().as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!(
            "gym-super-mario-bros failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let rows = v["rows"]
        .as_array()
        .context("no rows")?
        .iter()
        .map(|r| {
            let n = |i: usize| r[i].as_i64().context("not a number");
            Ok([n(0)?, n(1)?, n(2)?, n(3)?])
        })
        .collect::<Result<_>>()?;
    Ok((rows, v["frames_per_s"].as_f64().context("no rate")?))
}

/// `sap collect --env nes --level smb-W-S`: the exploration data on a stage of
/// the real game (default smb-1-1), all cores stepping emulators.
pub fn collect(common: &Common) -> Result<()> {
    let exp = super::platformer::experiment(&common.config)?;
    let stage = match common.level.as_slice() {
        [] => Stage::parse("smb-1-1")?,
        [one] => Stage::parse(&one.to_string_lossy())?,
        more => bail!("give one --level to collect on (got {})", more.len()),
    };
    let rom = crate::rom::RomSearch::run(common.rom.as_deref()).rom()?;
    let out = create_out(&common.out)?;
    let pb = bar(exp.explore.trajectories as u64, "collect");
    let data = plat::collect::collect_nes(&exp, &rom, stage, common.seed, &mut |i| {
        pb.set_position(i as u64)
    })
    .map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    super::platformer::write_collection(common, &exp, &out, &data, |s| s.flag)
}

/// `sap play --env nes`: a fixed action sequence frame by frame from the
/// start of a stage, one JSON line per frame (`frame`, `x_pos`, `y_pos`,
/// `status`, `time`), as `sap play` prints for the Mario-like world.
pub fn play(stage: &Path, rom: Option<&Path>, actions: &str) -> Result<()> {
    let plan = super::platformer::parse_actions(actions)?;
    let stage = Stage::parse(&stage.to_string_lossy())?;
    let rom = crate::rom::RomSearch::run(rom).rom()?;
    let mut console = Console::boot(&rom, stage)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut frame = 0u64;
    'run: for (a, n) in plan {
        for _ in 0..n {
            let done = console.gym_step(action_buttons(a))?;
            frame += 1;
            let ram = console.ram();
            let status = match (done, ram.flag_get()) {
                (false, _) => "alive",
                (true, true) => "flag",
                (true, false) => "dead",
            };
            let line = serde_json::json!({
                "frame": frame,
                "x_pos": ram.x_pos(),
                "y_pos": ram.y_pos(),
                "status": status,
                "time": ram.time(),
            });
            writeln!(out, "{line}")?;
            if done {
                break 'run;
            }
        }
    }
    out.flush()?;
    Ok(())
}

/// tetanes-core's console with nes-py's frames: NTSC (the shipped ROM's
/// header says PAL, which tetanes would pick), power-on RAM all zeros, no
/// audio, no save files.
#[derive(Debug, Clone)]
pub struct Tetanes {
    deck: ControlDeck,
    /// Cycles the current frame still owes (at most 0 between frames).
    owed: i64,
}

impl Tetanes {
    pub fn boot(rom: &Rom, stage: Stage) -> Result<Self, NesError> {
        let config = Config::default()
            .with_region(NesRegion::Ntsc)
            .with_ram_state(RamState::AllZeros)
            .with_sram_dir(None)
            .with_headless_mode(HeadlessMode::NO_AUDIO)
            .with_filter(VideoFilter::Pixellate);
        let mut deck = ControlDeck::with_config(config);
        deck.load_rom("super-mario-bros.nes", &mut rom.bytes())
            .map_err(|e| NesError::Emulator(e.to_string()))?;
        let mut c = Tetanes { deck, owed: 0 };
        start_stage(&mut c, stage)?;
        Ok(c)
    }

    /// The emulator's state (the frame buffer is not in it).
    pub fn save(&self) -> Result<(Vec<u8>, i64), NesError> {
        let n = self
            .deck
            .serialized_state_len()
            .map_err(|e| NesError::Emulator(e.to_string()))?;
        let mut bytes = vec![0; n];
        self.deck
            .serialize_state_into(&mut bytes)
            .map_err(|e| NesError::Emulator(e.to_string()))?;
        Ok((bytes, self.owed))
    }

    pub fn restore(&mut self, state: &(Vec<u8>, i64)) -> Result<(), NesError> {
        self.deck
            .deserialize_state(&state.0)
            .map_err(|e| NesError::Emulator(e.to_string()))?;
        self.owed = state.1;
        Ok(())
    }

    /// The PPU's frame buffer as drawn so far: palette indices with emphasis.
    pub fn screen(&self) -> &[u16] {
        self.deck.bus().ppu.frame_buffer()
    }
}

impl Frames for Tetanes {
    fn run_frame(&mut self, buttons: u8, _draw: Draw) -> Result<(), NesError> {
        self.deck.joypad_mut(Player::One).buttons =
            JoypadBtnState::from_bits_truncate(u16::from(buttons));
        self.owed += CYCLES_PER_FRAME;
        while self.owed > 0 {
            let before = self.deck.bus().cpu.cycle;
            self.deck
                .clock_instr()
                .map_err(|e| NesError::Emulator(e.to_string()))?;
            self.owed -= i64::from(self.deck.bus().cpu.cycle.wrapping_sub(before));
        }
        self.deck.bus_mut().clock_sync();
        Ok(())
    }

    fn wram(&self) -> &[u8] {
        self.deck.wram()
    }

    fn poke(&mut self, at: usize, value: u8) {
        self.deck.wram_mut()[at] = value;
    }
}
