//! The console the real game runs on: an NROM cartridge, 2 KiB of RAM, the
//! event-driven PPU, one controller, and the 6502 in `cpu.rs`.
//!
//! Each bus access is one CPU cycle, so the CPU's clock (and the PPU's dots,
//! three a cycle) is exact for every instruction Super Mario Bros runs. The
//! APU is left out: the game only writes it, and nothing it does reaches RAM.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::ppu::{Canvas, Mirroring, Ppu, Screen};

// The phases below are tetanes-core's (its PPU runs on a master clock 1.5
// dots into each CPU cycle); the parity test against it pins every one.
/// The dot (counted as three per CPU cycle from power-on) at which the
/// PPU's first frame starts.
const PPU_START: u64 = 1;
/// How far past the CPU's count the PPU has drawn when a frame ends.
const END_DOTS: u64 = 1;
/// How far into its cycle the PPU has run when the CPU's access lands.
const ACCESS_DOTS: u64 = 2;
/// CPU cycles the power-on reset takes before the first instruction.
const RESET_CYCLES: u64 = 7;

/// What can stop the console: a cartridge shorter than its header, or an
/// opcode the CPU does not know (the game jumped somewhere it never goes).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Fault {
    #[error("the ROM is shorter than its header says")]
    ShortRom,
    #[error("unknown opcode {op:#04x} at {pc:#06x}")]
    Jammed { pc: u16, op: u8 },
}

/// The cartridge's memory: NROM, 32 KiB of program and 8 KiB of characters.
#[derive(Debug)]
pub struct Cart {
    prg: Vec<u8>,
    pub chr: Vec<u8>,
    pub mirroring: Mirroring,
}

impl Cart {
    /// From an iNES image the caller has checked is NROM-256 with 8 KiB CHR.
    pub fn from_ines(bytes: &[u8]) -> Result<Self, Fault> {
        let trainer = if bytes[6] & 0x04 != 0 { 512 } else { 0 };
        let prg_at = 16 + trainer;
        let chr_at = prg_at + 0x8000;
        let chr = bytes.get(chr_at..chr_at + 0x2000).ok_or(Fault::ShortRom)?;
        Ok(Cart {
            prg: bytes[prg_at..chr_at].to_vec(),
            chr: chr.to_vec(),
            mirroring: if bytes[6] & 1 != 0 {
                Mirroring::Vertical
            } else {
                Mirroring::Horizontal
            },
        })
    }
}

/// The 6502's registers and flags.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cpu {
    pub a: u8,
    pub x: u8,
    pub y: u8,
    pub s: u8,
    pub p: u8,
    pub pc: u16,
    /// CPU cycles since power-on.
    pub cycles: u64,
}

/// Everything a saved state holds: a few KiB, cloned per snapshot.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct State {
    pub cpu: Cpu,
    pub ram: Vec<u8>,
    pub ppu: Ppu,
    /// The buttons held (nes-py's bit order, which is the pad's shift order).
    pub buttons: u8,
    shift: u8,
    strobe: bool,
    /// An OAM DMA waiting for the CPU's next read.
    pub dma: Option<u8>,
    /// An opcode the CPU does not know, to report after the frame.
    pub jammed: Option<(u16, u8)>,
}

/// A running console: its state, the cartridge, and the screen it draws on.
#[derive(Debug, Clone)]
pub struct Machine {
    pub state: State,
    pub cart: Arc<Cart>,
    /// The picture as drawn so far (not part of a saved state).
    pub screen: Box<Screen>,
    /// Whether lines are drawn now; the CPU-visible timing runs either way.
    pub drawing: bool,
    /// Whether the last instruction jumped to itself (the game's main loop
    /// waiting for the next interrupt).
    pub idle: bool,
}

impl Machine {
    /// Powers on with all-zero RAM and runs the reset sequence.
    pub fn power_on(cart: Arc<Cart>) -> Self {
        let ppu = Ppu::new(PPU_START);
        let mut m = Machine {
            state: State {
                cpu: Cpu {
                    a: 0,
                    x: 0,
                    y: 0,
                    s: 0xfd,
                    p: 0x24,
                    pc: 0,
                    cycles: 0,
                },
                ram: vec![0; 2048],
                ppu,
                buttons: 0,
                shift: 0,
                strobe: false,
                dma: None,
                jammed: None,
            },
            cart,
            screen: Box::new([0; super::ppu::WIDTH * super::ppu::HEIGHT]),
            drawing: true,
            idle: false,
        };
        let lo = m.peek(0xfffc);
        let hi = m.peek(0xfffd);
        m.state.cpu.pc = u16::from_le_bytes([lo, hi]);
        m.state.cpu.cycles = RESET_CYCLES;
        m
    }

    /// The PPU's dot at the current CPU cycle.
    #[inline]
    pub fn dot(&self) -> u64 {
        3 * self.state.cpu.cycles
    }

    /// Runs the PPU's events up to now.
    #[inline]
    pub fn sync(&mut self) {
        self.sync_to(self.dot());
    }

