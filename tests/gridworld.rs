//! The gridworld end to end: collect, train, eval through the real binary.

use crate::common::{Scratch, checkpoint, f, json, row, sap_ok};

/// A tiny config: real code paths, seconds of work.
const TINY: &str = r#"
[explore]
trajectories = 200
[scorer]
iterations = 300
lr_decay_at = 200
[eval]
test_layouts = 2
episodes = 3
methods = ["sap", "sap-nospatial", "random", "oracle", "explore"]
"#;

#[test]
fn tiny_pipeline_writes_every_output_and_repeats_under_the_same_seed() {
    let s = Scratch::new("tiny");
    let cfg = s.write("tiny.toml", TINY);
    for run in ["a", "b"] {
        sap_ok(&[
            "collect",
            "--env",
            "gridworld",
            "--config",
            &cfg,
            "--seed",
            "4",
            "--out",
            &s.path(&format!("collect-{run}")),
        ]);
        sap_ok(&[
            "train",
            "--config",
            &cfg,
            "--seed",
            "4",
            "--data",
            &s.path(&format!("collect-{run}")),
            "--out",
            &s.path(&format!("train-{run}")),
        ]);
    }
    // Same seed: the same data and the same weights.
    let read = |p: &str| std::fs::read(s.path(p)).expect("output exists");
    assert_eq!(
        read("collect-a/trajectories.sapt"),
        read("collect-b/trajectories.sapt")
    );
    assert_eq!(
        checkpoint(&s.path("train-a"), "sap")["layers"],
        checkpoint(&s.path("train-b"), "sap")["layers"]
    );
    assert_eq!(
        checkpoint(&s.path("train-a"), "sap-nospatial")["layers"],
        checkpoint(&s.path("train-b"), "sap-nospatial")["layers"]
    );

    let eval = s.path("eval");
    sap_ok(&[
        "eval",
        "--config",
        &cfg,
        "--seed",
        "4",
        "--models",
        &s.path("train-a"),
        "--out",
        &eval,
    ]);
    let report = json(&format!("{eval}/report.json"));
    let rows = report["rows"].as_array().expect("rows");
    // 5 methods x (train + 2 unseen + pooled).
    assert_eq!(rows.len(), 20);
    for r in rows {
        for key in [
            "env",
            "method",
            "level",
            "split",
            "episodes",
            "metric",
            "mean",
            "ci95_low",
            "ci95_high",
        ] {
            assert!(!r[key].is_null(), "row lacks {key}: {r}");
        }
        assert_eq!(r["env"], "gridworld");
        assert_eq!(r["metric"], "return");
        assert!(f(r, "ci95_low") <= f(r, "mean") && f(r, "mean") <= f(r, "ci95_high"));
    }
    assert_eq!(row(&report, "oracle", "test-2")["split"], "test");
    assert_eq!(row(&report, "sap", "train")["episodes"], 3);
    assert_eq!(row(&report, "sap", "all-test")["episodes"], 6);
    let md = std::fs::read_to_string(format!("{eval}/report.md")).expect("report.md");
    assert!(md.contains("| sap-nospatial |"));
    // Every run folder records config, seed and revision.
    for dir in ["collect-a", "train-a", "eval"] {
        let run = json(&s.path(&format!("{dir}/run.json")));
        assert_eq!(run["seed"], 4);
        assert!(run["git_revision"].as_str().is_some_and(|r| !r.is_empty()));
        assert_eq!(run["config"]["explore"]["trajectories"], 200);
        assert!(s.0.join(dir).join("config.toml").exists());
    }
}

