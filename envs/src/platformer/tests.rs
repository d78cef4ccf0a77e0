use super::*;
use crate::level::{self, Format};

/// A canonical layout from rows (top first).
fn layout(rows: &[&str]) -> Level {
    let text = format!("{}\n{}\n", level::CANONICAL_HEADER, rows.join("\n"));
    level::parse(&text, "test", Some(Format::Canonical)).expect("valid test layout")
}

/// 14 rows: sky, the given rows just above the ground, then one ground row (as VGLC).
fn flat(width: usize, above_ground: &[&str]) -> Level {
    let mut rows: Vec<String> = vec!["-".repeat(width); 13 - above_ground.len()];
    rows.extend(above_ground.iter().map(|r| format!("{r:-<width$}")));
    rows.push("X".repeat(width));
    let refs: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
    layout(&refs)
}

/// A alone: jump straight up.
const A: Buttons = Buttons {
    a: true,
    ..Buttons::NONE
};

fn env(level: Level) -> Platformer {
    let config = PlatformerConfig {
        sticky: 0.0,
        ..Default::default()
    };
    Platformer::new(level, config).expect("valid config")
}

/// Runs frames with fixed buttons, returning the world after each.
fn hold(env: &Platformer, world: &mut World, b: Buttons, frames: usize) -> Vec<World> {
    (0..frames)
        .map(|_| {
            env.frame(world, b);
            world.clone()
        })
        .collect()
}

#[test]
fn calibration_matches_the_real_game_within_five_percent() {
    let env = env(flat(120, &[]));
    let right = buttons(1);
    let run = buttons(3);
    for (b, expected) in [
        (right, [47, 68, 95, 121, 147, 173]),
        (run, [51, 87, 132, 177, 222, 267]),
    ] {
        // Straight from the start, as the measurement: standing at x_pos 40.
        let mut w = env.start_state(0).world;
        assert!(w.body.on_ground);
        assert_eq!(w.body.x / SUB, 40);
        assert_eq!(env.y_pos(&w), GROUND_Y_POS);
        let trace = hold(&env, &mut w, b, 90);
        for (k, &want) in expected.iter().enumerate() {
            let got = trace[15 * (k + 1) - 1].body.x / SUB;
            let err = (got - want).abs() as f64 / want as f64;
            assert!(
                err <= 0.05,
                "{b:?} after {} frames: {got} vs {want}",
                15 * (k + 1)
            );
        }
    }
}

#[test]
fn jumps_go_higher_when_a_is_held_longer_and_when_running() {
    let env = env(flat(200, &[]));
    let apex = |pre: Buttons, pre_frames: usize, jump: Buttons, hold_a: usize| {
        let mut w = env.start_state(0).world;
        hold(&env, &mut w, Buttons::NONE, 4);
        hold(&env, &mut w, pre, pre_frames);
        let ground = env.y_pos(&w);
        let mut top = ground;
        for f in 0..80 {
            let b = if f < hold_a {
                jump
            } else {
                Buttons { a: false, ..jump }
            };
            env.frame(&mut w, b);
            top = top.max(env.y_pos(&w));
        }
        top - ground
    };
    let a = A;
    let short = apex(Buttons::NONE, 0, a, 3);
    let full = apex(Buttons::NONE, 0, a, 40);
    let running = apex(buttons(3), 60, buttons(4), 40);
    assert!(short < full, "short {short} vs full {full}");
    assert!((60..=70).contains(&full), "standing full jump {full} px");
    assert!(running > full + 10, "running {running} vs standing {full}");
    // A held on landing does not jump again.
    let mut w = env.start_state(0).world;
    hold(&env, &mut w, a, 120);
    assert!(w.body.on_ground && env.y_pos(&w) == GROUND_Y_POS);
    let trace = hold(&env, &mut w, a, 30);
    assert!(trace.iter().all(|w| env.y_pos(w) == GROUND_Y_POS));
}

