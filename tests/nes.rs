//! The NES backend against gym-super-mario-bros 7.4.0 itself: the same
//! controller bytes, frame by frame from the start of 1-1, must give the same
//! `x_pos`, `y_pos` and episode ends in both (`server/src/nes_trace.py` runs
//! the reference).
//!
//! It needs a Python with gym-super-mario-bros 7.4.0 and `numpy<2`, named by
//! `SAP_NES_PYTHON` (default `python3`); the ROM is the one that package
//! ships unless `SAP_SMB_ROM` names another. `.ci/run` makes a venv with
//! both and sets `SAP_NES_TESTS=1`, which makes their absence a failure.
//! Elsewhere a machine without them prints that the test did not run.

use sap_envs::nes::{Draw, Rom, Stage, jumping_run, run_frames};
use sap_server::cli::nes::gym_trace;
use std::path::PathBuf;
use std::process::Command;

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

/// The reference's Python, the ROM and World 1-1, when the reference is installed.
fn on_1_1() -> Option<(String, Rom, Stage)> {
    let (python, path) = reference()?;
    let rom = Rom::read(&path).expect("the shipped ROM is Super Mario Bros");
    Some((python, rom, Stage::parse("smb-1-1").expect("1-1")))
}

/// `stage` without sticky actions, reset: a fixed action sequence plays the same every time.
fn without_sticky(rom: &Rom, stage: Stage) -> sap_envs::nes::NesMario {
    use sap_envs::Env as _;
    use sap_envs::nes::{NesConfig, NesMario};
    let config = NesConfig {
        sticky: 0.0,
        ..NesConfig::default()
    };
    let mut env = NesMario::new(rom, stage, config).expect("boots");
    env.reset(0);
    env
}

#[test]
fn the_nes_backend_matches_gym_super_mario_bros_frame_by_frame() {
    let Some((python, rom, stage)) = on_1_1() else {
        return;
    };
    let frames = jumping_run(2000);
    let (theirs, their_fps) = gym_trace(&python, stage, &frames).expect("the reference runs");
    let (ours, our_fps) = run_frames(&rom, stage, &frames, Draw::Off).expect("the emulator runs");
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

/// A seeded run of RIGHT_ONLY actions, each held for 1-24 agent steps.
fn held_actions(seed: u64, n: usize) -> Vec<usize> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let (a, k) = ((next() % 5) as usize, 1 + (next() % 24) as usize);
        out.extend(std::iter::repeat_n(a, k));
    }
    out.truncate(n);
    out
}

/// Our console against tetanes-core's (cycle-accurate) on every stage the
/// seed studies use: RAM after every frame and the picture after every frame
/// an agent step looks at, drawing as the agent steps do (nothing, the tail,
/// then the last two frames), through deaths and restarts.
#[test]
fn the_fast_console_matches_the_cycle_accurate_reference_frame_by_frame() {
    use sap_envs::nes::{Console, Draw, Frames as _, action_buttons, gym_step};
    use sap_server::cli::nes::Tetanes;
    let Some((_, path)) = reference() else {
        return;
    };
    let rom = Rom::read(&path).expect("the shipped ROM is Super Mario Bros");
    for (k, name) in ["smb-1-1", "smb-2-1", "smb-3-1", "smb-4-1", "smb-5-1"]
        .iter()
        .enumerate()
    {
        let stage = Stage::parse(name).expect("a stage");
        let mut ours = Console::boot(&rom, stage).expect("boots");
        let mut theirs = Tetanes::boot(&rom, stage).expect("boots");
        let (ours_start, theirs_start) =
            (ours.save().expect("saves"), theirs.save().expect("saves"));
        let (mut ends, mut pictures) = (0, 0);
        for (step, a) in held_actions(k as u64, 600).into_iter().enumerate() {
            for (f, draw) in [Draw::Off, Draw::Tail, Draw::On, Draw::On]
                .into_iter()
                .enumerate()
            {
                let done = gym_step(&mut ours, action_buttons(a), draw).expect("runs");
                let theirs_done = gym_step(&mut theirs, action_buttons(a), draw).expect("runs");
                assert_eq!(
                    done, theirs_done,
                    "{name} step {step} frame {f}: episode end"
                );
                assert!(
                    ours.wram() == theirs.wram(),
                    "{name} step {step} frame {f}: RAM differs"
                );
                if draw == Draw::On {
                    let differ = ours
                        .screen()
                        .iter()
                        .zip(theirs.screen())
                        .filter(|(a, b)| a != b)
                        .count();
                    assert_eq!(differ, 0, "{name} step {step} frame {f}: pixels differ");
                    pictures += 1;
                }
                if done {
                    ours.restore(&ours_start).expect("restores");
                    theirs.restore(&theirs_start).expect("restores");
                    ends += 1;
                    break;
                }
            }
        }
        assert!(ends >= 1, "{name}: the run dies at least once ({ends})");
        eprintln!("{name}: 600 steps, {ends} episode ends, {pictures} pictures equal");
    }
}

