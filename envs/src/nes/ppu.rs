//! The picture unit, run by events rather than dot by dot.
//!
//! A dot-by-dot PPU spends most of a frame's time on pixels nobody looks at.
//! Super Mario Bros only needs the PPU's timing where the CPU can see it (the
//! vertical-blank flag and interrupt, the sprite-0 hit it polls for the status
//! bar's split, the odd-frame skip), so this one jumps from event to event
//! and draws a line's pixels only when the caller will look at that frame.
//! Each line is drawn from the scroll registers as they stand when its
//! fetches start, which is where a cycle-accurate PPU takes them for a game
//! that writes its scroll outside the visible dots.

use serde::{Deserialize, Serialize};

/// Dots in a scanline and scanlines in an NTSC frame.
pub const DOTS: u64 = 341;
const LINES: u64 = 262;
pub const WIDTH: usize = 256;
pub const HEIGHT: usize = 240;

/// One frame of palette indices (with the emphasis bits above them), the
/// layout of tetanes-core's frame buffer, whose palette turns it into colours.
pub type Screen = [u16; WIDTH * HEIGHT];

/// What the next event of the frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum Event {
    /// Dot 0 of a visible line: its pixels and its sprite-0 hit are decided.
    Line(u16),
    /// Dot 257 of a visible line: the vertical scroll has stepped, the horizontal
    /// one is reloaded for the next line.
    Step(u16),
    VblankStart,
    VblankEnd,
    /// Dot 304 of the pre-render line: the whole scroll is reloaded.
    Reload,
    /// Dot 339 of the pre-render line, where the odd frame's skip is decided.
    End,
}

/// Nametable mirroring from the cartridge header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mirroring {
    Vertical,
    Horizontal,
}

/// Everything a saved state holds of the PPU (the screen is not in it, as in
/// tetanes-core, so a restored console keeps the picture it last drew).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ppu {
    pub ctrl: u8,
    pub mask: u8,
    status: u8,
    oam_addr: u8,
    oam: Vec<u8>,
    v: u16,
    t: u16,
    fine_x: u8,
    w: bool,
    read_buffer: u8,
    /// The last byte written to any register (the low bits of a status read).
    open_bus: u8,
    nametables: Vec<u8>,
    palette: Vec<u8>,
    /// The absolute dot at which the current frame's line 0 starts.
    frame_start: u64,
    odd: bool,
    next: Event,
    next_at: u64,
    /// The absolute dot of this frame's sprite-0 hit, if one is coming.
    hit_at: u64,
    /// The dot at which the interrupt line was raised (at the start of
    /// vertical blank when enabled), until the CPU takes it.
    pub nmi: Option<u64>,
    /// The line whose pixels are drawn but not yet all put on the screen,
    /// and how many are.
    pending: Option<(u16, usize)>,
    /// The sprites line 0 draws: found on line 239, OAM as it was then.
    carried_index: Vec<u8>,
    carried: Vec<u8>,
    /// The pending line's background (33 tiles, before the fine scroll) and
    /// sprite pixels.
    bg_row: Vec<u8>,
    sp_row: Vec<u8>,
    line: Vec<u16>,
}

impl Ppu {
    pub fn new(frame_start: u64) -> Self {
        Ppu {
            ctrl: 0,
            mask: 0,
            status: 0,
            oam_addr: 0,
            oam: vec![0; 256],
            v: 0,
            t: 0,
            fine_x: 0,
            w: false,
            read_buffer: 0,
            open_bus: 0,
            nametables: vec![0; 2048],
            palette: vec![0; 32],
            frame_start,
            // tetanes-core counts frames from line 240, so power-on's first
            // pre-render line is already an odd frame's.
            odd: true,
            next: Event::Line(0),
            next_at: frame_start,
            hit_at: u64::MAX,
            nmi: None,
            pending: None,
            carried_index: Vec::new(),
            carried: vec![0; 256],
            bg_row: vec![0; WIDTH + 16],
            sp_row: vec![0; WIDTH],
            line: vec![0; WIDTH],
        }
    }