#[test]
fn skidding_brakes_harder_than_releasing() {
    let env = env(flat(200, &[]));
    let stop_after = |b: Buttons| {
        let mut w = env.start_state(0).world;
        hold(&env, &mut w, buttons(1), 60);
        let x0 = w.body.x;
        let trace = hold(&env, &mut w, b, 60);
        let frames = trace.iter().position(|w| w.body.vx <= 0).expect("stops");
        (frames, (trace[frames].body.x - x0) / SUB)
    };
    let left = Buttons {
        left: true,
        ..Buttons::NONE
    };
    let (skid_frames, skid_dist) = stop_after(left);
    let (coast_frames, coast_dist) = stop_after(Buttons::NONE);
    assert!(skid_frames < coast_frames && skid_dist < coast_dist);
}

#[test]
fn stomping_a_goomba_kills_it_and_walking_into_one_kills_mario() {
    // Walking into a goomba.
    let env = env(flat(60, &["--------g"]));
    let mut w = env.start_state(0).world;
    hold(&env, &mut w, buttons(1), 200);
    assert_eq!(w.status, Status::Dead);
    // Jumping onto it: the goomba goes, Mario bounces and lives.
    let (w, stomp_frame) = jump_onto_first_enemy(&env);
    assert!(w.entities.is_empty(), "stomped at frame {stomp_frame}");
    assert!(w.body.vy < 0, "bounced up");
    assert_eq!(w.status, Status::Alive);
}

/// Walks right and jumps at the first frame from which the landing is on the
/// enemy ahead; returns the world just after the first enemy is hit from above.
fn jump_onto_first_enemy(env: &Platformer) -> (World, usize) {
    for start in 0..120 {
        let mut w = env.start_state(0).world;
        let before = w.entities[0].kind;
        hold(env, &mut w, buttons(1), start);
        for f in 0..60 {
            env.frame(&mut w, if f < 30 { buttons(2) } else { buttons(1) });
            let changed = w.entities.first().is_none_or(|e| e.kind != before);
            if w.status != Status::Alive {
                break;
            }
            if changed {
                return (w, start + f);
            }
        }
    }
    panic!("no jump lands on the enemy");
}

#[test]
fn a_kicked_shell_kills_a_goomba() {
    // A still shell (a stomped koopa) with a goomba walking towards it.
    let env = env(flat(80, &["----------------g"]));
    let mut w = env.start_state(0).world;
    let goomba = w.entities[0];
    w.entities.push(Entity {
        kind: Kind::Shell,
        x: 10 * TILE * SUB,
        y: 12 * TILE * SUB,
        vx: 0,
        vy: 0,
        winged: false,
        timer: 0,
        home: 0,
        gone: false,
    });
    assert_eq!(goomba.kind, Kind::Goomba);
    let mut kicked = false;
    for _ in 0..400 {
        env.frame(&mut w, buttons(1));
        kicked |= w.entities.iter().any(|e| e.kind == Kind::Shell && e.vx > 0);
        if !w.entities.iter().any(|e| e.kind == Kind::Goomba) {
            break;
        }
    }
    assert!(kicked, "Mario kicked the shell");
    assert!(
        !w.entities.iter().any(|e| e.kind == Kind::Goomba),
        "the shell took the goomba"
    );
}

#[test]
fn stomping_a_koopa_leaves_a_still_shell() {
    let env = env(flat(60, &["----------k"]));
    let (w, _) = jump_onto_first_enemy(&env);
    let shell = w
        .entities
        .iter()
        .find(|e| e.kind == Kind::Shell)
        .expect("a shell");
    assert_eq!(shell.vx, 0);
    assert_eq!(w.status, Status::Alive);
}

