//! `sap collect|train|eval --env reacher` end to end on a small config, and
//! its errors.

use crate::common;

#[test]
fn collect_train_eval_writes_a_steps_report() {
    let s = common::Scratch::new("reacher-cli");
    let config = s.write(
        "small.toml",
        "explore_steps = 100\n\n[explore]\ntrajectories = 200\n\n[scorer]\niterations = 200\n\
         lr_decay_at = 200\n\n[dynamics]\niterations = 100\n\n[rudder]\niterations = 20\n\n[plan]\nsamples = 32\n\n\
         [eval]\nepisodes = 2\nmethods = [\"sap\", \"sap-perfect\", \"mbhp-perfect\", \"rudder-perfect\"]\n\n\
         [env]\nmax_steps = 300\n",
    );
    let (data, models, eval) = (s.path("data"), s.path("models"), s.path("eval"));
    let run = |args: &[&str]| {
        let mut a = args.to_vec();
        a.extend(["--env", "reacher", "--config", &config]);
        common::sap_ok(&a)
    };
    run(&["collect", "--out", &data]);
    let collected = common::json(&format!("{data}/run.json"));
    assert_eq!(collected["metrics"]["trajectories"], 200);
    run(&["train", "--data", &data, "--out", &models]);
    let ckpt = common::checkpoint(&models, "sap");
    assert_eq!(
        (ckpt["env"].as_str(), ckpt["method"].as_str()),
        (Some("reacher"), Some("sap"))
    );
    let dynamics = common::checkpoint(&models, "dynamics");
    assert_eq!(dynamics["net"], "dynamics");
    let accuracy = dynamics["report"]["holdout"]["move_accuracy"]
        .as_f64()
        .expect("measured");
    // 100 iterations learn little (the models tests train for real); the
    // report must hold the held-out figure.
    assert!(
        (0.0..=1.0).contains(&accuracy),
        "held-out move accuracy {accuracy}"
    );
    let rudder = common::checkpoint(&models, "rudder");
    assert_eq!(rudder["params"]["config"]["hidden"], 64);
    let e = common::sap_err(&[
        "train", "--env", "reacher", "--data", &data, "--nets", "bc", "--out", &models,
    ]);
    assert!(e.contains("unknown network `bc`"), "{e}");
    run(&[
        "eval", "--models", &models, "--level", "A", "--level", "C", "--out", &eval,
    ]);
    let report = common::json(&format!("{eval}/report.json"));
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 8, "4 methods x 2 configurations");
    for r in rows {
        assert_eq!(r["metric"], "steps");
        let mean = common::f(r, "mean");
        assert!((80.0..=300.0).contains(&mean), "{r}");
    }
    assert_eq!(rows[0]["split"], "train");
    assert_eq!(rows[1]["split"], "test");
    assert_eq!(rows[0]["method"], "sap");
    // An unknown configuration, missing networks.
    let e = common::sap_err(&["eval", "--env", "reacher", "--level", "E", "--out", &eval]);
    assert!(e.contains("`E`"), "{e}");
    let empty = s.path("empty");
    std::fs::create_dir_all(&empty).expect("folder");
    let e = common::sap_err(&[
        "eval", "--env", "reacher", "--models", &empty, "--out", &eval,
    ]);
    assert!(e.contains("--models"), "{e}");
}

/// `sap eval --env reacher` without `--models` plans with the shipped
/// weights of the default run: all three networks load and plan to the goal.
#[test]
fn the_shipped_weights_plan_to_the_goal() {
    let s = common::Scratch::new("reacher-shipped");
    let eval = s.path("eval");
    common::sap_ok(&[
        "eval",
        "--env",
        "reacher",
        "--methods",
        "sap-perfect,rudder",
        "--episodes",
        "1",
        "--level",
        "A",
        "--out",
        &eval,
    ]);
    let report = common::json(&format!("{eval}/report.json"));
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    for r in rows {
        let steps = common::f(r, "mean");
        assert!((85.0..2000.0).contains(&steps), "reaches the goal: {r}");
    }
}
