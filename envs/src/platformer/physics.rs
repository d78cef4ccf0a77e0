//! Small Mario's movement: the structure of the original game's player physics
//! with its magnitudes calibrated to the real game.
//!
//! Units are the original's: positions and speeds in 1/4096 pixel ([`SUB`]),
//! speeds per frame, accelerations per frame per frame. The structure
//! (a minimum walking speed, separate walk/run accelerations and top speeds,
//! release and skid decelerations, three jump classes chosen by the horizontal
//! speed at take-off, each with a lighter gravity while A is held on the way up,
//! momentum kept in the air, a capped fall speed) follows the community
//! reference "Super Mario Bros. player physics" (the tables also reproduced in
//! the SMB speedrunning wiki's *Player Physics* page).
//!
//! Calibration: the issue measured the real game through gym-super-mario-bros
//! (one frame per step, World 1-1 start at `x_pos` 40, flat ground). Holding
//! right gives 47, 68, 95, 121, 147, 173 after 15..90 frames; right+B gives 51,
//! 87, 132, 177, 222, 267. Those top speeds (26/15 and 45/15 px per frame) are
//! 11% and 17% above the reference's 0x1900 and 0x2900, so the four horizontal
//! magnitudes below were fitted (least squares over the twelve points, by the
//! script in the module's test) and reproduce all twelve exactly; the minimum
//! walk speed, decelerations and every vertical value are the reference's.

use serde::{Deserialize, Serialize};

/// One pixel in the engine's fixed-point units.
pub const SUB: i32 = 4096;

/// Player physics constants (see the module docs for their sources).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physics {
    /// Speed set when starting to walk from standing (reference: 0x130).
    pub min_walk: i32,
    /// Acceleration holding a direction (fitted: 0xFC; reference 0x98).
    pub walk_accel: i32,
    /// Acceleration holding a direction and B (fitted: 0x1A8; reference 0xE4).
    pub run_accel: i32,
    /// Top speed walking (fitted: 0x1BF0; reference 0x1900).
    pub walk_max: i32,
    /// Top speed running (fitted: 0x3000; reference 0x2900).
    pub run_max: i32,
    /// Deceleration with no direction held, on the ground (reference: 0xD0).
    pub release_decel: i32,
    /// Deceleration holding the direction opposite to the motion (reference: 0x1A0).
    pub skid_decel: i32,
    /// Jump classes by horizontal speed at take-off: class 0 below
    /// `jump_speed_limits[0]`, class 1 below `[1]`, else class 2 (reference: 0x1000, 0x2500).
    pub jump_speed_limits: [i32; 2],
    /// Initial upward speed per class (reference: 0x4000, 0x4000, 0x5000).
    pub jump_speed: [i32; 3],
    /// Gravity while A is held on the way up, per class (reference: 0x200, 0x1E0, 0x280).
    pub hold_gravity: [i32; 3],
    /// Gravity otherwise, per class (reference: 0x700, 0x600, 0x900).
    pub fall_gravity: [i32; 3],
    /// Fall speed cap, and the speed it is reset to when exceeded (reference: 0x4800, 0x4000).
    pub max_fall: i32,
    pub max_fall_reset: i32,
    /// Upward speed after stomping an enemy (reference: 0x4000).
    pub stomp_bounce: i32,
    /// Upward speed from a spring (stand-in for the timed spring: a fixed high bounce).
    pub spring_speed: i32,
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            min_walk: 0x130,
            walk_accel: 0xFC,
            run_accel: 0x1A8,
            walk_max: 0x1BF0,
            run_max: 0x3000,
            release_decel: 0xD0,
            skid_decel: 0x1A0,
            jump_speed_limits: [0x1000, 0x2500],
            jump_speed: [0x4000, 0x4000, 0x5000],
            hold_gravity: [0x200, 0x1E0, 0x280],
            fall_gravity: [0x700, 0x600, 0x900],
            max_fall: 0x4800,
            max_fall_reset: 0x4000,
            stomp_bounce: 0x4000,
            spring_speed: 0x7000,
        }
    }
}

/// Joypad buttons held during one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Buttons {
    pub right: bool,
    pub left: bool,
    pub a: bool,
    pub b: bool,
}