#[test]
fn falling_into_a_pit_terminates() {
    let mut l = flat(40, &[]);
    for r in 13..14 {
        for c in 8..11 {
            l.cells[r * l.width + c] = level::Cell::EMPTY;
        }
    }
    let mut e = env(l);
    e.reset(0);
    let mut last = None;
    for _ in 0..200 {
        let o = e.advance(1).expect("alive until the pit");
        last = Some(o);
        if o.done() {
            break;
        }
    }
    let o = last.expect("stepped");
    assert!(o.terminated && !o.truncated);
    assert_eq!(e.state().expect("state").world.status, Status::Dead);
}

#[test]
fn reaching_the_exit_terminates_with_the_flag_and_time_runs_out() {
    let mut e = env(flat(30, &[]));
    e.reset(0);
    let mut steps = 0;
    while !e.advance(3).expect("running").done() {
        steps += 1;
    }
    let s = e.state().expect("state");
    assert_eq!(s.world.status, Status::Flag);
    assert!(steps < 200);
    let mut e = Platformer::new(
        flat(30, &[]),
        PlatformerConfig {
            max_steps: 5,
            ..Default::default()
        },
    )
    .expect("config");
    e.reset(0);
    for _ in 0..4 {
        assert!(!e.advance(0).expect("ok").done());
    }
    let o = e.advance(0).expect("ok");
    assert!(o.truncated && !o.terminated);
}

#[test]
fn bumping_a_question_block_pays_a_coin_and_uses_it() {
    let env = env(flat(40, &["", "", "----?", "", "", ""]));
    let mut w = env.start_state(0).world;
    // Under the block (column 4), jump straight up.
    w.body.x = (4 * TILE) * SUB;
    hold(&env, &mut w, Buttons::NONE, 4);
    hold(&env, &mut w, A, 40);
    assert_eq!(w.coins, 1);
    let row = 7 + 2;
    assert_eq!(env.layout().tile(&w, 4, row), Some(level::Tile::Used));
}

#[test]
fn observations_stack_four_frames_and_follow_the_theme() {
    let mut e = env(flat(60, &["-------g"]));
    let (obs, _) = e.reset(0);
    assert_eq!(obs.shape, vec![4, 84, 84]);
    // After a reset the stack repeats the first frame.
    let n = OBS * OBS;
    assert_eq!(obs.data[..n], obs.data[3 * n..]);
    for _ in 0..3 {
        e.step(3).expect("step");
    }
    let obs = e.step(3).expect("step").observation;
    assert_ne!(obs.data[..n], obs.data[3 * n..], "frames move");
    assert!(obs.data.iter().all(|v| (0.0..=1.0).contains(v)));
    // The agent is drawn where obs_position says: its centre differs from the sky.
    let s = e.state().expect("state").clone();
    let (cx, cy) = e.obs_position(&s.world);
    let newest = &obs.data[3 * n..];
    let sky = newest[0];
    assert_ne!(newest[cy as usize * OBS + cx as usize], sky);
    // Another theme draws the same layout differently.
    let mut castle = flat(60, &["-------g"]);
    castle.theme = level::Theme::Castle;
    let mut c = env(castle);
    let (o2, _) = c.reset(0);
    let (o1, _) = env(flat(60, &["-------g"])).reset(0);
    assert_ne!(o1.data, o2.data);
    // The corners follow the window's own order.
    let b = WINDOW.block as i32;
    for ((dy, dx), (x, y)) in WINDOW
        .offsets()
        .into_iter()
        .zip(RegionLayout::Window.corners(50, 40))
    {
        assert_eq!((x, y), (50 - 18 + (dx + 1) * b, 40 - 18 + (dy + 1) * b));
    }
    // The view is eight 4x12x12 crops of the observation, around the agent.
    assert_eq!(
        e.view_shape(),
        ViewShape {
            regions: 8,
            region_dim: 4 * 144
        }
    );
    let view = e.view(&s);
    // Region 3 is left of the agent: its newest-frame pixel (11, 11) is the one
    // just up-left of the centre block, at (cx - 7, cy - 7).
    let at = |x: i32, y: i32| newest[(y as usize) * OBS + x as usize];
    assert_eq!(view[3 * 576 + 3 * 144 + 11 * 12 + 11], at(cx - 7, cy + 5));
    assert_eq!(
        view[0],
        obs.data[(cy as usize - 18) * OBS + cx as usize - 18]
    );
}