    fn at(&self, line: u64, dot: u64) -> u64 {
        self.frame_start + line * DOTS + dot
    }

    fn rendering(&self) -> bool {
        self.mask & 0x18 != 0
    }

    /// The earliest dot at which something happens that the CPU could see.
    #[inline]
    pub fn next_event(&self) -> u64 {
        self.next_at.min(self.hit_at)
    }

    /// Runs every event up to and including dot `now`; draws on `screen`
    /// when it is given.
    pub fn run_until(&mut self, now: u64, chr: &[u8], mirroring: Mirroring, screen: Canvas<'_>) {
        let mut screen = screen;
        while self.next_event() <= now {
            if self.hit_at < self.next_at {
                self.status |= 0x40;
                self.hit_at = u64::MAX;
                continue;
            }
            self.event(chr, mirroring, &mut screen);
        }
        if let (Some((line, _)), Some(s)) = (self.pending, screen) {
            let start = self.at(u64::from(line), 1);
            let upto = now
                .saturating_sub(start)
                .saturating_add(1)
                .min(WIDTH as u64) as usize;
            self.commit(s, upto);
        }
    }

    /// Puts the pending line's pixels `..upto` on the screen.
    fn commit(&mut self, screen: &mut Screen, upto: usize) {
        if let Some((line, done)) = self.pending
            && upto > done
        {
            let row = usize::from(line) * WIDTH;
            screen[row + done..row + upto].copy_from_slice(&self.line[done..upto]);
            self.pending = if upto == WIDTH {
                None
            } else {
                Some((line, upto))
            };
        }
    }

    fn event(&mut self, chr: &[u8], mirroring: Mirroring, screen: &mut Canvas<'_>) {
        match self.next {
            Event::Line(l) => {
                self.draw_line(l, chr, mirroring, screen.is_some());
                self.next = Event::Step(l);
                self.next_at = self.at(u64::from(l), 257);
            }
            Event::Step(l) => {
                if let Some(s) = screen.as_deref_mut() {
                    self.commit(s, WIDTH);
                }
                self.pending = None;
                if self.rendering() && l + 1 == HEIGHT as u16 {
                    self.carry_sprites();
                }
                if self.rendering() {
                    self.step_y();
                    self.v = (self.v & !0x041f) | (self.t & 0x041f);
                }
                if l + 1 < HEIGHT as u16 {
                    self.next = Event::Line(l + 1);
                    self.next_at = self.at(u64::from(l) + 1, 0);
                } else {
                    self.next = Event::VblankStart;
                    self.next_at = self.at(241, 1);
                }
            }
            Event::VblankStart => {
                self.status |= 0x80;
                if self.ctrl & 0x80 != 0 {
                    self.nmi = Some(self.next_at);
                }
                self.next = Event::VblankEnd;
                self.next_at = self.at(LINES - 1, 1);
            }
            Event::VblankEnd => {
                self.status &= !0xe0;
                self.hit_at = u64::MAX;
                self.next = Event::Reload;
                self.next_at = self.at(LINES - 1, 304);
            }
            Event::Reload => {
                if self.rendering() {
                    self.v = self.t;
                }
                self.next = Event::End;
                self.next_at = self.at(LINES - 1, 339);
            }
            Event::End => {
                // An odd rendered frame skips the pre-render line's last dot.
                let skip = self.odd && self.rendering();
                self.frame_start = self.next_at + if skip { 1 } else { 2 };
                self.odd = !self.odd;
                self.next = Event::Line(0);
                self.next_at = self.frame_start;
            }
        }
    }

