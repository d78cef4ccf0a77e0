//! The NES's 6502 (no decimal mode): the official instructions, each with
//! the bus accesses and idle cycles the real chip spends on it, so cycle
//! counts (page crossings, taken branches, read-modify-write) are exact.

use super::machine::Machine;

const C: u8 = 0x01;
const Z: u8 = 0x02;
const I: u8 = 0x04;
const D: u8 = 0x08;
const B: u8 = 0x10;
const U: u8 = 0x20;
const V: u8 = 0x40;
const N: u8 = 0x80;

/// How an instruction uses its operand's address.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Access {
    Read,
    Write,
    Modify,
}

impl Machine {
    fn fetch(&mut self) -> u8 {
        let pc = self.state.cpu.pc;
        self.state.cpu.pc = pc.wrapping_add(1);
        self.read(pc)
    }

    fn fetch16(&mut self) -> u16 {
        let lo = self.fetch();
        let hi = self.fetch();
        u16::from_le_bytes([lo, hi])
    }

    fn push(&mut self, value: u8) {
        let s = self.state.cpu.s;
        self.write(0x0100 | u16::from(s), value);
        self.state.cpu.s = s.wrapping_sub(1);
    }

    fn pull(&mut self) -> u8 {
        self.state.cpu.s = self.state.cpu.s.wrapping_add(1);
        self.read(0x0100 | u16::from(self.state.cpu.s))
    }

    fn set_zn(&mut self, value: u8) {
        let p = self.state.cpu.p & !(Z | N);
        self.state.cpu.p = p | if value == 0 { Z } else { 0 } | (value & N);
    }

    fn flag(&self, f: u8) -> bool {
        self.state.cpu.p & f != 0
    }

    fn set_flag(&mut self, f: u8, on: bool) {
        if on {
            self.state.cpu.p |= f;
        } else {
            self.state.cpu.p &= !f;
        }
    }

    fn zero_page(&mut self, index: Option<u8>) -> u16 {
        let base = self.fetch();
        let Some(index) = index else {
            return u16::from(base);
        };
        self.tick();
        u16::from(base.wrapping_add(index))
    }

    fn absolute(&mut self, index: Option<u8>, access: Access) -> u16 {
        let base = self.fetch16();
        let Some(index) = index else {
            return base;
        };
        let addr = base.wrapping_add(u16::from(index));
        if access != Access::Read || (addr ^ base) & 0xff00 != 0 {
            self.tick();
        }
        addr
    }

    fn indexed_indirect(&mut self) -> u16 {
        let p = self.fetch().wrapping_add(self.state.cpu.x);
        self.tick();
        let lo = self.read(u16::from(p));
        let hi = self.read(u16::from(p.wrapping_add(1)));
        u16::from_le_bytes([lo, hi])
    }

    fn indirect_indexed(&mut self, access: Access) -> u16 {
        let p = self.fetch();
        let lo = self.read(u16::from(p));
        let hi = self.read(u16::from(p.wrapping_add(1)));
        let base = u16::from_le_bytes([lo, hi]);
        let addr = base.wrapping_add(u16::from(self.state.cpu.y));
        if access != Access::Read || (addr ^ base) & 0xff00 != 0 {
            self.tick();
        }
        addr
    }

    /// The operand's address for the opcode's addressing mode (the 6502's
    /// regular layout: bits 2-4 pick the mode within each group).
    fn address(&mut self, op: u8, access: Access) -> u16 {
        let (x, y) = (self.state.cpu.x, self.state.cpu.y);
        // LDX/STX index zero page and absolute by Y.
        let xy = if matches!(op, 0x96 | 0xb6 | 0xbe) {
            y
        } else {
            x
        };
        match (op >> 2) & 7 {
            0 if op & 1 == 1 => self.indexed_indirect(),
            0 | 2 => {
                let pc = self.state.cpu.pc;
                self.state.cpu.pc = pc.wrapping_add(1);
                pc
            }
            1 => self.zero_page(None),
            3 => self.absolute(None, access),
            4 => self.indirect_indexed(access),
            5 => self.zero_page(Some(xy)),
            6 => self.absolute(Some(y), access),
            _ => self.absolute(Some(xy), access),
        }
    }

