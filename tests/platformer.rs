//! The Mario-like world end to end: real layouts, the planner with the true
//! model, and the `sap play` / `sap collect` commands.

use crate::common;
use sap_envs::Env;
use sap_envs::level;
use sap_envs::platformer::{Platformer, PlatformerConfig, Status};
use sap_envs::seed;
use sap_models::plan::{self, EnvDynamics, PlannerConfig, TrueReward};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A layout by absolute path, or a shipped one by name.
fn load(rel: &str) -> level::Level {
    if !Path::new(rel).is_absolute() {
        return sap_datasets::levels::shipped(rel).expect("a shipped level");
    }
    let text = std::fs::read_to_string(rel).expect("level file is present");
    level::parse(&text, rel, None).expect("valid layout")
}

/// MPC with the world itself and its distance reward, the paper's planner
/// settings (128 sequences, horizon 10, discount 0.95), no sticky actions.
fn plan_through(rel: &str, seed_: u64) -> (Status, i32, usize) {
    let config = PlatformerConfig {
        sticky: 0.0,
        ..Default::default()
    };
    let mut env = Platformer::new(load(rel), config.clone()).expect("config");
    let layout = Arc::clone(env.layout());
    let model = || Platformer::with_layout(Arc::clone(&layout), config.clone());
    let mut dynamics = EnvDynamics::new(model());
    let mut scorer = TrueReward::new(model());
    let planner = PlannerConfig {
        horizon: 10,
        samples: 128,
        discount: 0.95,
        survival_value: 0.0,
        repeat: 0.0,
        discount_over: Default::default(),
    };
    let mut rng = seed::rng(seed_);
    env.reset(seed_);
    let mut steps = 0;
    loop {
        let state = env.state().expect("reset").clone();
        let p = plan::plan(&planner, 5, &mut scorer, &mut dynamics, &state, &mut rng);
        steps += 1;
        if env.advance(p.action).expect("alive").done() {
            break;
        }
    }
    let s = env.state().expect("state");
    (s.world.status, Platformer::x_pos(s), steps)
}

#[test]
fn planner_with_the_true_model_completes_vglc_1_1() {
    let (status, x, steps) = plan_through("mario-1-1", 0);
    assert_eq!(
        status,
        Status::Flag,
        "stopped at x_pos {x} after {steps} steps"
    );
}

pub fn shipped_level(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../datasets/levels")
        .join(name)
}

#[test]
fn shipped_levels_have_three_themes_reachable_exits_and_are_plannable() {
    use sap_envs::platformer::{Layout, reach};
    let mut themes = vec![];
    for name in ["train.txt", "caves.txt", "keep.txt"] {
        let path = shipped_level(name);
        let text = std::fs::read_to_string(&path).expect("shipped level");
        let level = level::parse(&text, name, None).expect("valid");
        themes.push(level.theme);
        let config = PlatformerConfig {
            sticky: 0.0,
            ..Default::default()
        };
        let r = reach::exit_reachable(&Layout::new(level), &config, 200_000);
        assert!(r.reachable, "{name}: best x {}", r.best_x);
        // Random shooting with a 10-step horizon sometimes jumps too late;
        // most seeds must get through.
        let runs: Vec<_> = (1..=3)
            .map(|s| plan_through(path.to_str().expect("utf-8 path"), s))
            .collect();
        let flags = runs.iter().filter(|r| r.0 == Status::Flag).count();
        assert!(flags >= 2, "{name}: {runs:?}");
    }
    themes.dedup();
    assert_eq!(themes.len(), 3, "{themes:?}");
}

/// `sap play` output as (frame, x_pos, y_pos, status) per line.
fn play(level: &Path, actions: &str) -> Vec<(u64, i64, i64, String)> {
    let out = common::sap_ok(&[
        "play",
        "--env",
        "platformer",
        "--level",
        level.to_str().expect("utf-8"),
        "--actions",
        actions,
    ]);
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("one JSON object per line");
            let i = |k: &str| v[k].as_i64().unwrap_or_else(|| panic!("{k} in {l}"));
            (
                i("frame") as u64,
                i("x_pos"),
                i("y_pos"),
                v["status"].as_str().expect("status").to_string(),
            )
        })
        .collect()
}