    fn step_y(&mut self) {
        let v = self.v;
        self.v = if v & 0x7000 != 0x7000 {
            v + 0x1000
        } else {
            let v = v & !0x7000;
            let y = (v & 0x03e0) >> 5;
            match y {
                29 => (v & !0x03e0) ^ 0x0800,
                31 => v & !0x03e0,
                _ => v + 0x20,
            }
        };
    }

    fn vram_index(addr: u16, mirroring: Mirroring) -> usize {
        let a = usize::from(addr & 0x0fff);
        match mirroring {
            Mirroring::Vertical => a & 0x07ff,
            Mirroring::Horizontal => ((a >> 1) & 0x0400) | (a & 0x03ff),
        }
    }

    fn palette_index(addr: u16) -> usize {
        let a = usize::from(addr & 0x1f);
        if a & 0x13 == 0x10 { a & 0x0f } else { a }
    }

    /// The first eight sprites in OAM order on line `l`, with the row of
    /// each to draw. They are found on the line before; line 0 gets those
    /// found on line 239 (for line 240) drawn from their first row, as in
    /// tetanes-core, whose pictures the stored data hold.
    fn sprites_on(&self, l: u16, height: u16) -> [Option<(u8, u16)>; 8] {
        let mut out = [None; 8];
        if l == 0 {
            for (slot, i) in out.iter_mut().zip(self.carried_index.iter()) {
                *slot = Some((*i, 0));
            }
            return out;
        }
        let mut n = 0;
        for i in 0..64u8 {
            let y = u16::from(self.oam[usize::from(i) * 4]);
            let row = (l - 1).wrapping_sub(y);
            if row < height {
                out[n] = Some((i, row));
                n += 1;
                if n == 8 {
                    break;
                }
            }
        }
        out
    }

    /// Keeps the sprites found on line 239, with their OAM bytes as they are
    /// now, for line 0 (see [`Ppu::sprites_on`]).
    fn carry_sprites(&mut self) {
        let height = if self.ctrl & 0x20 != 0 { 16 } else { 8 };
        let found = self.sprites_on(HEIGHT as u16, height);
        self.carried_index = found.iter().flatten().map(|&(i, _)| i).collect();
        self.carried = self.oam.clone();
    }