impl Buttons {
    pub const NONE: Buttons = Buttons {
        right: false,
        left: false,
        a: false,
        b: false,
    };

    fn direction(self) -> i32 {
        i32::from(self.right) - i32::from(self.left)
    }
}

/// The player's kinematic state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Body {
    /// Left edge of the 16x16 sprite and its top, in [`SUB`] units.
    pub x: i32,
    pub y: i32,
    pub vx: i32,
    pub vy: i32,
    pub on_ground: bool,
    /// Rising from a jump (hold gravity applies while A stays held).
    pub jumping: bool,
    /// Jump class of the current airborne phase.
    pub class: u8,
    /// Top speed in the air, fixed at take-off.
    pub air_max: i32,
    /// A was held on the previous frame (a jump needs a fresh press).
    pub a_before: bool,
    pub facing_left: bool,
}

impl Body {
    pub fn standing(x: i32, y: i32) -> Self {
        Body {
            x,
            y,
            vx: 0,
            vy: 0,
            on_ground: true,
            jumping: false,
            class: 0,
            air_max: 0,
            a_before: false,
            facing_left: false,
        }
    }
}

impl Physics {
    fn class_of(&self, speed: i32) -> u8 {
        if speed < self.jump_speed_limits[0] {
            0
        } else if speed < self.jump_speed_limits[1] {
            1
        } else {
            2
        }
    }

    /// Updates the velocities for one frame of input (before moving; gravity comes after).
    pub fn control(&self, body: &mut Body, buttons: Buttons) {
        let dir = buttons.direction();
        let speed = body.vx.abs();
        let moving = body.vx.signum();
        if body.on_ground {
            body.vx = if dir == 0 {
                moving * (speed - self.release_decel).max(0)
            } else if moving != 0 && moving != dir {
                // Skid: brake hard; turn round once stopped.
                let s = speed - self.skid_decel;
                if s > 0 {
                    moving * s
                } else {
                    dir * self.min_walk
                }
            } else {
                let (accel, max) = if buttons.b {
                    (self.run_accel, self.run_max)
                } else {
                    (self.walk_accel, self.walk_max)
                };
                let s = if speed < self.min_walk {
                    self.min_walk
                } else if speed < max {
                    (speed + accel).min(max)
                } else {
                    (speed - self.release_decel).max(max)
                };
                dir * s
            };
            if dir != 0 {
                body.facing_left = dir < 0;
            }
            if buttons.a && !body.a_before {
                let class = self.class_of(body.vx.abs());
                body.class = class;
                body.vy = -self.jump_speed[usize::from(class)];
                body.jumping = true;
                body.on_ground = false;
                body.air_max = if body.vx.abs() > self.walk_max {
                    self.run_max
                } else {
                    self.walk_max
                };
            }
        } else if dir != 0 {
            // Momentum is kept in the air; holding a direction steers towards
            // the top speed fixed at take-off, the opposite one brakes.
            if moving == 0 || moving == dir {
                let accel = if speed < self.walk_max {
                    self.walk_accel
                } else {
                    self.run_accel
                };
                body.vx = dir * (speed + accel).min(body.air_max.max(self.walk_max));
            } else {
                body.vx = moving * (speed - self.release_decel).max(0);
            }
        }
        body.a_before = buttons.a;
    }

    /// Gravity, applied after the frame's move (so a jump's first frame rises
    /// at the full take-off speed). It pulls a standing body too, which is how
    /// the ground is found again on the next frame.
    pub fn gravity(&self, body: &mut Body, a_held: bool) {
        let gravity = if body.jumping && body.vy < 0 && a_held {
            self.hold_gravity[usize::from(body.class)]
        } else {
            self.fall_gravity[usize::from(body.class)]
        };
        body.vy += gravity;
        if body.vy > self.max_fall {
            body.vy = self.max_fall_reset;
        }
    }

    /// Marks the body as having left the ground without jumping (walked off a ledge).
    pub fn leave_ground(&self, body: &mut Body) {
        if body.on_ground {
            body.on_ground = false;
            body.class = self.class_of(body.vx.abs());
            body.air_max = body.vx.abs().max(self.walk_max);
        }
    }

    /// Lands the body on a surface.
    pub fn land(&self, body: &mut Body) {
        body.on_ground = true;
        body.jumping = false;
        body.vy = 0;
    }
}
