//! Finds an action sequence that clears a stage of the real game: MPC with
//! the emulator as the dynamics and the true reward (the change of `x_pos`)
//! as the score, sticky actions off. Prints `x_pos flag actions` (one digit
//! per agent step). `tests/data/smb-1-1-clear.txt` came from
//!
//! ```sh
//! cargo run --release -p sap-models --example nes_clear -- ROM smb-1-1 1 24 8
//! ```
//!
//! (seed 1, 24 sequences, horizon 8: about 290 steps, 12 minutes here).

use sap_envs::Env as _;
use sap_envs::nes::{NesConfig, NesMario, Rom, Stage};
use sap_models::plan::{EnvDynamics, PlannerConfig, TrueReward, plan};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [rom, stage, seed, samples, horizon] = args.as_slice() else {
        return Err("usage: nes_clear ROM STAGE SEED SAMPLES HORIZON".into());
    };
    let rom = Rom::read(std::path::Path::new(rom))?;
    let stage = Stage::parse(stage)?;
    let config = NesConfig {
        sticky: 0.0,
        ..NesConfig::default()
    };
    let world = || NesMario::new(&rom, stage, config.clone());
    let (mut env, mut dynamics, mut score) = (
        world()?,
        EnvDynamics::new(world()?),
        TrueReward::new(world()?),
    );
    let planner = PlannerConfig {
        samples: samples.parse()?,
        horizon: horizon.parse()?,
        ..PlannerConfig::default()
    };
    planner.validate()?;
    let mut rng = sap_envs::seed::rng(seed.parse()?);
    env.reset(0);
    let mut actions = String::new();
    loop {
        let state = env.state().ok_or("no state")?.clone();
        let p = plan(&planner, 5, &mut score, &mut dynamics, &state, &mut rng);
        let s = env.step(p.action)?;
        actions.push(char::from(b'0' + p.action as u8));
        if actions.len().is_multiple_of(25) {
            eprintln!("step {}: x_pos {}", actions.len(), s.info["x_pos"]);
        }
        if s.terminated || s.truncated {
            println!("{} {} {actions}", s.info["x_pos"], s.info["flag_get"]);
            return Ok(());
        }
    }
}
