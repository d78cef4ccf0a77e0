//! The platformer's exploration policy: a weak reactive runner with
//! epsilon-greedy noise, standing in for the paper's early-stopped curiosity
//! agent (which it also ran with epsilon 0.4 for two thirds of the episodes and
//! 0.2 for the rest).
//!
//! Each trajectory draws its own runner: how far ahead it notices a wall, a
//! pit or an enemy, how long it holds A when it jumps, whether it likes to run
//! and how often it hesitates. Looking only at tiles and enemies near the
//! player, it jumps at what it notices and otherwise goes right. Runners that
//! notice late, hold A briefly or hesitate die early; sharp ones get far; the
//! noise makes even sharp ones stumble. So the data mixes trajectories of very
//! different quality, as SAP needs.

use crate::explore::Policy;
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::nes::{NesMario, NesState};
use sap_envs::platformer::{Platformer, PlatformerState, SUB, TILE, is_solid};
use sap_envs::seed::Rng;
use serde::{Deserialize, Serialize};

/// Knobs of the platformer's exploration data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunnerConfig {
    /// Number of trajectories (the paper collected 30000 on World 1-1).
    pub trajectories: usize,
    /// Epsilon-greedy noise of the first `high_share` of trajectories, then of the rest.
    /// The paper's text: 0.4 for 20000 episodes, then 0.2 for 10000. The default
    /// is the authors' code (`--e_greedy 1`): every action uniformly random, so
    /// the data does not tie actions to situations; it measured better here.
    pub epsilon_high: f32,
    pub epsilon_low: f32,
    pub high_share: f32,
    /// How far ahead (pixels) a runner notices danger: drawn per trajectory in this range.
    pub notice_px: [i32; 2],
    /// Agent steps a runner holds A on a jump: drawn per trajectory in this range.
    pub hold_steps: [u32; 2],
    /// Per-step probability of standing still: drawn per trajectory in `[0, max_hesitation]`.
    pub max_hesitation: f32,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        Self {
            trajectories: 3000,
            epsilon_high: 1.0,
            epsilon_low: 1.0,
            high_share: 2.0 / 3.0,
            notice_px: [0, 40],
            hold_steps: [1, 8],
            max_hesitation: 0.3,
        }
    }
}

impl RunnerConfig {
    /// The epsilon-greedy noise of trajectory `i` of a collection.
    pub fn epsilon(&self, i: usize) -> f32 {
        let high = (i as f32) < self.high_share * self.trajectories as f32;
        if high {
            self.epsilon_high
        } else {
            self.epsilon_low
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=crate::explore::MAX_TRAJECTORIES).contains(&self.trajectories) {
            return Err(Invalid(format!(
                "trajectories = {} is outside 1..={}",
                self.trajectories,
                crate::explore::MAX_TRAJECTORIES
            )));
        }
        for (name, p) in [
            ("epsilon_high", self.epsilon_high),
            ("epsilon_low", self.epsilon_low),
            ("high_share", self.high_share),
            ("max_hesitation", self.max_hesitation),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Invalid(format!("{name} = {p} is outside [0, 1]")));
            }
        }
        let [a, b] = self.notice_px;
        if !(0 <= a && a <= b && b <= 256) {
            return Err(Invalid(format!(
                "notice_px = [{a}, {b}] must satisfy 0 <= a <= b <= 256"
            )));
        }
        let [a, b] = self.hold_steps;
        if !(1 <= a && a <= b && b <= 64) {
            return Err(Invalid(format!(
                "hold_steps = [{a}, {b}] must satisfy 1 <= a <= b <= 64"
            )));
        }
        Ok(())
    }
}

/// The runner of the module docs.
#[derive(Debug, Clone)]
pub struct Runner {
    config: RunnerConfig,
    /// Trajectories begun so far, which decides the epsilon.
    episode: usize,
    epsilon: f32,
    notice: i32,
    hold: u32,
    runs: bool,
    hesitation: f32,
    /// Steps of A left on the current jump; whether A was held last step.
    holding: u32,
    pressed: bool,
}

impl Runner {
    pub fn new(config: RunnerConfig) -> Self {
        Runner {
            config,
            episode: 0,
            epsilon: 0.0,
            notice: 0,
            hold: 1,
            runs: false,
            hesitation: 0.0,
            holding: 0,
            pressed: false,
        }
    }
}

/// What a runner sees of a Mario world: whether the player stands on
/// something, and whether a wall, a pit or an enemy lies within `notice`
/// pixels ahead. The Mario-like world answers from its layout, the real game
/// (`sap_envs::nes`) from its RAM, so one runner explores both.
pub trait Sight: sap_envs::Env {
    fn on_ground(&self, state: &Self::State) -> bool;
    fn danger_ahead(&self, state: &Self::State, notice: i32) -> bool;
}

impl Sight for Platformer {
    fn on_ground(&self, state: &PlatformerState) -> bool {
        state.world.body.on_ground
    }