/// The agent steps' observations (drawn only where looked at, a death
/// inside a step drawn again) are those of every frame drawn.
#[test]
fn agent_steps_see_what_the_cycle_accurate_reference_draws() {
    use sap_envs::Env as _;
    use sap_envs::nes::{Draw, OBS, action_buttons, gray_frame, gym_step};
    use sap_server::cli::nes::Tetanes;
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let mut env = without_sticky(&rom, stage);
    let mut theirs = Tetanes::boot(&rom, stage).expect("boots");
    let start = theirs.save().expect("saves");
    let mut ends = 0;
    for (step, a) in held_actions(7, 500).into_iter().enumerate() {
        let s = env.step(a).expect("a step");
        let (mut before, mut last) = (vec![0; OBS * OBS], vec![0; OBS * OBS]);
        let mut done = false;
        for f in 0..4 {
            done = gym_step(&mut theirs, action_buttons(a), Draw::On).expect("runs");
            if f == 2 {
                gray_frame(theirs.screen(), &mut before);
            }
            if done || f == 3 {
                gray_frame(theirs.screen(), &mut last);
                if f < 2 {
                    before.clone_from(&last);
                }
                break;
            }
        }
        let want: Vec<u8> = last.iter().zip(&before).map(|(l, b)| *l.max(b)).collect();
        let state = env.state().expect("a state");
        assert_eq!(
            state.frames[3 * OBS * OBS..],
            want[..],
            "step {step}: observation"
        );
        assert_eq!(s.terminated, done, "step {step}");
        if s.terminated {
            env.reset(0);
            theirs.restore(&start).expect("restores");
            ends += 1;
        }
    }
    assert!(ends >= 2, "the run dies more than once ({ends})");
}

/// A kept step's screen (the explorer's) is the picture the console shows at
/// the end of that step, here the cycle-accurate reference's, to the pixel;
/// the one-blank-frame picture of the state alone shows a frame later.
#[test]
fn a_steps_screen_is_the_consoles_picture_at_its_end() {
    use sap_envs::Env as _;
    use sap_envs::nes::{Draw, action_buttons, gym_step, picture_of};
    use sap_server::cli::nes::Tetanes;
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let mut env = without_sticky(&rom, stage);
    let mut theirs = Tetanes::boot(&rom, stage).expect("boots");
    let mut before = env.state().expect("a state").clone();
    let (mut steps, mut late_differs) = (0, 0);
    for (step, a) in held_actions(3, 200).into_iter().enumerate() {
        let s = env.step(a).expect("a step");
        for _ in 0..4 {
            if gym_step(&mut theirs, action_buttons(a), Draw::On).expect("runs") {
                break;
            }
        }
        let after = env.state().expect("a state").clone();
        let screen = env
            .render_step(&before, &after)
            .expect("the step re-runs onto its state");
        assert!(
            screen == picture_of(theirs.screen()),
            "step {step}: the screen is not the console's at the step's end"
        );
        late_differs += usize::from(env.render_state(&after) != screen);
        assert!(
            env.render_step(&after, &after).is_none(),
            "a state is not its own step"
        );
        steps += 1;
        if s.terminated {
            break;
        }
        before = after;
    }
    assert!(steps >= 50, "{steps} steps checked");
    assert!(
        late_differs * 2 > steps,
        "the picture a frame later differs on most steps ({late_differs} of {steps}), so this check can tell"
    );
}

/// A world without pictures (the perfect-dynamics planner's) steps to the
/// same positions, RAM and episode ends; only its observation frames go stale.
#[test]
fn a_world_without_pictures_moves_alike() {
    use sap_envs::Env as _;
    use sap_envs::MarioWorld as _;
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let mut drawn = without_sticky(&rom, stage);
    let mut blind = drawn.without_pictures();
    blind.reset(0);
    let (mut ends, mut stale) = (0, 0);
    for (k, a) in held_actions(3, 300).into_iter().enumerate() {
        let (s, t) = (
            drawn.step(a).expect("a step"),
            blind.step(a).expect("a step"),
        );
        let (p, q) = (
            drawn.state().expect("a state"),
            blind.state().expect("a state"),
        );
        assert_eq!(
            (p.x_pos, p.y_pos, &p.ram, p.ended),
            (q.x_pos, q.y_pos, &q.ram, q.ended),
            "step {k}"
        );
        assert_eq!(
            (s.reward, s.terminated),
            (t.reward, t.terminated),
            "step {k}"
        );
        stale += usize::from(p.frames != q.frames);
        if s.terminated {
            drawn.reset(0);
            blind.reset(0);
            ends += 1;
        }
    }
    assert!(
        ends >= 1 && stale > 250,
        "{ends} ends, {stale} stale observations"
    );
}

/// The perfect-dynamics planner's batch, stepped on both threads with its
/// repeated pairs stepped once, predicts what one copy stepping every pair
/// in turn does: the states a plan's sequences reach from one start.
#[test]
fn the_planner_steps_a_batch_as_one_world_steps_each_pair() {
    use sap_envs::Env as _;
    use sap_envs::MarioWorld as _;
    use sap_models::plan::{Dynamics as _, EnvDynamics};
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let mut blind = without_sticky(&rom, stage).without_pictures();
    let mut states = vec![];
    for a in held_actions(5, 60) {
        let s = blind.step(a).expect("a step");
        states.push(blind.state().expect("a state").clone());
        if s.terminated {
            break;
        }
    }
    let start = states[states.len() / 2].clone();
    // 128 sequences of 3 held actions from a state midway: most repeat another,
    // as the planner's samples share their first steps.
    let sequences: Vec<Vec<usize>> = (0..128u64)
        .map(|k| held_actions(k + 11, 3).into_iter().take(3).collect())
        .collect();
    let mut one = EnvDynamics::new(blind.clone());
    let mut two = EnvDynamics::on(vec![blind.clone(), blind.clone()]);
    let mut batch = vec![start; 128];
    for t in 0..3 {
        let actions: Vec<usize> = sequences.iter().map(|s| s[t]).collect();
        let a = one.predict(&batch, &actions);
        let b = two.predict(&batch, &actions);
        assert!(a == b, "step {t}: the batch on two threads differs");
        batch = a.into_iter().map(|(s, _)| s).collect();
    }
    let ends: std::collections::BTreeSet<i32> = batch.iter().map(|s| s.x_pos).collect();
    assert!(ends.len() > 3, "the sequences reach {} places", ends.len());
}