    fn operand(&mut self, op: u8) -> u8 {
        let addr = self.address(op, Access::Read);
        self.read(addr)
    }

    fn compare(&mut self, register: u8, value: u8) {
        self.set_flag(C, register >= value);
        self.set_zn(register.wrapping_sub(value));
    }

    fn add(&mut self, value: u8) {
        let a = self.state.cpu.a;
        let sum = u16::from(a) + u16::from(value) + u16::from(self.flag(C));
        let result = sum as u8;
        self.set_flag(C, sum > 0xff);
        self.set_flag(V, (a ^ result) & (value ^ result) & 0x80 != 0);
        self.state.cpu.a = result;
        self.set_zn(result);
    }

    fn branch(&mut self, taken: bool) {
        let offset = self.fetch() as i8;
        if taken {
            self.tick();
            let pc = self.state.cpu.pc;
            let target = pc.wrapping_add(offset as u16);
            if (target ^ pc) & 0xff00 != 0 {
                self.tick();
            }
            self.state.cpu.pc = target;
        }
    }

    /// A read-modify-write on memory or (mode 2) the accumulator.
    fn modify(&mut self, op: u8, f: fn(&mut Machine, u8) -> u8) {
        if (op >> 2) & 7 == 2 {
            self.tick();
            let a = self.state.cpu.a;
            self.state.cpu.a = f(self, a);
        } else {
            let addr = self.address(op, Access::Modify);
            let value = self.read(addr);
            self.tick();
            let result = f(self, value);
            self.write(addr, result);
        }
    }

    fn asl(&mut self, v: u8) -> u8 {
        self.set_flag(C, v & 0x80 != 0);
        let r = v << 1;
        self.set_zn(r);
        r
    }

    fn lsr(&mut self, v: u8) -> u8 {
        self.set_flag(C, v & 1 != 0);
        let r = v >> 1;
        self.set_zn(r);
        r
    }

    fn rol(&mut self, v: u8) -> u8 {
        let r = (v << 1) | u8::from(self.flag(C));
        self.set_flag(C, v & 0x80 != 0);
        self.set_zn(r);
        r
    }

    fn ror(&mut self, v: u8) -> u8 {
        let r = (v >> 1) | (u8::from(self.flag(C)) << 7);
        self.set_flag(C, v & 1 != 0);
        self.set_zn(r);
        r
    }

    fn inc(&mut self, v: u8) -> u8 {
        let r = v.wrapping_add(1);
        self.set_zn(r);
        r
    }

    fn dec(&mut self, v: u8) -> u8 {
        let r = v.wrapping_sub(1);
        self.set_zn(r);
        r
    }

    /// The non-maskable interrupt: seven cycles, then the handler.
    pub fn interrupt(&mut self) {
        self.idle = false;
        self.tick();
        self.tick();
        let pc = self.state.cpu.pc;
        self.push((pc >> 8) as u8);
        self.push(pc as u8);
        let p = (self.state.cpu.p | U) & !B;
        self.push(p);
        self.state.cpu.p |= I;
        let lo = self.read(0xfffa);
        let hi = self.read(0xfffb);
        self.state.cpu.pc = u16::from_le_bytes([lo, hi]);
    }