#[test]
fn play_reproduces_the_real_game_calibration_on_world_1_1() {
    // By name: the shipped VGLC copy.
    let level = Path::new("mario-1-1");
    for (actions, expected) in [
        ("1x90", [47, 68, 95, 121, 147, 173]),
        ("3x90", [51, 87, 132, 177, 222, 267]),
    ] {
        let lines = play(level, actions);
        assert_eq!(lines.len(), 90);
        assert!(
            lines.iter().all(|l| l.2 == 79 && l.3 == "alive"),
            "flat ground at y_pos 79"
        );
        for (k, want) in expected.into_iter().enumerate() {
            let (frame, x, _, _) = &lines[15 * (k + 1) - 1];
            assert_eq!(*frame, 15 * (k as u64 + 1));
            assert!(
                (x - want).abs() * 20 <= want,
                "{actions}: frame {frame}: {x} vs {want}"
            );
        }
    }
    // The same level in the Mario-AI legend (which marks its start a tile
    // further right) moves the same from its start, at the same height.
    let moved = |lines: Vec<(u64, i64, i64, String)>| -> Vec<(i64, i64)> {
        let x0 = lines[0].1;
        lines.iter().map(|l| (l.1 - x0, l.2)).collect()
    };
    if let Some(files) = sap_datasets::levels::mario_ai_framework_files() {
        let ai = play(&files[0], "1x90");
        assert_eq!(moved(ai), moved(play(level, "1x90")));
    }
}

#[test]
fn play_stops_at_death_and_at_the_flag() {
    // Running right into the first goomba.
    let lines = play(Path::new("mario-1-1"), "3x2000");
    let last = lines.last().expect("lines");
    assert_eq!(last.3, "dead");
    assert!(lines.len() < 2000);
    // A flat strip ends at its exit.
    let s = common::Scratch::new("play-flag");
    let flat = s.write(
        "flat.txt",
        &format!("{}\n{}\n", "-".repeat(30), "X".repeat(30)),
    );
    let lines = play(Path::new(&flat), "3x600");
    assert_eq!(lines.last().expect("lines").3, "flag");
}

#[test]
fn play_and_collect_refuse_bad_input_with_one_line() {
    let s = common::Scratch::new("play-bad");
    let ragged = s.write("ragged.txt", "----\n---\nXXXX\n");
    let e = common::sap_err(&["play", "--level", &ragged, "--actions", "1x5"]);
    assert!(e.contains("ragged.txt:2:4: ragged row"), "{e}");
    let level = shipped_level("train.txt");
    let level = level.to_str().expect("utf-8");
    for (actions, want) in [
        ("7x3", "action 7 is not one of 0..=4"),
        ("1x", "expected ACTION or ACTIONxFRAMES"),
        ("1x99999999", "more than 1000000 frames"),
    ] {
        let e = common::sap_err(&["play", "--level", level, "--actions", actions]);
        assert!(e.contains(want), "{actions}: {e}");
    }
    let e = common::sap_err(&[
        "play",
        "--env",
        "gridworld",
        "--level",
        level,
        "--actions",
        "1",
    ]);
    assert!(e.contains("--env platformer"), "{e}");
    let out = s.path("out");
    let e = common::sap_err(&[
        "collect",
        "--env",
        "platformer",
        "--level",
        &ragged,
        "--out",
        &out,
    ]);
    assert!(e.contains("ragged row"), "{e}");
    let e = common::sap_err(&["collect", "--level", level, "--out", &out]);
    assert!(e.contains("--level is for the platformer"), "{e}");
    let e = common::sap_err(&[
        "train",
        "--env",
        "platformer",
        "--data",
        &out,
        "--out",
        &out,
    ]);
    assert!(e.contains("out: No such file"), "{e}");
    assert_eq!(e.matches("No such file").count(), 1, "said once: {e}");
}