#[test]
fn the_nes_world_keeps_the_env_contract_and_its_wrappers() {
    use sap_envs::Env as _;
    use sap_envs::nes::{NesConfig, NesMario};
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let short = NesConfig {
        max_steps: 150,
        ..NesConfig::default()
    };
    let make = || NesMario::new(&rom, stage, short.clone()).expect("boots");
    sap_envs::conformance::check(make, &[0, 3]).expect("conformance");

    // Right+B held: 4 frames a step, the reward is the change of x_pos and
    // sums to the distance; the observation is the stack of gray screens.
    let mut env = NesMario::new(&rom, stage, NesConfig::default()).expect("boots");
    let (obs, info) = env.reset(11);
    assert_eq!(obs.shape, [4, 84, 84]);
    assert_eq!(
        info["x_pos"], 40,
        "1-1 starts at x_pos 40, as gym-super-mario-bros"
    );
    assert_eq!(info["y_pos"], 79);
    for (key, value) in [
        ("life", 2),
        ("time", 400),
        ("world", 1),
        ("stage", 1),
        ("coins", 0),
    ] {
        assert_eq!(info[key], value, "{key}");
    }
    assert_eq!(
        (&info["status"], &info["level"]),
        (&"small".into(), &"smb-1-1".into())
    );
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let s = env.step(3).expect("a step");
        total += s.reward;
        steps += 1;
        if s.terminated || s.truncated {
            assert!(
                s.terminated,
                "running right ends in a death before the time limit"
            );
            let d = s.info["distance"].as_f64().expect("distance");
            assert_eq!(f64::from(total), d, "rewards sum to the distance");
            assert!(d > 200.0, "the run gets past the start ({d})");
            let o = &s.observation.data;
            let (lo, hi) = o
                .iter()
                .fold((1.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
            assert!(
                hi - lo > 0.3,
                "the observation shows the screen ({lo}..{hi})"
            );
            break;
        }
        assert!(steps < 2000, "running right dies well before 2000 steps");
    }
    let img = env.render().expect("a picture");
    assert_eq!((img.width(), img.height()), (256, 240));
}

#[test]
fn an_agent_step_is_four_gym_frames() {
    use sap_envs::Env as _;
    use sap_envs::nes::action_buttons;
    let Some((python, rom, stage)) = on_1_1() else {
        return;
    };
    let mut env = without_sticky(&rom, stage);
    let actions: Vec<usize> = (0..300).map(|i| [1, 1, 3, 4, 4, 4, 3, 3][i % 8]).collect();
    let frames: Vec<u8> = actions
        .iter()
        .flat_map(|&a| [action_buttons(a); 4])
        .collect();
    let (theirs, _) = gym_trace(&python, stage, &frames).expect("the reference runs");
    let mut ended = false;
    for (k, &a) in actions.iter().enumerate() {
        let s = env.step(a).expect("a step");
        // The episode's last step ends at the frame gym-super-mario-bros said done.
        let f = (4 * k..4 * k + 4)
            .find(|&f| theirs[f][2] == 1)
            .unwrap_or(4 * k + 3);
        assert_eq!(
            [s.info["x_pos"].as_i64(), s.info["y_pos"].as_i64()],
            [Some(theirs[f][0]), Some(theirs[f][1])],
            "step {k}"
        );
        assert_eq!(s.terminated, theirs[f][2] == 1, "step {k}");
        if s.terminated {
            ended = true;
            break;
        }
    }
    assert!(ended, "the run ends in the level");
}

#[test]
fn sap_play_prints_the_games_own_positions() {
    use sap_envs::nes::action_buttons;
    let Some((python, rom)) = reference() else {
        return;
    };
    let rom = rom.display().to_string();
    let out = crate::common::sap_ok(&[
        "play",
        "--env",
        "nes",
        "--level",
        "smb-1-1",
        "--rom",
        &rom,
        "--actions",
        "0x30,1x60,2x20,1x400",
    ]);
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let frames: Vec<u8> = [(0, 30), (1, 60), (2, 20), (1, 400)]
        .iter()
        .flat_map(|&(a, n)| vec![action_buttons(a); n])
        .collect();
    let stage = Stage::parse("smb-1-1").expect("1-1");
    let (theirs, _) = gym_trace(&python, stage, &frames).expect("the reference runs");
    let end = theirs.iter().position(|r| r[2] == 1).expect("the run dies");
    assert_eq!(lines.len(), end + 1, "play stops at the death");
    for (l, r) in lines.iter().zip(&theirs) {
        assert_eq!(
            [l["x_pos"].as_i64(), l["y_pos"].as_i64()],
            [Some(r[0]), Some(r[1])]
        );
    }
    assert_eq!(lines[end]["status"], "dead");
}

#[test]
fn a_sequence_that_clears_1_1_reaches_the_flag_at_the_same_step_in_both() {
    use sap_envs::Env as _;
    use sap_envs::nes::action_buttons;
    let Some((python, rom, stage)) = on_1_1() else {
        return;
    };
    // Found by MPC through the emulator (models/examples/nes_clear.rs).
    let text = include_str!("data/smb-1-1-clear.txt");
    let actions: Vec<usize> = text.trim().bytes().map(|b| usize::from(b - b'0')).collect();
    let frames: Vec<u8> = actions
        .iter()
        .flat_map(|&a| [action_buttons(a); 4])
        .collect();
    let (theirs, _) = gym_trace(&python, stage, &frames).expect("the reference runs");
    let (ours, _) = run_frames(&rom, stage, &frames, Draw::Off).expect("the emulator runs");
    let end = |rows: &[[i64; 4]]| rows.iter().position(|r| r[2] == 1);
    let flag_frame = end(&theirs).expect("gym-super-mario-bros ends the episode");
    assert_eq!(theirs[flag_frame][3], 1, "at the flag, not a death");
    assert_eq!(end(&ours), Some(flag_frame), "the flag at the same frame");
    assert_eq!(ours[..=flag_frame], theirs[..=flag_frame]);
    // The agent steps reach it on the sequence's last step.
    let mut env = without_sticky(&rom, stage);
    for (k, &a) in actions.iter().enumerate() {
        let s = env.step(a).expect("a step");
        if s.terminated {
            assert_eq!(k + 1, actions.len(), "ends on the last step");
            assert_eq!(s.info["flag_get"], true);
            assert_eq!(flag_frame / 4, k, "the step holding the flag frame");
            eprintln!(
                "1-1 cleared in both at frame {flag_frame}, agent step {}",
                k + 1
            );
            return;
        }
    }
    panic!("the sequence did not end the stage");
}

/// The explorer's picture of a rollout on the real game: the clearing run's
/// screens stitched together are the whole of 1-1, and every screen of the
/// run agrees with it where it shows the stage (enemies move, Mario is left
/// out).
#[test]
fn the_clearing_run_stitches_a_picture_of_the_whole_stage() {
    use sap_envs::Env as _;
    use sap_envs::nes::panorama;
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let mut env = without_sticky(&rom, stage);
    let mut states = vec![env.state().expect("reset").clone()];
    for c in include_str!("data/smb-1-1-clear.txt").trim().chars() {
        env.advance(c.to_digit(10).expect("a digit") as usize)
            .expect("a step");
        states.push(env.state().expect("stepped").clone());
    }
    let t0 = std::time::Instant::now();
    let picture = panorama(&env, &states).expect("stitches");
    let took = t0.elapsed();
    // The flagpole stands at x 3160 or so; the camera stops a screen short of the castle.
    assert!(picture.width() > 3200, "{} px wide", picture.width());
    assert_eq!(picture.height(), 240);
    let mut worst = 1.0f64;
    let mut sum = 0.0;
    for s in &states {
        let screen = env.render_state(s);
        let camera = s.ram().camera();
        let (mut same, mut all) = (0u32, 0u32);
        for y in 32..200 {
            for x in 0..256u32 {
                let lx = camera + x as i32;
                if lx < 0 || lx as u32 >= picture.width() {
                    continue;
                }
                all += 1;
                same += u32::from(screen.get_pixel(x, y) == picture.get_pixel(lx as u32, y));
            }
        }
        let agree = f64::from(same) / f64::from(all);
        worst = worst.min(agree);
        sum += agree;
    }
    let mean = sum / states.len() as f64;
    eprintln!(
        "panorama of 1-1: {} screens in {took:.2?}, {} px, screens agree {mean:.3} on average, \
         {worst:.3} at worst",
        states.len(),
        picture.width()
    );
    assert!(
        mean > 0.9 && worst > 0.8,
        "mean {mean:.3}, worst {worst:.3}"
    );
    // The status bar is left out: its rows are the sky.
    let sky = *picture.get_pixel(0, 0);
    assert!((0..picture.width()).all(|x| (0..32).all(|y| *picture.get_pixel(x, y) == sky)));
}

#[test]
fn the_runner_explores_the_real_game_from_its_ram() {
    use sap_datasets::platformer::{Runner, RunnerConfig};
    use sap_envs::nes::{NesConfig, NesMario};
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let config = NesConfig {
        max_steps: 500,
        ..NesConfig::default()
    };
    let mut env = NesMario::new(&rom, stage, config).expect("boots");
    // The same runner with and without sight: noticing walls, pits and
    // enemies 40 px ahead and holding A for 8 steps gets far past the first
    // pipe (x_pos 448); noticing them only when touching, with 1-step jumps,
    // does not.
    let runner = |notice: i32, hold: u32| {
        Runner::new(RunnerConfig {
            trajectories: 1,
            epsilon_high: 0.0,
            epsilon_low: 0.0,
            notice_px: [notice, notice],
            hold_steps: [hold, hold],
            max_hesitation: 0.0,
            ..RunnerConfig::default()
        })
    };
    let run = |env: &mut NesMario, mut p: Runner, seed| {
        let t = sap_datasets::collect(env, &mut p, 1, seed, &mut |_| {}).expect("collects");
        t[0].terminal_reward
    };
    let sharp = run(&mut env, runner(40, 8), 0);
    let blind = run(&mut env, runner(0, 1), 0);
    eprintln!("runner on smb-1-1: sharp {sharp} px, blind {blind} px");
    assert!(
        sharp > 700.0,
        "the sighted runner gets past the pipes ({sharp})"
    );
    assert!(
        blind < 420.0,
        "the blind runner dies before the first pipe ({blind})"
    );
    // Seeded: the same data twice.
    let cfg = RunnerConfig {
        trajectories: 3,
        ..RunnerConfig::default()
    };
    let a = sap_datasets::collect(&mut env, &mut Runner::new(cfg.clone()), 3, 5, &mut |_| {});
    let b = sap_datasets::collect(&mut env, &mut Runner::new(cfg), 3, 5, &mut |_| {});
    assert_eq!(a.expect("collects"), b.expect("collects"));
}

#[test]
fn stored_nes_steps_rebuild_the_observations_and_collect_the_same_in_parallel() {
    use sap_datasets::platformer::{Runner, RunnerConfig};
    use sap_envs::nes::{NesConfig, NesMario, NesStep, stacked_observation, step_shift};
    use sap_envs::{Env, MarioWorld};
    let Some((_, rom, stage)) = on_1_1() else {
        return;
    };
    let config = NesConfig {
        max_steps: 120,
        ..NesConfig::default()
    };
    let env = NesMario::new(&rom, stage, config).expect("boots");
    let cfg = RunnerConfig {
        trajectories: 4,
        ..RunnerConfig::default()
    };
    let full = sap_datasets::collect(
        &mut env.clone(),
        &mut Runner::new(cfg.clone()),
        4,
        9,
        &mut |_| {},
    )
    .expect("collects");
    let make = || Ok((env.clone(), Runner::new(cfg.clone())));
    let mut told = 0;
    let kept = sap_datasets::collect_parallel(&make, 4, 9, 2, &NesStep::of, &mut |n| told = n)
        .expect("collects");
    assert_eq!(told, 4);
    for (f, k) in full.iter().zip(&kept) {
        assert_eq!(
            (&k.actions, k.terminal_reward),
            (&f.actions, f.terminal_reward)
        );
        for j in 0..f.states.len() {
            assert_eq!(
                stacked_observation(&k.states, j),
                env.observe(&f.states[j]).data,
                "step {j}"
            );
            assert_eq!(k.states[j].obs_position, env.obs_position(&f.states[j]));
            if j > 0 {
                let shift = NesMario::frame_shift(&f.states[j - 1], &f.states[j]);
                assert_eq!(step_shift(&k.states[j - 1], &k.states[j]), shift);
            }
        }
    }
    // The observation position is where the picture shows Mario: the centre
    // of his red pixels (cap and shirt), over the clearing run's first steps.
    let text = include_str!("data/smb-1-1-clear.txt");
    let mut world = without_sticky(&rom, stage);
    for (i, c) in text.trim().chars().take(120).enumerate() {
        world
            .advance(c.to_digit(10).expect("a digit") as usize)
            .expect("steps");
        if i % 5 != 0 {
            continue;
        }
        let s = world.state().expect("reset").clone();
        let picture = world.render_state(&s);
        let rel = i32::from(s.ram[0x3ad]);
        let red: Vec<(i32, i32)> = picture
            .enumerate_pixels()
            .filter(|&(x, _, p)| {
                p.0[0] > 150 && p.0[1] < 90 && p.0[2] < 60 && (x as i32 - rel).abs() < 24
            })
            .map(|(x, y, _)| (x as i32, y as i32))
            .collect();
        let mid = |v: Vec<i32>| (v.iter().min().expect("red") + v.iter().max().expect("red")) / 2;
        let cx = mid(red.iter().map(|p| p.0).collect()) * 84 / 256;
        let cy = mid(red.iter().map(|p| p.1).collect()) * 84 / 240;
        let (ox, oy) = world.obs_position(&s);
        assert!(
            (ox - cx).abs() <= 2 && (oy - cy).abs() <= 2,
            "step {i}: observation position ({ox}, {oy}), Mario drawn at ({cx}, {cy})"
        );
    }
}

#[test]
fn collect_train_and_eval_run_on_the_real_game() {
    use crate::common;
    let Some((_, rom)) = reference() else {
        return;
    };
    let rom = rom.display().to_string();
    let s = common::Scratch::new("nes-pipeline");
    let config = s.write(
        "tiny.toml",
        "[explore]\ntrajectories = 6\n\n[scorer]\niterations = 4\nbatch = 4\n\n\
         [dynamics]\niterations = 4\nsamples = 200\n\n[bc]\niterations = 4\nsamples = 200\n\n\
         [rudder]\niterations = 4\nbatch = 4\n\n[darla_dae]\niterations = 4\nsamples = 200\n\n[darla_vae]\niterations = 4\n\n[darla_bc]\niterations = 4\n\n[env]\nmax_steps = 40\n\n[plan]\nsamples = 8\nhorizon = 3\n",
    );
    let (data, models, eval) = (s.path("data"), s.path("models"), s.path("eval"));
    let run = |args: &[&str]| {
        let mut a = args.to_vec();
        a.extend(["--env", "nes", "--rom", &rom, "--config", &config]);
        common::sap_ok(&a)
    };
    run(&["collect", "--out", &data]);
    let record = common::json(&format!("{data}/run.json"));
    assert_eq!(record["env"], "nes");
    let m = &record["metrics"];
    assert_eq!(
        (m["trajectories"].as_u64(), m["level"].as_str()),
        (Some(6), Some("smb-1-1"))
    );
    assert!(m["mean_distance"].as_f64() > Some(50.0), "{m}");
    // A 40-step trajectory is ~280 KB of frames as NES steps, far less on disk.
    assert!(m["file_bytes"].as_u64() < Some(200_000), "{m}");
    run(&[
        "train",
        "--data",
        &data,
        "--nets",
        "sap,dynamics,bc",
        "--out",
        &models,
    ]);
    for net in ["sap", "dynamics", "bc"] {
        let c = common::checkpoint(&models, net);
        assert_eq!(
            (c["net"].as_str(), c["env"].as_str()),
            (Some(net), Some("nes"))
        );
        assert_eq!(c["level"], "smb-1-1");
    }
    run(&[
        "eval",
        "--models",
        &models,
        "--level",
        "smb-1-1",
        "--level",
        "smb-2-1",
        "--methods",
        "sap,mbhp,mbhp-perfect,bc,explore",
        "--episodes",
        "2",
        "--out",
        &eval,
    ]);
    let report = common::json(&format!("{eval}/report.json"));
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 10);
    for r in rows {
        assert_eq!(
            (r["env"].as_str(), r["episodes"].as_u64()),
            (Some("nes"), Some(2))
        );
        let split = if r["level"] == "smb-1-1" {
            "train"
        } else {
            "test"
        };
        assert_eq!(r["split"], split, "{r}");
    }
    // Planning with the emulator itself and the rightward prior runs right.
    let mbhp = rows
        .iter()
        .find(|r| r["method"] == "mbhp-perfect" && r["level"] == "smb-2-1")
        .expect("row");
    assert!(mbhp["mean"].as_f64() > Some(100.0), "{mbhp}");
    // The real game's data and models are not the Mario-like world's.
    let e = common::sap_err(&[
        "train",
        "--env",
        "platformer",
        "--data",
        &data,
        "--out",
        &eval,
    ]);
    assert!(e.contains("collected in world `nes`"), "{e}");
    let unused = s.path("unused");
    let e = common::sap_err(&["eval", "--env", "nes", "--rom", &rom, "--out", &unused]);
    assert!(e.contains("give --models"), "{e}");
    let e = common::sap_err(&[
        "eval",
        "--env",
        "nes",
        "--rom",
        &rom,
        "--models",
        &models,
        "--level",
        "mario-2-1",
        "--out",
        &unused,
    ]);
    assert!(e.contains("unknown stage `mario-2-1`"), "{e}");
    // Bad input is refused before the output folder is made.
    assert!(!std::path::Path::new(&unused).exists());
    // The explorer serves the trained networks on the real game; the
    // platformer's shipped ones are refused as another world's.
    let serve = |nets: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_sap"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data", &unused])
            .args(["--rom", &rom, "--nes-models", nets])
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("sap serve starts")
    };
    let mut child = serve(&models);
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().expect("stdout")),
        &mut line,
    )
    .expect("sap serve prints its URL");
    let addr = line
        .trim()
        .trim_start_matches("SAP Explorer at http://")
        .trim_end_matches('/')
        .to_string();
    let worlds = http_get(&addr, "/api/worlds");
    let _ = child.kill();
    let _ = child.wait();
    let worlds: serde_json::Value = serde_json::from_str(&worlds).expect("JSON");
    let nes = worlds
        .as_array()
        .and_then(|w| w.iter().find(|w| w["name"] == "nes"))
        .expect("the real game is served");
    for m in ["sap", "mbhp", "bc", "mbhp-perfect", "explore"] {
        assert!(
            nes["methods"]
                .as_array()
                .is_some_and(|ms| ms.iter().any(|x| x == m)),
            "{m}: {nes}"
        );
    }
    // The platformer's weights, in a folder: networks of another world.
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights/platformer");
    let out = serve(&shipped.to_string_lossy())
        .wait_with_output()
        .expect("exits");
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{e}");
    assert!(e.contains("cannot load the real game's networks"), "{e}");
}