#[test]
fn piranha_plants_rise_unless_the_player_is_next_to_their_pipe() {
    // A plant on a pipe at columns 12-13; the player far away, then close.
    let env = env(flat(
        40,
        &["------------p", "------------<>", "------------[]"],
    ));
    let mut far = env.start_state(0).world;
    let plant = |w: &World| {
        *w.entities
            .iter()
            .find(|e| e.kind == Kind::Piranha)
            .expect("plant")
    };
    let home = plant(&far).y;
    let trace = hold(&env, &mut far, Buttons::NONE, 300);
    let highest = trace.iter().map(|w| plant(w).y).min().expect("frames");
    assert_eq!(highest, home - 24 * SUB, "rises its full height");
    let mut near = env.start_state(0).world;
    near.body.x = (11 * TILE) * SUB; // standing right next to the pipe
    let trace = hold(&env, &mut near, Buttons::NONE, 300);
    assert!(
        trace.iter().all(|w| plant(w).y == home),
        "stays in its pipe"
    );
}

#[test]
fn cannons_fire_bullets_towards_the_player_and_bullets_kill() {
    // A one-tile cannon fires at the height of a standing (small) player.
    let env = env(flat(40, &["------------B"]));
    let mut w = env.start_state(0).world;
    let mut fired = None;
    for _ in 0..400 {
        env.frame(&mut w, Buttons::NONE);
        if let Some(b) = w.entities.iter().find(|e| e.kind == Kind::Bullet) {
            fired = Some(*b);
            break;
        }
    }
    let bullet = fired.expect("the cannon fires within its period");
    assert!(bullet.vx < 0, "towards the player on its left");
    // Standing still in its path, the player is hit.
    hold(&env, &mut w, Buttons::NONE, 200);
    assert_eq!(w.status, Status::Dead);
}

#[test]
fn lifts_carry_the_player() {
    // A horizontal lift over a pit, the player dropped onto it.
    let mut l = flat(40, &["", "", "", "-------=", "", "", ""]);
    for c in 5..20 {
        l.cells[13 * l.width + c] = level::Cell::EMPTY;
    }
    let env = env(l);
    let mut w = env.start_state(0).world;
    let lift = *w.entities.iter().find(|e| e.kind.is_lift()).expect("lift");
    w.body.x = lift.x + 16 * SUB;
    w.body.y = lift.y - 40 * SUB;
    w.body.on_ground = false;
    let trace = hold(&env, &mut w, Buttons::NONE, 120);
    assert!(trace.iter().all(|w| w.status == Status::Alive));
    let xs: Vec<i32> = trace[20..].iter().map(|w| w.body.x / SUB).collect();
    assert!(xs.iter().max() > xs.iter().min(), "moved with the lift");
    assert!(trace[119].riding.is_some());
}

#[test]
fn hidden_blocks_and_springs() {
    // A hidden coin block right above the start: passable, revealed by a head bump.
    let env = env(flat(40, &["", "", "--2", "", "", ""]));
    let mut w = env.start_state(0).world;
    w.body.x = 2 * TILE * SUB;
    assert_eq!(env.layout().tile(&w, 2, 9), Some(level::Tile::HiddenCoin));
    hold(&env, &mut w, A, 40);
    assert_eq!(env.layout().tile(&w, 2, 9), Some(level::Tile::Used));
    assert_eq!(w.coins, 1);
    // A spring throws the player far higher than a jump.
    let env = env_spring();
    let mut w = env.start_state(0).world;
    // Dropped onto the spring (rows 11-12 at column 5).
    (w.body.x, w.body.y, w.body.on_ground) = (5 * TILE * SUB, 9 * TILE * SUB, false);
    let trace = hold(&env, &mut w, A, 120);
    let top = trace.iter().map(|w| env.y_pos(w)).max().expect("frames");
    assert!(
        top > GROUND_Y_POS + 120,
        "spring launch reached y_pos {top}"
    );
}