#[test]
fn train_then_eval_writes_checkpoints_and_a_distance_report() {
    let s = common::Scratch::new("train-eval-platformer");
    let config = s.write(
        "tiny.toml",
        "[explore]\ntrajectories = 16\n\n[scorer]\niterations = 4\nbatch = 4\n\n\
         [dynamics]\niterations = 4\nsamples = 300\n\n[bc]\niterations = 4\nsamples = 300\n\n\
         [rudder]\niterations = 4\nbatch = 4\n\n[darla_dae]\niterations = 4\nsamples = 200\n\n[darla_vae]\niterations = 4\n\n[darla_bc]\niterations = 4\n\n[env]\nmax_steps = 60\n\n\
         [probe]\nepisodes = 1\nstates_per_episode = 3\n",
    );
    let (data, models, eval) = (s.path("data"), s.path("models"), s.path("eval"));
    let run = |args: &[&str]| {
        let mut a = args.to_vec();
        a.extend(["--env", "platformer", "--config", &config]);
        common::sap_ok(&a)
    };
    run(&["collect", "--out", &data]);
    run(&[
        "train",
        "--data",
        &data,
        "--nets",
        "sap,sap-nospatial,dynamics,bc,rudder,darla,sap-ensemble",
        "--out",
        &models,
    ]);
    let nets = [
        "sap",
        "sap-nospatial",
        "dynamics",
        "bc",
        "rudder",
        "darla",
        "sap-ensemble",
    ];
    // Learning curves as they came: every network's log points, in order, to its total.
    let curves = std::fs::read_to_string(format!("{models}/curves.jsonl")).expect("curves");
    let points: Vec<serde_json::Value> = curves
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    for net in nets {
        let its: Vec<u64> = points
            .iter()
            .filter(|p| p["net"] == net)
            .map(|p| p["iteration"].as_u64().expect("iteration"))
            .collect();
        let total = points.iter().find(|p| p["net"] == net).expect(net)["total"].clone();
        assert!(its.windows(2).all(|w| w[0] < w[1]), "{net}: {its:?}");
        assert_eq!(its.last().copied(), total.as_u64(), "{net}");
    }
    for net in nets {
        let c = common::checkpoint(&models, net);
        assert_eq!(c["net"], net);
        assert_eq!(c["level"], "train");
    }
    let record = common::json(&format!("{models}/run.json"));
    assert_eq!(record["command"], "train");
    assert_eq!(
        common::json(&format!("{models}/exploration.json"))["level"],
        "train"
    );
    assert!(record["metrics"]["dynamics"]["holdout"]["shift_rmse_px"].is_number());
    let members = record["metrics"]["sap-ensemble"]
        .as_array()
        .expect("one per member");
    assert_eq!(members.len(), 2);
    assert!(members.iter().all(|m| m["fit_rmse"].is_number()));
    let level = shipped_level("caves.txt");
    run(&[
        "eval",
        "--models",
        &models,
        "--level",
        level.to_str().expect("utf-8"),
        "--methods",
        "sap,mbhp,sap-perfect-h4,bc,rudder,darla,explore,sap-ensemble",
        "--episodes",
        "2",
        "--out",
        &eval,
    ]);
    let report = common::json(&format!("{eval}/report.json"));
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 8);
    for r in rows {
        assert_eq!(r["env"], "platformer");
        assert_eq!(r["level"], "caves");
        assert_eq!(r["split"], "test");
        assert_eq!(r["metric"], "distance");
        assert_eq!(r["episodes"], 2);
    }
    let md = std::fs::read_to_string(format!("{eval}/report.md")).expect("report.md");
    assert!(md.contains("sap-perfect-h4"), "{md}");
    // DARLA's reconstructions: per level a row of 6 frames x (input, DAE, VAE).
    let rec = s.path("rec");
    let caves = level.to_str().expect("utf-8");
    run(&[
        "reconstruct",
        "--models",
        &models,
        "--level",
        "train",
        "--level",
        caves,
        "--out",
        &rec,
    ]);
    let png = image::open(format!("{rec}/reconstructions.png")).expect("a PNG");
    assert_eq!((png.width(), png.height()), (6 * 3 * 108, 2 * 108));
    let errors = common::json(&format!("{rec}/reconstructions.json"));
    for l in ["train", "caves"] {
        let e = &errors[l];
        assert!(e["frames"].as_u64() > Some(10), "{errors}");
        for k in ["dae_pixel_mse", "vae_pixel_mse"] {
            assert!(
                (0.0..1.0).contains(&e[k].as_f64().expect("mse")),
                "{errors}"
            );
        }
    }
    let e = common::sap_err(&["reconstruct", "--models", &models, "--out", &rec]);
    assert!(e.contains("use --env platformer"), "{e}");
    // Score probes: every probed state, and per probe a report the seeds
    // report and the explorer read, with the training level its own split.
    let probed = s.path("probe");
    let probe = |out: &str, methods: &str| {
        vec![
            "probe",
            "--models",
            &models,
            "--level",
            "train",
            "--level",
            caves,
            "--methods",
            methods,
            "--out",
            out,
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    let args = probe(&probed, "sap,sap-nospatial,bc,mbhp,sap-ensemble");
    run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let details = common::json(&format!("{probed}/probe.json"));
    let levels = details["levels"].as_array().expect("levels");
    assert_eq!(levels.len(), 2);
    for l in levels {
        let states = l["states"].as_array().expect("states");
        assert_eq!(states.len(), 2 * 3, "visitors x episodes x states: {l}");
        for st in states {
            assert_eq!(st["outcomes"].as_array().map(Vec::len), Some(5));
            assert_eq!(st["scores"]["bc"].as_array().map(Vec::len), Some(5));
            assert_eq!(
                st["scores"]["sap-ensemble"].as_array().map(Vec::len),
                Some(5)
            );
        }
    }
    // The reports again from probe.json alone: the same bytes, a lost one back.
    let death = std::fs::read(format!("{probed}/death/report.json")).expect("death");
    std::fs::remove_dir_all(format!("{probed}/death-moving")).expect("a moving-only report");
    common::sap_ok(&["report", "probe", &probed]);
    assert_eq!(
        std::fs::read(format!("{probed}/death/report.json")).expect("death"),
        death
    );
    let e = common::sap_err(&["report", "probe", &models]);
    assert!(
        e.contains("no probe.json (not a finished `sap probe` run)"),
        "{e}"
    );
    let cut = s.path("probe-cut");
    std::fs::create_dir_all(&cut).expect("dir");
    for f in ["run.json", "config.toml"] {
        std::fs::copy(format!("{probed}/{f}"), format!("{cut}/{f}")).expect("copy");
    }
    let mut d = details.clone();
    d["levels"][0]["states"][0]["scores"]["sap"] = serde_json::json!([1.0, 2.0]);
    std::fs::write(format!("{cut}/probe.json"), d.to_string()).expect("write");
    let e = common::sap_err(&["report", "probe", &cut]);
    assert!(e.contains("`sap` scores 2 actions of 5"), "{e}");
    for p in ["death", "progress", "death-moving"] {
        let r = common::json(&format!("{probed}/{p}/report.json"));
        for row in r["rows"].as_array().expect("rows") {
            assert_eq!(row["metric"], format!("{p}-probe accuracy"));
            let m = row["mean"].as_f64().unwrap_or(0.5);
            assert!((0.0..=1.0).contains(&m), "{row}");
        }
        assert_eq!(common::row(&r, "mbhp", "train")["split"], "train");
        assert_eq!(common::row(&r, "sap", "caves")["split"], "test");
    }
    let args = probe(&s.path("probe-bad"), "oracle");
    let mut a: Vec<&str> = args.iter().map(String::as_str).collect();
    a.extend(["--env", "platformer", "--config", &config]);
    let e = common::sap_err(&a);
    assert!(e.contains("`oracle` has no one-step score"), "{e}");
    // Privileged BC: near-optimal data from the oracle, its own network in
    // its own folder, evaluated beside the first folder's.
    let (pdata, pmodels, peval) = (s.path("pdata"), s.path("pmodels"), s.path("peval"));
    run(&["collect", "--policy", "privileged", "--out", &pdata]);
    let collected = common::json(&format!("{pdata}/run.json"));
    let explored = common::json(&format!("{data}/run.json"));
    let mean = |r: &serde_json::Value| r["metrics"]["mean_distance"].as_f64().expect("mean");
    assert!(
        mean(&collected) > mean(&explored),
        "{collected} vs {explored}"
    );
    run(&["train", "--data", &pdata, "--out", &pmodels]);
    assert_eq!(
        common::checkpoint(&pmodels, "bc-privileged")["net"],
        "bc-privileged"
    );
    assert!(!Path::new(&format!("{pmodels}/exploration.json")).exists());
    run(&[
        "eval",
        "--models",
        &models,
        "--models",
        &pmodels,
        "--level",
        level.to_str().expect("utf-8"),
        "--methods",
        "bc,bc-privileged,oracle",
        "--episodes",
        "2",
        "--out",
        &peval,
    ]);
    let report = common::json(&format!("{peval}/report.json"));
    let methods: Vec<&str> = report["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .filter_map(|r| r["method"].as_str())
        .collect();
    assert_eq!(methods, ["bc", "bc-privileged", "oracle"]);
    let e = common::sap_err(&[
        "eval",
        "--env",
        "platformer",
        "--models",
        &models,
        "--models",
        &models,
        "--out",
        &peval,
    ]);
    assert!(e.contains("both hold"), "{e}");
    let e = common::sap_err(&[
        "collect",
        "--env",
        "gridworld",
        "--policy",
        "privileged",
        "--out",
        &peval,
    ]);
    assert!(e.contains("for the platformer"), "{e}");
    // A models folder without the requested network, and unknown methods, are clear errors.
    let e = common::sap_err(&[
        "eval",
        "--env",
        "platformer",
        "--models",
        &data,
        "--out",
        &eval,
    ]);
    assert!(e.contains("no platformer checkpoints"), "{e}");
    let e = common::sap_err(&[
        "eval",
        "--env",
        "platformer",
        "--models",
        &models,
        "--methods",
        "magic",
        "--out",
        &eval,
    ]);
    assert!(e.contains("unknown method `magic`"), "{e}");
    let e = common::sap_err(&[
        "train",
        "--env",
        "platformer",
        "--data",
        &data,
        "--nets",
        "sap,nope",
        "--out",
        &eval,
    ]);
    assert!(e.contains("unknown network `nope`"), "{e}");
}

#[test]
fn collect_writes_seeded_trajectories_with_a_run_record() {
    let s = common::Scratch::new("collect-platformer");
    let config = s.write("tiny.toml", "[explore]\ntrajectories = 12\n");
    let run = |dir: &str, seed: &str| {
        let out = s.path(dir);
        common::sap_ok(&[
            "collect",
            "--env",
            "platformer",
            "--config",
            &config,
            "--seed",
            seed,
            "--out",
            &out,
        ]);
        out
    };
    let (a, b, c) = (run("a", "3"), run("b", "3"), run("c", "4"));
    let bytes = |d: &str| std::fs::read(Path::new(d).join("trajectories.sapt")).expect("data");
    assert_eq!(bytes(&a), bytes(&b), "same seed, same file");
    assert_ne!(bytes(&a), bytes(&c));
    let record = common::json(&format!("{a}/run.json"));
    assert_eq!(record["env"], "platformer");
    assert_eq!(record["metrics"]["trajectories"], 12);
    assert_eq!(record["metrics"]["level"], "train");
    let dead = record["metrics"]["deaths"].as_u64().expect("deaths");
    assert!(dead > 0 && dead <= 12);
    assert!(common::f(&record["metrics"], "mean_distance") > 100.0);
    assert!(Path::new(&a).join("config.toml").exists());
}

/// The shipped scorer's object grid: with the action `right`, the agent just
/// left of a goomba scores lowest of the 8 positions, and just below a koopa
/// (the paper's Fig. 3 has it just left of the koopa: the shipped seed does
/// not, 3 of the seed study's 5 do; docs/results.md, "The object grid").
#[test]
fn shipped_scorer_object_grid_is_the_documented_one() {
    use sap_models::platformer::models::{Models, Net};
    use sap_models::platformer::visual::{AROUND, Object, ObjectGrid};
    let models = Models::load(
        &sap_models::weights::WeightSource::Shipped("platformer"),
        sap_models::platformer::ENV,
    )
    .expect("shipped weights");
    let sap = models.score(Net::Sap).expect("shipped scorer");
    let right = 1;
    for (object, lowest) in [(Object::Goomba, (-1, 0)), (Object::Koopa, (0, 1))] {
        let grid = ObjectGrid::new(&sap.params, object).expect("grid");
        assert_eq!(
            AROUND[grid.lowest(right)],
            lowest,
            "{object:?}: right scores {:?}",
            grid.scores[right]
        );
    }
}

/// `--config paper --config FILE` layers the shipped preset and a file, and a
/// folder named like the preset (a run's, say) does not hide it.
#[test]
fn configs_layer_from_the_command_line_past_a_folder_named_paper() {
    let s = common::Scratch::new("preset-folder");
    std::fs::create_dir_all(s.path("paper")).expect("folder");
    let tiny = s.write("tiny.toml", "[explore]\ntrajectories = 4\n");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sap"))
        .args(["collect", "--env", "platformer", "--config", "paper"])
        .args(["--config", &tiny, "--out", &s.path("data")])
        .current_dir(s.path(""))
        .env("RUST_LOG", "warn")
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let record = common::json(&s.path("data/run.json"));
    assert_eq!(record["metrics"]["trajectories"], 4, "the file's field");
    let explore = &record["config"]["explore"];
    assert_eq!(
        (
            common::f(explore, "epsilon_high"),
            common::f(explore, "epsilon_low")
        ),
        (0.4, 0.2),
        "the preset's fields"
    );
}

/// `sap rl` trains PPO with RND in the training level; its agent collects
/// (`--policy rnd`, seeded) and is evaluated zero-shot as `ppo-rnd`.
#[test]
fn rl_trains_an_agent_that_collects_and_is_evaluated() {
    let s = common::Scratch::new("rl-platformer");
    let config = s.write(
        "tiny.toml",
        "[ppo]\nsteps = 512\nenvs = 4\nrollout = 64\nfeatures = 16\nhidden = 16\n\
         norm_init_steps = 64\nlog_every = 1\n\n[explore]\ntrajectories = 6\n\n\
         [env]\nmax_steps = 60\n",
    );
    let run = |args: &[&str]| {
        let mut a = args.to_vec();
        a.extend(["--env", "platformer", "--config", &config]);
        common::sap_ok(&a)
    };
    let rl = s.path("rl");
    run(&["rl", "--out", &rl]);
    let c = common::checkpoint(&rl, "ppo-rnd");
    assert_eq!(
        (c["net"].as_str(), c["level"].as_str()),
        (Some("ppo-rnd"), Some("train"))
    );
    assert_eq!(c["report"]["steps"], 512);
    assert_eq!(c["report"]["updates"], 2);
    let record = common::json(&format!("{rl}/run.json"));
    assert_eq!(record["command"], "rl");
    assert_eq!(record["metrics"]["last"]["steps"], 512);
    assert!(
        common::f(&record["metrics"]["last"], "intrinsic") > 0.0,
        "{record}"
    );

    let collect = |dir: &str| {
        let out = s.path(dir);
        run(&["collect", "--policy", "rnd", "--models", &rl, "--out", &out]);
        std::fs::read(Path::new(&out).join("trajectories.sapt")).expect("data")
    };
    assert_eq!(collect("a"), collect("b"), "same seed, same file");
    let record = common::json(&format!("{}/run.json", s.path("a")));
    assert_eq!(record["metrics"]["trajectories"], 6);
    assert!(
        common::f(&record["metrics"], "mean_distance") > 0.0,
        "{record}"
    );

    let eval = s.path("eval");
    run(&[
        "eval",
        "--models",
        &rl,
        "--level",
        "train",
        "--methods",
        "ppo-rnd",
        "--episodes",
        "2",
        "--out",
        &eval,
    ]);
    let report = common::json(&format!("{eval}/report.json"));
    assert_eq!(report["rows"][0]["method"], "ppo-rnd");
    assert_eq!(report["rows"][0]["split"], "train");

    let refused = |args: &[&str], says: &str| {
        let e = common::sap_err(args);
        assert!(e.contains(says), "{args:?}: {e}");
    };
    let out = s.path("refused");
    refused(
        &[
            "collect",
            "--env",
            "platformer",
            "--policy",
            "rnd",
            "--out",
            &out,
        ],
        "--policy rnd needs --models",
    );
    refused(
        &[
            "collect",
            "--env",
            "platformer",
            "--models",
            &rl,
            "--out",
            &out,
        ],
        "--models is for --policy rnd",
    );
    refused(
        &[
            "collect",
            "--env",
            "platformer",
            "--policy",
            "rnd",
            "--models",
            &eval,
            "--out",
            &out,
        ],
        "no platformer checkpoints",
    );
    refused(
        &[
            "collect",
            "--env",
            "platformer",
            "--level",
            "mario-2-1",
            "--policy",
            "rnd",
            "--models",
            &rl,
            "--out",
            &out,
        ],
        "the agent was trained in `train`",
    );
    refused(
        &["rl", "--env", "gridworld", "--out", &out],
        "--env platformer",
    );
    refused(
        &[
            "rl",
            "--env",
            "platformer",
            "--config",
            &s.write("bad.toml", "[ppo]\nenvs = 0\n"),
            "--out",
            &out,
        ],
        "envs = 0",
    );
    assert!(
        !Path::new(&out).exists(),
        "a refused command writes nothing"
    );
}