    /// Decides line `l`: its sprite-0 hit always, its pixels when drawn.
    fn draw_line(&mut self, l: u16, chr: &[u8], mirroring: Mirroring, draw: bool) {
        let tall = self.ctrl & 0x20 != 0;
        let height: u16 = if tall { 16 } else { 8 };
        let show_bg = self.mask & 0x08 != 0;
        let show_sp = self.mask & 0x10 != 0;
        let sprites = self.sprites_on(l, height);
        let sprite0_here = sprites.iter().flatten().any(|&(i, _)| i == 0);
        let hit_possible = show_bg && show_sp && sprite0_here && self.status & 0x40 == 0;
        if !draw && !hit_possible {
            return;
        }
        // Background: two pixel bits and the palette's attribute per pixel.
        let mut bg = [0u8; WIDTH + 16];
        if show_bg {
            let mut v = self.v;
            let fine_y = (v >> 12) & 7;
            let table = if self.ctrl & 0x10 != 0 { 0x1000 } else { 0 };
            for tile in 0..33 {
                let nt = 0x2000 | (v & 0x0fff);
                let index = u16::from(self.nametables[Self::vram_index(nt, mirroring)]);
                let at_addr = 0x23c0 | (v & 0x0c00) | ((v >> 4) & 0x38) | ((v >> 2) & 0x07);
                let attr = self.nametables[Self::vram_index(at_addr, mirroring)];
                let shift = ((v >> 4) & 4) | (v & 2);
                let pal = ((attr >> shift) & 3) << 2;
                let p = usize::from(table + index * 16 + fine_y);
                let (lo, hi) = (chr[p], chr[p + 8]);
                for b in 0..8 {
                    let bit = 7 - b;
                    let px = ((lo >> bit) & 1) | (((hi >> bit) & 1) << 1);
                    bg[tile * 8 + b] = if px == 0 { 0 } else { pal | px };
                }
                v = if v & 0x1f == 31 {
                    (v & !0x1f) ^ 0x0400
                } else {
                    v + 1
                };
            }
        }
        let full = bg;
        let fx = usize::from(self.fine_x);
        let bg = &full[fx..fx + WIDTH];
        let clip_bg = self.mask & 0x02 == 0;
        let clip_sp = self.mask & 0x04 == 0;
        // Sprites: the first eight in OAM order on this line; a lower index
        // wins even behind the background.
        let mut sp = [0u8; WIDTH]; // bit 7: present, bit 6: behind, bits 0-4: palette index
        let mut sp0 = [false; WIDTH];
        if show_sp {
            for &(i, row) in sprites.iter().flatten() {
                if !draw && i != 0 {
                    continue;
                }
                // Line 0 draws the OAM bytes as they were on line 239.
                let bytes = if l == 0 { &self.carried } else { &self.oam };
                let o = &bytes[usize::from(i) * 4..][..4];
                let attr = o[2];
                let row = if attr & 0x80 != 0 {
                    height - 1 - row
                } else {
                    row
                };
                let addr = if tall {
                    let table = u16::from(o[1] & 1) * 0x1000;
                    let tile = u16::from(o[1] & 0xfe) + (row >> 3);
                    table + tile * 16 + (row & 7)
                } else {
                    let table = if self.ctrl & 0x08 != 0 { 0x1000 } else { 0 };
                    table + u16::from(o[1]) * 16 + row
                };
                let (lo, hi) = (chr[usize::from(addr)], chr[usize::from(addr) + 8]);
                for b in 0..8u16 {
                    let x = usize::from(o[3]) + usize::from(b);
                    // The last column shows only a sprite that starts there,
                    // as in tetanes-core, whose pictures the stored data hold.
                    if x >= WIDTH || (x == WIDTH - 1 && b > 0) {
                        break;
                    }
                    let bit = if attr & 0x40 != 0 { b } else { 7 - b };
                    let px = ((lo >> bit) & 1) | (((hi >> bit) & 1) << 1);
                    if px == 0 || (clip_sp && x < 8) {
                        continue;
                    }
                    if i == 0 {
                        sp0[x] = true;
                    }
                    if sp[x] & 0x80 == 0 {
                        sp[x] = 0x80 | ((attr & 0x20) << 1) | 0x10 | ((attr & 3) << 2) | px;
                    }
                }
            }
        }
        if hit_possible {
            let start = if clip_bg || clip_sp { 8 } else { 0 };
            if let Some(x) = (start..WIDTH - 1).find(|&x| sp0[x] && bg[x] != 0) {
                self.hit_at = self.at(u64::from(l), x as u64 + 1);
            }
        }
        if !draw {
            return;
        }
        self.bg_row.copy_from_slice(&full);
        self.sp_row.copy_from_slice(&sp);
        self.compose(0);
        self.pending = Some((l, 0));
    }

    /// The pending line's pixels `from..` out of its background and sprite
    /// rows, with the fine scroll as it is now (a game may change it
    /// mid-line, which moves the rest of the line's background).
    fn compose(&mut self, from: usize) {
        let fx = usize::from(self.fine_x);
        let clip_bg = self.mask & 0x02 == 0;
        let grey = if self.mask & 0x01 != 0 { 0x30 } else { 0x3f };
        let emphasis = u16::from(self.mask & 0xe0) << 1;
        for x in from..WIDTH {
            let b = if clip_bg && x < 8 {
                0
            } else {
                self.bg_row[x + fx]
            };
            let s = self.sp_row[x];
            let index = if s & 0x80 != 0 && (b == 0 || s & 0x40 == 0) {
                s & 0x1f
            } else {
                b
            };
            let colour = if self.rendering() {
                self.palette[Self::palette_index(u16::from(index))]
            } else {
                self.palette[0]
            };
            self.line[x] = u16::from(colour & grey) | emphasis;
        }
    }

