//! The cycle-accurate reference: the game on tetanes-core, set up as nes-py.
//! Slow (a dot at a time), it is what the parity tests check the fast
//! console against, frame by frame, RAM and picture.

use tetanes_core::control_deck::{Config, ControlDeck, HeadlessMode};
use tetanes_core::input::{JoypadBtnState, Player};
use tetanes_core::prelude::{NesRegion, RamState};
use tetanes_core::video::VideoFilter;

use super::{CYCLES_PER_FRAME, Draw, Frames, NesError, Rom, Stage, start_stage};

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
        deck.load_rom("super-mario-bros.nes", &mut rom.0.as_slice())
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