/// The claims of the paper's gridworld on an evaluation report.
fn assert_claims(report: &serde_json::Value) {
    let sap = row(report, "sap", "all-test");
    let oracle = row(report, "oracle", "all-test");
    let random = row(report, "random", "all-test");
    let nospatial = row(report, "sap-nospatial", "all-test");
    assert!(f(sap, "episodes") >= 100.0);
    assert!(
        f(sap, "mean") >= 0.9 * f(oracle, "mean"),
        "SAP {} below 90% of the oracle's {}",
        f(sap, "mean"),
        f(oracle, "mean")
    );
    assert!(
        f(sap, "ci95_low") > f(random, "ci95_high"),
        "SAP's interval overlaps random's"
    );
    assert!(
        f(sap, "ci95_low") > f(nospatial, "ci95_high"),
        "SAP's interval overlaps sap-nospatial's"
    );
}

#[test]
fn default_eval_on_shipped_weights_meets_the_papers_claims() {
    let s = Scratch::new("default-eval");
    let out = s.path("eval");
    sap_ok(&["eval", "--env", "gridworld", "--out", &out]);
    let run = json(&format!("{out}/run.json"));
    assert_eq!(
        run["metrics"]["models"], "shipped",
        "the default run should use the shipped weights"
    );
    assert_claims(&json(&format!("{out}/report.json")));
}

#[test]
fn default_training_from_scratch_meets_the_papers_claims() {
    let s = Scratch::new("default-train");
    sap_ok(&["collect", "--out", &s.path("c")]);
    sap_ok(&["train", "--data", &s.path("c"), "--out", &s.path("t")]);
    let metrics = &json(&s.path("t/run.json"))["metrics"]["sap"];
    assert!(f(metrics, "category_spearman_train") >= 0.9, "{metrics}");
    assert!(f(metrics, "category_spearman_test_1") >= 0.9, "{metrics}");
    sap_ok(&["eval", "--models", &s.path("t"), "--out", &s.path("e")]);
    assert_claims(&json(&s.path("e/report.json")));
}

#[test]
fn bench_writes_named_figures_and_the_machine() {
    let s = Scratch::new("bench");
    let out = s.path("bench");
    // With gym-super-mario-bros installed (CI), the NES figures run too.
    let nes = crate::nes::reference();
    let mut args = vec!["bench", "--repeats", "1", "--out", &out];
    let rom;
    if let Some((python, path)) = &nes {
        rom = path.display().to_string();
        args.extend(["--rom", &rom, "--gym-python", python]);
    }
    sap_ok(&args);
    let b = json(&format!("{out}/bench.json"));
    if nes.is_some() {
        for key in [
            "nes_frames_per_s",
            "nes_obs_steps_per_s",
            "gym_super_mario_bros_frames_per_s",
        ] {
            assert!(f(&b, key) > 0.0, "{key} in {b}");
        }
    }
    for key in [
        "gridworld_steps_per_s",
        "gridworld_obs_steps_per_s",
        "gridworld_mpc_decision_ms",
        "gridworld_scorer_train_steps_per_s",
        // A figure for each Mario trainer.
        "scorer_train_trajectory_batches_per_s",
        "scorer_train_trajectory_batches_per_s_by_hand",
        "nospatial_train_trajectory_batches_per_s",
        "nospatial_train_trajectory_batches_per_s_by_hand",
        "dynamics_train_steps_per_s",
        "bc_train_steps_per_s",
        "rudder_train_steps_per_s",
        "darla_train_steps_per_s",
    ] {
        assert!(f(&b, key) > 0.0, "{key} in {b}");
    }
    assert!(b["machine"]["cores"].as_u64().is_some_and(|c| c >= 1));
    assert!(b["machine"]["cpu_model"].is_string());
}

#[test]
fn eval_trains_on_the_fly_when_shipped_weights_do_not_fit_the_config() {
    let s = Scratch::new("on-the-fly");
    let cfg = s.write("tiny.toml", TINY);
    let out = s.path("eval");
    sap_ok(&["eval", "--config", &cfg, "--out", &out]);
    let run = json(&format!("{out}/run.json"));
    assert_eq!(run["metrics"]["models"], format!("{out}/train"));
    assert!(s.0.join("eval/train/sap.safetensors").exists());
    assert!(s.0.join("eval/train/trajectories.sapt").exists());
    assert_eq!(json(&format!("{out}/train/run.json"))["command"], "train");
}