/// The body of `GET path` from a server at `addr` (`host:port`).
fn http_get(addr: &str, path: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("connects");
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .expect("sends");
    let mut answer = String::new();
    s.read_to_string(&mut answer).expect("reads");
    let (head, body) = answer.split_once("\r\n\r\n").expect("an HTTP answer");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    body.to_string()
}

/// The explorer on the real game, through its router: the 32 stages, the
/// start screen's score maps, fixed stages (no uploads, no object grid) and
/// an MPC rollout answered with the picture its own screens make.
#[tokio::test]
async fn the_explorer_plans_on_the_real_game_and_draws_what_it_saw() {
    use crate::explorer::{call, models, raw, unkept};
    use axum::http::StatusCode;
    use sap_server::explorer::nes::NesView;
    use sap_server::explorer::world::Limits;
    use sap_server::explorer::{Explorer, router};
    use serde_json::json;
    let Some((_, path)) = reference() else {
        return;
    };
    let rom = Rom::read(&path).expect("the shipped ROM is Super Mario Bros");
    // Seeded random networks: the API serves what they say, whatever it is.
    use sap_models::platformer::models::{Net, NetCheckpoint, Trained};
    let nets = models();
    let scorer = nets.score(Net::Sap).cloned().expect("a scorer");
    let dynamics = Trained::Dynamics(NetCheckpoint {
        net: "dynamics".into(),
        params: sap_models::platformer::net::DynamicsCnnParams::init(&Default::default(), 5),
        format: scorer.format,
        version: scorer.version,
        env: "nes".into(),
        level: "smb-1-1".into(),
        seed: 5,
        train: json!({}),
        report: json!({}),
    });
    let nets = nets.with(Net::Dynamics, dynamics).expect("dynamics");
    let view = NesView::new(nets, rom).expect("view");
    let app = router(std::sync::Arc::new(Explorer::new(
        vec![std::sync::Arc::new(view)],
        Limits::default(),
    )));

    let (s, worlds) = call(&app, "GET", "/api/worlds", None).await;
    assert_eq!(s, StatusCode::OK);
    let nes = &worlds[0];
    assert_eq!(nes["name"], "nes");
    assert_eq!(nes["uploads"], false);
    assert_eq!(nes["objects"], json!([]));
    assert_eq!(
        nes["methods"],
        json!([
            "sap",
            "sap-perfect",
            "mbhp",
            "mbhp-perfect",
            "oracle",
            "explore"
        ]),
        "the methods of the loaded networks"
    );
    let (_, levels) = call(&app, "GET", "/api/levels?world=nes", None).await;
    let ids: Vec<&str> = levels
        .as_array()
        .expect("a list")
        .iter()
        .map(|l| l["id"].as_str().expect("an id"))
        .collect();
    assert_eq!((ids.len(), ids[0], ids[31]), (32, "smb-1-1", "smb-8-4"));
    assert!(
        levels
            .as_array()
            .expect("list")
            .iter()
            .all(|l| l["source"] == "game")
    );

    // The level's picture is its first screen, and the score maps are of it.
    let (s, png, mime) = raw(&app, "GET", "/api/levels/smb-2-1/png?world=nes", None, "").await;
    assert_eq!((s, mime.as_str()), (StatusCode::OK, "image/png"));
    let first = image::load_from_memory(&png).expect("a PNG").to_rgb8();
    assert_eq!(first.dimensions(), (256, 240));
    let frame = json!({"world": "nes", "level": "smb-1-1", "model": "sap"});
    let (s, map) = call(&app, "POST", "/api/scores/heatmap", Some(frame.clone())).await;
    assert_eq!(s, StatusCode::OK, "{map}");
    assert_eq!(
        (map["width"].as_u64(), map["height"].as_u64()),
        (Some(84), Some(84))
    );
    assert_eq!(map["rect"], json!([0.0, 0.0, 256.0, 240.0]));
    assert_eq!(map["scores"].as_array().map(Vec::len), Some(84 * 84 * 5));
    let mut placed = frame.clone();
    placed["x"] = json!(40);
    placed["y"] = json!(60);
    let (s, regions) = call(&app, "POST", "/api/scores/regions", Some(placed)).await;
    assert_eq!(s, StatusCode::OK, "{regions}");
    assert_eq!(regions["corners"].as_array().map(Vec::len), Some(8));

    // Fixed stages: no uploads, no object grid, no stage 9-1.
    let up = json!({"world": "nes", "name": "x", "text": "----\n####"});
    let (s, err) = call(&app, "POST", "/api/levels", Some(up)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{err}");
    assert!(err["message"].as_str().is_some_and(|m| m.contains("fixed")));
    let grid = "/api/scores/object-grid?world=nes&object=koopa";
    assert_eq!(call(&app, "GET", grid, None).await.0, StatusCode::NOT_FOUND);
    let missing = json!({"world": "nes", "level": "smb-9-1", "method": "explore"});
    let (s, err) = call(&app, "POST", "/api/rollouts", Some(missing)).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{err}");
    let no_net = json!({"world": "nes", "level": "smb-1-1", "method": "bc"});
    let (s, err) = call(&app, "POST", "/api/rollouts", Some(no_net)).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{err}");
    assert_eq!(err["message"], "no trained `bc` network", "{err}");
    // SAP with the learned dynamics, at the paper's 128 x 10: every decision's plans.
    let sap = json!({"world": "nes", "level": "smb-1-1", "method": "sap", "max_steps": 12});
    let (s, answer) = call(&app, "POST", "/api/rollouts", Some(sap)).await;
    assert_eq!(s, StatusCode::OK, "{answer}");
    for step in answer["rollout"]["steps"].as_array().expect("steps") {
        let d = &step["decision"];
        assert_eq!(d["samples"], 128);
        assert_eq!(
            d["candidates"][0]["path"].as_array().map(Vec::len),
            Some(10)
        );
    }
    assert!(answer["rollout"]["picture"]["png"].is_string());

    // MBHP planning with the game itself, its plans and the picture it saw.
    let req = json!({"world": "nes", "level": "smb-1-1", "method": "mbhp-perfect",
        "seed": 3, "max_steps": 40, "samples": 8, "horizon": 3, "candidates": 2});
    let (s, answer) = call(&app, "POST", "/api/rollouts", Some(req.clone())).await;
    assert_eq!(s, StatusCode::OK, "{answer}");
    let r = &answer["rollout"];
    let steps = r["steps"].as_array().expect("steps");
    assert_eq!((steps.len(), r["level"].as_str()), (40, Some("smb-1-1")));
    assert!(
        r["result"].as_f64().is_some_and(|d| d > 150.0),
        "MBHP runs right: {}",
        r["result"]
    );
    let num = |v: &serde_json::Value| v.as_f64().expect("a number");
    for s in steps {
        let (x, camera) = (num(&s["x"]), num(&s["camera"]));
        assert!(
            camera <= x && x <= camera + 256.0,
            "Mario on the screen: {s}"
        );
        let plan = &s["decision"]["candidates"][0];
        assert_eq!(
            plan["actions"][0], s["action"],
            "the chosen plan comes first"
        );
        let first = num(&plan["path"][0][0]);
        assert!(
            (first - x).abs() < 16.0,
            "the plan starts at Mario: {first} vs {x}"
        );
    }
    let picture = &r["picture"];
    let seen = crate::explorer::data_url_picture(&picture["png"]).to_rgb8();
    let last_camera = steps.iter().map(|s| num(&s["camera"])).fold(0.0, f64::max);
    assert_eq!(seen.height(), 240);
    assert_eq!(picture["width"].as_u64(), Some(u64::from(seen.width())));
    // The camera of the state after the last step is in the picture too.
    let seen_right = f64::from(seen.width()) - 256.0;
    assert!(
        last_camera <= seen_right && seen_right <= last_camera + 32.0,
        "the picture spans what the camera saw: {} px for a camera up to {last_camera}",
        seen.width()
    );
    // Its start is the stage's first screen below the status bar, Mario aside.
    let start = image::load_from_memory(
        &raw(&app, "GET", "/api/levels/smb-1-1/png?world=nes", None, "")
            .await
            .1,
    )
    .expect("a PNG")
    .to_rgb8();
    let (mut same, mut all) = (0, 0);
    for y in 32..240 {
        for x in 0..256u32 {
            if (x as i32 - 48).abs() > 16 {
                all += 1;
                same += usize::from(start.get_pixel(x, y) == seen.get_pixel(x, y));
            }
        }
    }
    assert!(
        same * 100 >= all * 97,
        "{same} of {all} pixels as the first screen"
    );
    // What the networks saw at each step: the start's observation first.
    let seen = crate::explorer::observations(r);
    assert_eq!(seen.len(), 41, "the start and a state after each step");
    let stage = Stage::parse("smb-1-1").expect("1-1");
    let exp = sap_models::platformer::config::PlatformerExperiment::default();
    let world =
        sap_models::platformer::collect::nes_world(&exp, &Rom::read(&path).expect("ROM"), stage)
            .expect("boots");
    let start = sap_envs::Env::observe(&world, &world.start_state(3)).data;
    assert_eq!(seen[0], crate::explorer::newest_frame(&start));
    assert_ne!(seen[0], seen[40], "the camera moved on");
    // Each step on the console's own screen of it: the stage where the
    // camera was (the stitched picture's columns there, but for what moved).
    assert_eq!(r["screens"], json!(true), "{}", r["screens"]);
    let id = r["id"].as_str().expect("a kept rollout");
    let mut screens = vec![];
    for k in [0, 39] {
        let path = format!("/api/rollouts/{id}/screens/{k}?world=nes&level=smb-1-1");
        let (s, png, mime) = raw(&app, "GET", &path, None, "").await;
        assert_eq!((s, mime.as_str()), (StatusCode::OK, "image/png"), "{path}");
        screens.push(image::load_from_memory(&png).expect("a PNG").to_rgb8());
    }
    assert_eq!(screens[1].dimensions(), (256, 240));
    assert_ne!(screens[0], screens[1], "the screen moved on");
    let camera = num(&steps[39]["camera"]) as u32;
    let whole = crate::explorer::data_url_picture(&picture["png"]).to_rgb8();
    let (mut same, mut all) = (0, 0);
    for y in 32..240 {
        for x in 0..256u32 {
            if let Some(p) = whole.get_pixel_checked(camera + x, y) {
                all += 1;
                same += usize::from(p == screens[1].get_pixel(x, y));
            }
        }
    }
    assert!(
        same * 100 >= all * 80,
        "step 39's screen is the stage at its camera: {same} of {all} pixels"
    );
    // Any step's frame is scored as the game showed it, at its camera.
    let maps =
        crate::explorer::check_step_scores(&app, ("nes", "smb-1-1", "smb-1-2"), &answer).await;
    assert_ne!(maps[0]["scores"], maps[2]["scores"], "the screen moved on");
    assert!(
        maps[2]["rect"][0].as_f64() > Some(0.0),
        "{}",
        maps[2]["rect"]
    );
    let (_, again) = call(&app, "POST", "/api/rollouts", Some(req)).await;
    assert_eq!(
        unkept(again),
        unkept(answer.clone()),
        "the same seed gives the same rollout and picture"
    );
}

/// `sap serve` with no ROM given finds the one an installed
/// gym-super-mario-bros ships (through `python3` on PATH) and plans on the
/// real game with the shipped real-game networks.
#[test]
fn serve_finds_an_installed_rom_and_plans_with_the_shipped_networks() {
    let Some((python, _)) = reference() else {
        return;
    };
    // A folder whose `python3` is the one that has gym-super-mario-bros.
    let bin = tempfile::tempdir().expect("tempdir");
    let python3 = bin.path().join("python3");
    std::fs::write(
        &python3,
        format!("#!/bin/sh\nexec {} \"$@\"\n", which(&python).display()),
    )
    .expect("write");
    std::fs::set_permissions(
        &python3,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .expect("chmod");
    let path = format!(
        "{}:{}",
        bin.path().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let server = crate::common::Served::start(|c| {
        c.env_remove(sap_envs::nes::ROM_ENV).env("PATH", &path);
    });
    let addr = server
        .url
        .trim_start_matches("http://")
        .trim_end_matches('/');
    let worlds: serde_json::Value =
        serde_json::from_str(&http_get(addr, "/api/worlds")).expect("JSON");
    let nes = worlds
        .as_array()
        .and_then(|w| w.iter().find(|w| w["name"] == "nes"))
        .expect("the real game is served without --rom");
    assert_eq!(nes["models"], serde_json::json!(["sap"]), "{nes}");
    let methods = nes["methods"].as_array().expect("methods");
    assert!(
        ["sap", "mbhp"]
            .iter()
            .all(|m| methods.iter().any(|x| x == m)),
        "{nes}"
    );
    let unavailable = http_get(addr, "/api/worlds/unavailable");
    assert_eq!(unavailable.trim(), "[]");
    // Their model cards: trained on smb-1-1 at the real game's seed study's seed 0.
    let models: serde_json::Value =
        serde_json::from_str(&http_get(addr, "/api/models")).expect("JSON");
    let card = |net: &str| {
        models
            .as_array()
            .and_then(|m| {
                m.iter()
                    .find(|m| m["world"] == "nes" && m["kind"] == "network" && m["name"] == net)
            })
            .map(|m| m["card"].clone())
            .unwrap_or_else(|| panic!("no card for {net}: {models}"))
    };
    for net in ["sap", "dynamics"] {
        let c = card(net);
        assert_eq!(
            (&c["level"], &c["seed"]),
            (&"smb-1-1".into(), &0.into()),
            "{c}"
        );
        assert_eq!(c["data"]["trajectories"], 3000, "{c}");
    }
}

/// `program` as run: a path as given, else the first match on PATH.
fn which(program: &str) -> PathBuf {
    if program.contains('/') {
        return PathBuf::from(program);
    }
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
        .unwrap_or_else(|| panic!("{program} is not on PATH"))
}