fn env_spring() -> Platformer {
    env(flat(40, &["-----J", "-----j"]))
}

#[test]
fn random_layouts_and_actions_never_panic() {
    use rand::Rng as _;
    let glyphs: Vec<char> = "----------XX#S?@o2!%|<>[](){}BbJjgGkKrRyYhlpP=I"
        .chars()
        .collect();
    let mut rng = crate::seed::rng(11);
    let mut played = 0;
    for case in 0..300 {
        let (w, h) = (rng.random_range(1..40), rng.random_range(2..20));
        let mut rows: Vec<String> = (0..h - 1)
            .map(|_| {
                (0..w)
                    .map(|_| glyphs[rng.random_range(0..glyphs.len())])
                    .collect()
            })
            .collect();
        rows.push("X".repeat(w));
        let refs: Vec<&str> = rows.iter().map(String::as_str).collect();
        let text = format!("{}\n{}\n", level::CANONICAL_HEADER, refs.join("\n"));
        let Ok(l) = level::parse(&text, "fuzz", None) else {
            continue;
        };
        let mut e = env(l);
        e.reset(case);
        for _ in 0..300 {
            match e.step(rng.random_range(0..5)) {
                Ok(s) if s.terminated || s.truncated => break,
                Ok(_) => {}
                Err(err) => panic!("case {case}: {err}"),
            }
        }
        let s = e.state().expect("state").clone();
        assert_eq!(
            e.render_level(&s).height() as usize,
            e.layout().level.height * 16
        );
        assert_eq!(e.view(&s).len(), 8 * 576);
        played += 1;
    }
    assert!(played > 100, "only {played} layouts parsed");
}

#[test]
fn foreign_states_are_refused_or_drawn_but_never_panic() {
    let mut e = env(flat(40, &["-------="]));
    e.reset(0);
    let mut s = e.state().expect("state").clone();
    s.world.riding = Some(99);
    assert!(e.set_state(&s).is_err());
    s.trail = vec![Snapshot::default(); 12];
    s.trail[0].changes = 1_000;
    assert!(e.set_state(&s).is_err());
    // Observing and stepping the world directly still works.
    assert_eq!(e.observe(&s).data.len(), 4 * OBS * OBS);
    let mut w = s.world.clone();
    for _ in 0..10 {
        e.frame(&mut w, buttons(1));
    }
}

#[test]
fn sub_regions_at_the_frame_edge_read_zeros_outside_it() {
    // An observation whose every pixel says where it is (never 0 inside).
    let obs: Vec<f32> = (0..STACK * OBS * OBS).map(|i| 1.0 + i as f32).collect();
    let value = |c: usize, x: i32, y: i32| obs[c * OBS * OBS + y as usize * OBS + x as usize];
    for (cx, cy) in [(0, 0), (3, 80), (83, 41), (90, -5)] {
        let mut view = vec![-1.0; 8 * REGION_DIM];
        cut_view(&obs, cx, cy, &mut view);
        for (r, (x0, y0)) in RegionLayout::Window.corners(cx, cy).into_iter().enumerate() {
            for c in 0..STACK {
                for dy in 0..12 {
                    for dx in 0..12 {
                        let (x, y) = (x0 + dx, y0 + dy);
                        let got = view[r * REGION_DIM + c * 144 + dy as usize * 12 + dx as usize];
                        let inside = (0..OBS as i32).contains(&x) && (0..OBS as i32).contains(&y);
                        let want = if inside { value(c, x, y) } else { 0.0 };
                        assert_eq!(got, want, "agent ({cx},{cy}) region {r} pixel ({x},{y})");
                    }
                }
            }
        }
    }
}

