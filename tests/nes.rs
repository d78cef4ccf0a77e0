//! The NES backend against gym-super-mario-bros 7.4.0 itself: the same
//! controller bytes, frame by frame from the start of 1-1, must give the same
//! `x_pos`, `y_pos` and episode ends in both (`tests/nes/gym_trace.py` runs
//! the reference).
//!
//! It needs a Python with gym-super-mario-bros 7.4.0 and `numpy<2`, named by
//! `SAP_NES_PYTHON` (default `python3`); the ROM is the one that package
//! ships unless `SAP_SMB_ROM` names another. `.ci/run` makes a venv with
//! both and sets `SAP_NES_TESTS=1`, which makes their absence a failure.
//! Elsewhere a machine without them prints that the test did not run.

use sap_envs::nes::{Console, NesError, Rom, Stage};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// The reference Python and the ROM it ships, or `None` when not installed.
pub fn reference() -> Option<(String, PathBuf)> {
    let python = std::env::var("SAP_NES_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .args([
            "-W",
            "ignore",
            "-c",
            "import gym_super_mario_bros, os; \
             print(os.path.join(os.path.dirname(gym_super_mario_bros.__file__), \
             '_roms', 'super-mario-bros.nes'))",
        ])
        .output()
        .ok()
        .filter(|o| o.status.success());
    let Some(out) = out else {
        assert!(
            std::env::var_os("SAP_NES_TESTS").is_none(),
            "SAP_NES_TESTS is set but {python} cannot import gym_super_mario_bros"
        );
        eprintln!(
            "NOT RUN: the NES parity test needs gym-super-mario-bros 7.4.0 (SAP_NES_PYTHON); \
             .ci/run installs it"
        );
        return None;
    };
    let shipped = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let rom = std::env::var_os("SAP_SMB_ROM").map_or(shipped, PathBuf::from);
    Some((python, rom))
}

/// Per-frame `[x_pos, y_pos, done, flag]` of gym-super-mario-bros and its frames/s.
fn gym_trace(python: &str, stage: Stage, frames: &[u8]) -> (Vec<[i64; 4]>, f64) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/nes/gym_trace.py");
    let mut child = Command::new(python)
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("the reference script starts");
    let req = serde_json::json!({"world": stage.world, "stage": stage.stage, "frames": frames});
    child
        .stdin
        .take()
        .expect("its stdin")
        .write_all(req.to_string().as_bytes())
        .expect("the request is written");
    let out = child.wait_with_output().expect("the reference runs");
    assert!(out.status.success(), "gym_trace.py failed");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let rows = v["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| std::array::from_fn(|i| r[i].as_i64().expect("a number")))
        .collect();
    (rows, v["frames_per_s"].as_f64().expect("a rate"))
}

/// The same frames on our backend, resetting after each episode end as the script does.
fn our_trace(rom: &Rom, stage: Stage, frames: &[u8]) -> Result<(Vec<[i64; 4]>, f64), NesError> {
    let mut console = Console::boot(rom, stage)?;
    let start = console.save()?;
    let mut rows = Vec::with_capacity(frames.len());
    let t = std::time::Instant::now();
    for &b in frames {
        let done = console.gym_step(b)?;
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
    Ok((rows, frames.len() as f64 / t.elapsed().as_secs_f64()))
}

/// Right held, with A pressed for 20 frames out of every 80 (a run that
/// climbs the first pipes and dies, then goes again).
fn jumping_run(n: usize) -> Vec<u8> {
    (0..n)
        .map(|i| {
            if (i / 40) % 2 == 1 && i % 40 < 20 {
                0x81
            } else {
                0x80
            }
        })
        .collect()
}

#[test]
fn the_nes_backend_matches_gym_super_mario_bros_frame_by_frame() {
    let Some((python, rom_path)) = reference() else {
        return;
    };
    let rom = Rom::read(&rom_path).expect("the shipped ROM is Super Mario Bros");
    let stage = Stage::parse("smb-1-1").expect("1-1");
    let frames = jumping_run(2000);
    let (theirs, their_fps) = gym_trace(&python, stage, &frames);
    let (ours, our_fps) = our_trace(&rom, stage, &frames).expect("the emulator runs");
    assert_eq!(theirs.len(), frames.len());
    let first_diff = ours.iter().zip(&theirs).position(|(a, b)| a != b);
    let deaths = theirs.iter().filter(|r| r[2] == 1).count();
    eprintln!(
        "NES parity: {} frames, first difference {first_diff:?}, {deaths} episode ends; \
         ours {our_fps:.0} frames/s, gym-super-mario-bros {their_fps:.0}",
        frames.len()
    );
    if let Some(i) = first_diff {
        panic!(
            "frame {i}: ours {:?}, gym-super-mario-bros {:?} (x, y, done, flag)",
            ours[i], theirs[i]
        );
    }
    assert!(deaths >= 1, "the run includes a death");
    assert!(
        theirs.iter().map(|r| r[0]).max() > Some(600),
        "the run gets past the first pipes"
    );
}