    fn danger_ahead(&self, state: &PlatformerState, notice: i32) -> bool {
        let layout = self.layout();
        let w = &state.world;
        let (x, y) = (w.body.x / SUB, w.body.y / SUB);
        let feet_row = (y + TILE).div_euclid(TILE);
        let reach = x + TILE + notice;
        // Walls and pits, column by column.
        for px in (x + TILE..=reach).step_by(4) {
            let col = px.div_euclid(TILE);
            let blocked = [y + 2, y + TILE - 3].iter().any(|&py| {
                layout
                    .tile(w, col, py.div_euclid(TILE))
                    .is_some_and(is_solid)
            });
            let floor = layout.tile(w, col, feet_row).is_some_and(is_solid);
            if blocked || (w.body.on_ground && !floor) {
                return true;
            }
        }
        w.entities.iter().any(|e| {
            let (ex, ey) = (e.x / SUB, e.y / SUB);
            !e.kind.is_lift() && ex + TILE > x && ex <= reach && (ey - y).abs() < 2 * TILE
        })
    }
}

impl Sight for NesMario {
    fn on_ground(&self, state: &NesState) -> bool {
        state.ram().on_ground()
    }

    /// The same tests on the game's block buffer and enemy slots (small
    /// Mario is one 16-pixel tile, `x_pos` its left edge).
    fn danger_ahead(&self, state: &NesState, notice: i32) -> bool {
        let ram = state.ram();
        let (x, y) = (state.x_pos, ram.player_top());
        let reach = x + TILE + notice;
        for px in (x + TILE..=reach).step_by(4) {
            let blocked = [y + 2, y + TILE - 3].iter().any(|&py| ram.solid_at(px, py));
            let floor = ram.solid_at(px, y + TILE);
            if blocked || (ram.on_ground() && !floor) {
                return true;
            }
        }
        ram.enemies()
            .any(|(ex, ey)| ex + TILE > x && ex <= reach && (ey - y).abs() < 2 * TILE)
    }
}

impl<E: Sight> Policy<E> for Runner {
    fn begin_episode(&mut self, _env: &E, rng: &mut Rng) {
        let c = &self.config;
        self.epsilon = c.epsilon(self.episode);
        self.episode += 1;
        self.notice = rng.random_range(c.notice_px[0]..=c.notice_px[1]);
        self.hold = rng.random_range(c.hold_steps[0]..=c.hold_steps[1]);
        self.runs = rng.random::<bool>();
        self.hesitation = rng.random::<f32>() * c.max_hesitation;
        self.holding = 0;
        self.pressed = false;
    }

    fn set_episode(&mut self, i: usize) {
        self.episode = i;
    }

    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        let (go, jump) = if self.runs { (3, 4) } else { (1, 2) };
        let planned = if self.holding > 0 {
            self.holding -= 1;
            jump
        } else if self.pressed {
            // Let go of A, so the next jump is a fresh press.
            go
        } else if env.on_ground(state) && env.danger_ahead(state, self.notice) {
            self.holding = self.hold - 1;
            jump
        } else if rng.random::<f32>() < self.hesitation {
            0
        } else {
            go
        };
        let action = if rng.random::<f32>() < self.epsilon {
            rng.random_range(0..5)
        } else {
            planned
        };
        self.pressed = matches!(action, 2 | 4);
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::collect;
    use sap_envs::platformer::PlatformerConfig;

    fn train_level() -> Platformer {
        let level = crate::levels::shipped(crate::levels::TRAIN).expect("shipped");
        Platformer::new(level, PlatformerConfig::default()).expect("config")
    }

    #[test]
    fn runs_are_seeded_and_of_very_different_quality() {
        let mut env = train_level();
        // The paper's noise: a runner more often than not.
        let config = RunnerConfig {
            trajectories: 60,
            epsilon_high: 0.4,
            epsilon_low: 0.2,
            ..Default::default()
        };
        let mut p = Runner::new(config.clone());
        let a = collect(&mut env, &mut p, 60, 3, &mut |_| {}).expect("collects");
        let mut p = Runner::new(config);
        let b = collect(&mut env, &mut p, 60, 3, &mut |_| {}).expect("collects");
        assert_eq!(a, b);
        let mut d: Vec<f32> = a.iter().map(|t| t.terminal_reward).collect();
        d.sort_by(f32::total_cmp);
        let (q1, q3) = (d[15], d[45]);
        assert!(q3 > 2.0 * q1.max(1.0), "distances barely vary: {d:?}");
        assert!(d[59] > 1000.0, "nobody gets far: {d:?}");
        let deaths = a.iter().filter(|t| t.terminated).count();
        assert!(deaths > 20, "only {deaths} of 60 died");
    }

    #[test]
    fn config_validation_names_the_field() {
        let bad = RunnerConfig {
            notice_px: [10, 5],
            ..Default::default()
        };
        assert!(bad.validate().expect_err("range").0.contains("notice_px"));
        assert!(RunnerConfig::default().validate().is_ok());
    }
}