    /// Runs one instruction.
    pub fn instruction(&mut self) {
        if let Some(page) = self.state.dma.take() {
            self.oam_dma(page);
        }
        let at = self.state.cpu.pc;
        let op = self.fetch();
        match op {
            // Loads and stores.
            0xa9 | 0xa5 | 0xb5 | 0xad | 0xbd | 0xb9 | 0xa1 | 0xb1 => {
                let v = self.operand(op);
                self.state.cpu.a = v;
                self.set_zn(v);
            }
            0xa2 | 0xa6 | 0xb6 | 0xae | 0xbe => {
                let v = self.operand(op);
                self.state.cpu.x = v;
                self.set_zn(v);
            }
            0xa0 | 0xa4 | 0xb4 | 0xac | 0xbc => {
                let v = self.operand(op);
                self.state.cpu.y = v;
                self.set_zn(v);
            }
            0x85 | 0x95 | 0x8d | 0x9d | 0x99 | 0x81 | 0x91 => {
                let addr = self.address(op, Access::Write);
                self.write(addr, self.state.cpu.a);
            }
            0x86 | 0x96 | 0x8e => {
                let addr = self.address(op, Access::Write);
                self.write(addr, self.state.cpu.x);
            }
            0x84 | 0x94 | 0x8c => {
                let addr = self.address(op, Access::Write);
                self.write(addr, self.state.cpu.y);
            }
            // Arithmetic and logic on the accumulator.
            0x69 | 0x65 | 0x75 | 0x6d | 0x7d | 0x79 | 0x61 | 0x71 => {
                let v = self.operand(op);
                self.add(v);
            }
            0xe9 | 0xe5 | 0xf5 | 0xed | 0xfd | 0xf9 | 0xe1 | 0xf1 => {
                let v = self.operand(op);
                self.add(!v);
            }
            0x29 | 0x25 | 0x35 | 0x2d | 0x3d | 0x39 | 0x21 | 0x31 => {
                let v = self.operand(op);
                self.state.cpu.a &= v;
                self.set_zn(self.state.cpu.a);
            }
            0x09 | 0x05 | 0x15 | 0x0d | 0x1d | 0x19 | 0x01 | 0x11 => {
                let v = self.operand(op);
                self.state.cpu.a |= v;
                self.set_zn(self.state.cpu.a);
            }
            0x49 | 0x45 | 0x55 | 0x4d | 0x5d | 0x59 | 0x41 | 0x51 => {
                let v = self.operand(op);
                self.state.cpu.a ^= v;
                self.set_zn(self.state.cpu.a);
            }
            0xc9 | 0xc5 | 0xd5 | 0xcd | 0xdd | 0xd9 | 0xc1 | 0xd1 => {
                let v = self.operand(op);
                self.compare(self.state.cpu.a, v);
            }
            0xe0 | 0xe4 | 0xec => {
                let v = self.operand(op);
                self.compare(self.state.cpu.x, v);
            }
            0xc0 | 0xc4 | 0xcc => {
                let v = self.operand(op);
                self.compare(self.state.cpu.y, v);
            }
            0x24 | 0x2c => {
                let v = self.operand(op);
                self.set_flag(Z, self.state.cpu.a & v == 0);
                self.state.cpu.p = (self.state.cpu.p & !(N | V)) | (v & (N | V));
            }
            // Read-modify-write.
            0x0a | 0x06 | 0x16 | 0x0e | 0x1e => self.modify(op, Machine::asl),
            0x4a | 0x46 | 0x56 | 0x4e | 0x5e => self.modify(op, Machine::lsr),
            0x2a | 0x26 | 0x36 | 0x2e | 0x3e => self.modify(op, Machine::rol),
            0x6a | 0x66 | 0x76 | 0x6e | 0x7e => self.modify(op, Machine::ror),
            0xe6 | 0xf6 | 0xee | 0xfe => self.modify(op, Machine::inc),
            0xc6 | 0xd6 | 0xce | 0xde => self.modify(op, Machine::dec),
            // Registers.
            0xe8 | 0xca | 0xc8 | 0x88 | 0xaa | 0xa8 | 0x8a | 0x98 | 0xba | 0x9a => {
                self.tick();
                let c = &mut self.state.cpu;
                let (x, y, a) = (c.x, c.y, c.a);
                match op {
                    0xe8 => c.x = x.wrapping_add(1),
                    0xca => c.x = x.wrapping_sub(1),
                    0xc8 => c.y = y.wrapping_add(1),
                    0x88 => c.y = y.wrapping_sub(1),
                    0xaa => c.x = a,
                    0xa8 => c.y = a,
                    0x8a => c.a = x,
                    0x98 => c.a = y,
                    0xba => c.x = c.s,
                    // TXS sets no flags.
                    _ => {
                        c.s = x;
                        return;
                    }
                }
                let v = match op {
                    0xe8 | 0xca | 0xaa | 0xba => c.x,
                    0xc8 | 0x88 | 0xa8 => c.y,
                    _ => c.a,
                };
                self.set_zn(v);
            }
            // Flags.
            0x18 | 0x38 | 0x58 | 0x78 | 0xb8 | 0xd8 | 0xf8 => {
                self.tick();
                let (f, on) = match op {
                    0x18 => (C, false),
                    0x38 => (C, true),
                    0x58 => (I, false),
                    0x78 => (I, true),
                    0xb8 => (V, false),
                    0xd8 => (D, false),
                    _ => (D, true),
                };
                self.set_flag(f, on);
            }
            0xea => self.tick(),
            // Branches.
            0x10 => self.branch(!self.flag(N)),
            0x30 => self.branch(self.flag(N)),
            0x50 => self.branch(!self.flag(V)),
            0x70 => self.branch(self.flag(V)),
            0x90 => self.branch(!self.flag(C)),
            0xb0 => self.branch(self.flag(C)),
            0xd0 => self.branch(!self.flag(Z)),
            0xf0 => self.branch(self.flag(Z)),
            // Jumps and the stack.
            0x4c => {
                let target = self.fetch16();
                self.state.cpu.pc = target;
                self.idle = target == at;
            }
            0x6c => {
                let ptr = self.fetch16();
                let lo = self.read(ptr);
                // The 6502 does not carry into the pointer's high byte.
                let hi = self.read((ptr & 0xff00) | (ptr.wrapping_add(1) & 0x00ff));
                self.state.cpu.pc = u16::from_le_bytes([lo, hi]);
            }
            0x20 => {
                let lo = self.fetch();
                self.tick();
                let pc = self.state.cpu.pc;
                self.push((pc >> 8) as u8);
                self.push(pc as u8);
                let hi = self.fetch();
                self.state.cpu.pc = u16::from_le_bytes([lo, hi]);
            }
            0x60 => {
                self.tick();
                self.tick();
                let lo = self.pull();
                let hi = self.pull();
                self.state.cpu.pc = u16::from_le_bytes([lo, hi]).wrapping_add(1);
                self.tick();
            }
            0x40 => {
                self.tick();
                self.tick();
                let p = self.pull();
                self.state.cpu.p = (p | U) & !B;
                let lo = self.pull();
                let hi = self.pull();
                self.state.cpu.pc = u16::from_le_bytes([lo, hi]);
            }
            0x00 => {
                self.fetch();
                let pc = self.state.cpu.pc;
                self.push((pc >> 8) as u8);
                self.push(pc as u8);
                let p = self.state.cpu.p | B | U;
                self.push(p);
                self.state.cpu.p |= I;
                let lo = self.read(0xfffe);
                let hi = self.read(0xffff);
                self.state.cpu.pc = u16::from_le_bytes([lo, hi]);
            }
            0x48 => {
                self.tick();
                self.push(self.state.cpu.a);
            }
            0x08 => {
                self.tick();
                self.push(self.state.cpu.p | B | U);
            }
            0x68 => {
                self.tick();
                self.tick();
                let v = self.pull();
                self.state.cpu.a = v;
                self.set_zn(v);
            }
            0x28 => {
                self.tick();
                self.tick();
                let p = self.pull();
                self.state.cpu.p = (p | U) & !B;
            }
            _ => {
                self.state.jammed = Some((at, op));
                // Stay on the opcode so a caller that goes on jams again.
                self.state.cpu.pc = at;
            }
        }
    }
}