#[test]
fn level_scenes_show_the_level_at_any_camera_without_the_player() {
    let e = env(flat(60, &["", "", "------g---------?"]));
    let start = e.start_state(0);
    // At the start's camera: the start's scene, without the player.
    let (obs, camera) = e.level_scene(start.world.camera);
    assert_eq!(camera, start.world.camera);
    let mut world = start.world.clone();
    assert_eq!(obs.shape, vec![STACK, OBS, OBS]);
    let scene = e.scene_observation(&start.world);
    let (px, py) = e.obs_position(&start.world);
    let at = |o: &Observation, x: i32, y: i32| o.data[y as usize * OBS + x as usize];
    assert_eq!(at(&obs, px, py), at(&scene, px, py), "no player drawn");
    // Cameras are clamped to the level, and a scrolled scene shows other tiles.
    assert_eq!(e.level_scene(-100).1, 0);
    assert_eq!(e.level_scene(1 << 20).1, e.max_camera());
    assert_eq!(e.max_camera(), 60 * TILE - SCREEN_W);
    assert_ne!(
        e.level_scene(0).0.data,
        e.level_scene(e.max_camera()).0.data
    );
    // level_point inverts obs_point.
    world.camera = 200;
    for (x, y) in [(0, 0), (41, 63), (83, 83)] {
        let (lx, ly) = e.level_point(200, x as f32, y as f32);
        assert_eq!(e.obs_point(&world, lx as i32, ly as i32), (x, y));
    }
}

#[test]
fn the_authors_canvas_overlaps_its_blocks_and_reaches_into_the_centre() {
    let (cx, cy) = (40, 50);
    let canvas = RegionLayout::Canvas.corners(cx, cy);
    // Top-left block at the canvas corner, 30x30 around the agent.
    assert_eq!(canvas[0], (cx - 15, cy - 15));
    assert_eq!(canvas[7], (cx - 15 + 18, cy - 15 + 18));
    // Horizontal neighbours start 9 pixels apart: 3 pixels overlap.
    assert_eq!(canvas[1].0 - canvas[0].0, 9);
    assert_eq!(canvas[2].0 - canvas[1].0, 9);
    // The left block covers the agent's own column minus 3 (the paper's
    // window leaves a 12x12 hole: its left block ends 6 pixels short).
    let left_end = |c: [(i32, i32); 8]| c[3].0 + 12;
    assert_eq!(left_end(canvas), cx - 3);
    assert_eq!(left_end(RegionLayout::Window.corners(cx, cy)), cx - 6);
    assert_eq!(RegionLayout::default(), RegionLayout::Window);
    // cut_regions crops at the layout's corners.
    let obs: Vec<f32> = (0..STACK * OBS * OBS).map(|i| i as f32).collect();
    let mut view = vec![0.0; 8 * REGION_DIM];
    cut_regions(&obs, RegionLayout::Canvas, cx, cy, &mut view);
    for (r, (x0, y0)) in canvas.into_iter().enumerate() {
        let mut want = vec![0.0; REGION_DIM];
        crop(&obs, x0, y0, 12, &mut want);
        assert_eq!(
            view[r * REGION_DIM..(r + 1) * REGION_DIM],
            want[..],
            "region {r}"
        );
    }
}

#[test]
fn newest_frames_copy_the_last_frame_into_every_channel() {
    let plane = OBS * OBS;
    let obs: Vec<f32> = (0..STACK * plane).map(|i| (i / plane) as f32).collect();
    let mut stack = obs.clone();
    Frames::Stack.apply(&mut stack);
    assert_eq!(stack, obs);
    let mut newest = obs.clone();
    Frames::Newest.apply(&mut newest);
    assert!(newest.iter().all(|&v| v == (STACK - 1) as f32));
}