    // The CPU's side: registers $2000-$2007 (the caller has run the PPU up
    // to the access's dot first).

    pub fn read_register(&mut self, reg: u16, chr: &[u8], mirroring: Mirroring) -> u8 {
        match reg & 7 {
            2 => {
                let value = self.status & 0xe0 | self.open_bus & 0x1f;
                self.status &= !0x80;
                self.w = false;
                value
            }
            4 => self.oam[usize::from(self.oam_addr)],
            7 => {
                let addr = self.v & 0x3fff;
                let value = if addr >= 0x3f00 {
                    self.read_buffer = self.vram(addr - 0x1000, chr, mirroring);
                    self.palette[Self::palette_index(addr)]
                } else {
                    let next = self.vram(addr, chr, mirroring);
                    std::mem::replace(&mut self.read_buffer, next)
                };
                self.advance_v();
                value
            }
            _ => self.open_bus,
        }
    }

    pub fn write_register(&mut self, reg: u16, value: u8, now: u64, mirroring: Mirroring) {
        match reg & 7 {
            0 => {
                if self.ctrl & 0x80 == 0 && value & 0x80 != 0 && self.status & 0x80 != 0 {
                    self.nmi = Some(now);
                }
                self.ctrl = value;
                self.t = (self.t & !0x0c00) | (u16::from(value & 3) << 10);
            }
            1 => self.mask = value,
            3 => self.oam_addr = value,
            4 => {
                self.oam[usize::from(self.oam_addr)] = value;
                self.oam_addr = self.oam_addr.wrapping_add(1);
            }
            5 => {
                if self.w {
                    self.t = (self.t & 0x8c1f)
                        | (u16::from(value & 7) << 12)
                        | (u16::from(value & 0xf8) << 2);
                } else {
                    self.t = (self.t & !0x1f) | u16::from(value >> 3);
                    self.fine_x = value & 7;
                    self.fine_x_changed(now);
                }
                self.w = !self.w;
            }
            6 => {
                if self.w {
                    self.t = (self.t & 0xff00) | u16::from(value);
                    self.v = self.t;
                } else {
                    self.t = (self.t & 0x00ff) | (u16::from(value & 0x3f) << 8);
                }
                self.w = !self.w;
            }
            7 => {
                let addr = self.v & 0x3fff;
                if addr >= 0x3f00 {
                    self.palette[Self::palette_index(addr)] = value & 0x3f;
                } else if addr >= 0x2000 {
                    self.nametables[Self::vram_index(addr, mirroring)] = value;
                }
                self.advance_v();
            }
            _ => {}
        }
        self.open_bus = value;
    }

    /// Redraws the rest of a line being drawn after a fine-scroll write.
    fn fine_x_changed(&mut self, now: u64) {
        if let Some((l, _)) = self.pending {
            let start = self.at(u64::from(l), 0);
            if now >= start && now < start + WIDTH as u64 {
                self.compose((now - start) as usize);
            }
        }
    }

    /// One byte of OAM DMA.
    pub fn dma_write(&mut self, value: u8) {
        self.oam[usize::from(self.oam_addr)] = value;
        self.oam_addr = self.oam_addr.wrapping_add(1);
    }

    fn advance_v(&mut self) {
        let step = if self.ctrl & 0x04 != 0 { 32 } else { 1 };
        self.v = self.v.wrapping_add(step) & 0x7fff;
    }

    fn vram(&self, addr: u16, chr: &[u8], mirroring: Mirroring) -> u8 {
        let addr = addr & 0x3fff;
        if addr < 0x2000 {
            chr[usize::from(addr)]
        } else {
            self.nametables[Self::vram_index(addr, mirroring)]
        }
    }
}

/// Where a running PPU draws: nowhere on frames nobody looks at.
pub type Canvas<'a> = Option<&'a mut Screen>;