    /// Runs the PPU's events up to dot `now`.
    fn sync_to(&mut self, now: u64) {
        if self.state.ppu.next_event() <= now || self.drawing {
            let draw: Canvas<'_> = if self.drawing {
                Some(&mut self.screen)
            } else {
                None
            };
            self.state
                .ppu
                .run_until(now, &self.cart.chr, self.cart.mirroring, draw);
        }
    }

    /// Runs events that are due (cheap when none are).
    #[inline]
    pub fn sync_due(&mut self) {
        if self.state.ppu.next_event() <= self.dot() {
            self.sync();
        }
    }

    /// A read without side effects or a cycle (vectors at power-on).
    fn peek(&self, addr: u16) -> u8 {
        match addr {
            0x0000..=0x1fff => self.state.ram[usize::from(addr & 0x07ff)],
            0x8000..=0xffff => self.cart.prg[usize::from(addr & 0x7fff)],
            _ => 0,
        }
    }

    /// One bus read: one CPU cycle.
    #[inline]
    pub fn read(&mut self, addr: u16) -> u8 {
        let value = match addr {
            0x0000..=0x1fff => self.state.ram[usize::from(addr & 0x07ff)],
            0x8000..=0xffff => self.cart.prg[usize::from(addr & 0x7fff)],
            0x2000..=0x3fff => {
                self.sync_to(self.dot() + ACCESS_DOTS);
                self.state
                    .ppu
                    .read_register(addr, &self.cart.chr, self.cart.mirroring)
            }
            0x4016 => {
                let bit = if self.state.strobe {
                    self.state.buttons & 1
                } else {
                    let bit = self.state.shift & 1;
                    self.state.shift = (self.state.shift >> 1) | 0x80;
                    bit
                };
                0x40 | bit
            }
            0x4017 => 0x40,
            _ => 0,
        };
        self.state.cpu.cycles += 1;
        value
    }

    /// One bus write: one CPU cycle (OAM DMA adds its own).
    #[inline]
    pub fn write(&mut self, addr: u16, value: u8) {
        match addr {
            0x0000..=0x1fff => self.state.ram[usize::from(addr & 0x07ff)] = value,
            0x2000..=0x3fff => {
                let now = self.dot() + ACCESS_DOTS;
                self.sync_to(now);
                self.state
                    .ppu
                    .write_register(addr, value, now, self.cart.mirroring);
            }
            // The copy starts at the next instruction's first read.
            0x4014 => self.state.dma = Some(value),
            0x4016 => {
                self.state.strobe = value & 1 != 0;
                if self.state.strobe {
                    self.state.shift = self.state.buttons;
                }
            }
            _ => {}
        }
        self.state.cpu.cycles += 1;
    }

    /// A cycle with no access of its own (the 6502's dummy reads and writes,
    /// none of which touch a register with side effects in this game).
    #[inline]
    pub fn tick(&mut self) {
        self.state.cpu.cycles += 1;
    }

    /// 256 reads and writes from page `page` into OAM, after a halt cycle and
    /// an alignment cycle on odd cycles.
    pub fn oam_dma(&mut self, page: u8) {
        self.tick();
        if self.state.cpu.cycles % 2 == 1 {
            self.tick();
        }
        let base = u16::from(page) << 8;
        for i in 0..256 {
            let value = self.read(base + i);
            self.state.ppu.dma_write(value);
            self.tick();
        }
    }

    /// Takes a raised interrupt if it was up by the instruction's
    /// second-to-last cycle, where the 6502 polls; a later one waits for the
    /// next instruction.
    #[inline]
    pub fn poll_nmi(&mut self) {
        if let Some(at) = self.state.ppu.nmi
            && at <= 3 * (self.state.cpu.cycles - 1)
        {
            self.state.ppu.nmi = None;
            self.interrupt();
        }
    }

    /// Jumps over iterations of a jump-to-itself loop (3 cycles each, no
    /// accesses but its own fetches) that end before the PPU's next event
    /// and before `end`, with no interrupt waiting: exactly what running
    /// them would do.
    fn skip_idle(&mut self, end: u64) {
        self.idle = false;
        let c = self.state.cpu.cycles;
        let due = self.state.ppu.next_event().div_ceil(3);
        let stop = due.min(end);
        if stop > c + 3 {
            self.state.cpu.cycles += 3 * ((stop - c - 1) / 3);
        }
    }

    /// Runs whole instructions until `cycles` CPU cycles have passed since
    /// `start` (the last one may run over), then brings the PPU up to date.
    pub fn run_to(&mut self, end: u64) -> Result<(), Fault> {
        while self.state.cpu.cycles < end {
            self.instruction();
            self.sync_due();
            self.poll_nmi();
            if self.idle && self.state.ppu.nmi.is_none() {
                self.skip_idle(end);
            }
            if let Some((pc, op)) = self.state.jammed {
                return Err(Fault::Jammed { pc, op });
            }
        }
        self.sync_to(self.dot() + END_DOTS);
        Ok(())
    }
}
