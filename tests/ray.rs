//! The Ray driver (`docs/examples/ray_grid.py`) on a local two-CPU cluster:
//! a small grid runs through it, a failed job is retried, a finished grid is
//! skipped on a re-run, and a job that keeps failing stops it with its name.
//!
//! It needs the `ray` of `docs/examples/requirements-ray.txt`; `.ci/run`
//! installs it in a venv, names its Python in `SAP_RAY_PYTHON` and sets
//! `SAP_RAY_TESTS=1`, which makes its absence a failure. Without that
//! variable, a machine lacking it prints that the test did not run.

use crate::common::Scratch;
use crate::grid::GRID_TINY;
use std::path::Path;
use std::process::{Command, Output};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A `sap` that fails the first `fails` runs of shard 1 (as a preempted
/// node would), then runs the real binary.
fn flaky(s: &Scratch, name: &str, fails: usize) -> String {
    let count = s.path(&format!("{name}.count"));
    s.write(
        name,
        &format!(
            "#!/bin/sh\ncase \" $* \" in *\" --shard 1/3 \"*)\n  echo x >> {count:?}\n  \
             [ \"$(wc -l < {count:?})\" -gt {fails} ] || exit 3 ;;\nesac\nexec {:?} \"$@\"\n",
            env!("CARGO_BIN_EXE_sap")
        ),
    );
    let path = s.path(name);
    Command::new("chmod")
        .args(["+x", &path])
        .status()
        .expect("chmod");
    path
}

fn driver(python: &str, s: &Scratch, jobs: &str, sap: &str, retries: &str) -> Output {
    Command::new(python)
        .arg(root().join("docs/examples/ray_grid.py"))
        .args([jobs, "--sap", sap, "--cpus", "2", "--retries", retries])
        .current_dir(&s.0)
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .output()
        .expect("the driver runs")
}

/// The driver's summary line.
fn summary(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "driver failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap_or_default()).expect("a JSON summary")
}

#[test]
fn a_grid_runs_on_a_local_ray_cluster_with_retries_and_resumes() {
    let python = std::env::var("SAP_RAY_PYTHON").unwrap_or_else(|_| "python3".into());
    let pin = std::fs::read_to_string(root().join("docs/examples/requirements-ray.txt"))
        .expect("requirements-ray.txt");
    let pinned = pin
        .lines()
        .find_map(|l| l.strip_prefix("ray=="))
        .expect("a pinned ray");
    let version = Command::new(&python)
        .args(["-c", "import ray; print(ray.__version__)"])
        .output();
    let Some(version) = version
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    else {
        assert!(
            std::env::var_os("SAP_RAY_TESTS").is_none(),
            "SAP_RAY_TESTS is set but {python} cannot import ray"
        );
        eprintln!("NOT RUN: the Ray driver's test needs ray=={pinned}; .ci/run installs it");
        return;
    };
    assert_eq!(version, pinned, "{python}: ray {version}, pinned {pinned}");

    let s = Scratch::new("ray");
    let cfg = s.write("tiny.toml", GRID_TINY);
    let grid = |name: &str| {
        s.write(
            &format!("{name}.toml"),
            &format!(
                "env = \"gridworld\"\nout = \"{name}\"\nconfig = [{cfg:?}]\n\
                 [[data]]\nname = \"explore\"\n\
                 [[eval]]\nname = \"sharded\"\nshards = 3\n[[eval]]\nname = \"whole\"\n"
            ),
        )
    };
    let list = |name: &str| {
        let out = crate::common::sap_ok(&["grid", &grid(name)]);
        s.write(
            &format!("{name}.jsonl"),
            &String::from_utf8_lossy(&out.stdout),
        )
    };

    // Shard 1 fails once, and is retried; the relative `out` is the driver's folder.
    let jobs_file = list("ok");
    let sap = flaky(&s, "sap-flaky", 1);
    let out = driver(&python, &s, &jobs_file, &sap, "2");
    let first = summary(&out);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("7/7 jobs done"), "no progress: {log}");
    assert_eq!(first["jobs"], 7, "{first}");
    assert_eq!(first["ran"], 7, "{first}");
    let tries = std::fs::read_to_string(s.path("sap-flaky.count")).expect("shard 1 ran");
    assert_eq!(tries.lines().count(), 2, "shard 1: one failure, one retry");
    let report = |eval: &str| {
        std::fs::read(s.0.join(format!("ok/s0/explore/{eval}/report.json"))).expect(eval)
    };
    assert_eq!(
        report("sharded"),
        report("whole"),
        "merged shards differ from the whole run"
    );
    assert!(
        s.0.join("ok.jsonl.logs/eval_s0_explore_sharded_1of3.log")
            .is_file()
    );

    // Everything is done: a re-run runs nothing.
    let again = summary(&driver(&python, &s, &jobs_file, &sap, "2"));
    assert_eq!(
        (again["ran"].clone(), again["skipped"].clone()),
        (0.into(), 7.into()),
        "{again}"
    );

    // A shard that keeps failing stops the run, named; its merge never runs.
    let jobs_file = list("failing");
    let sap = flaky(&s, "sap-broken", 100);
    let out = driver(&python, &s, &jobs_file, &sap, "1");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("eval/s0/explore/sharded/1of3: exit status 3"),
        "{stderr}"
    );
    let tries = std::fs::read_to_string(s.path("sap-broken.count")).expect("shard 1 ran");
    assert_eq!(tries.lines().count(), 2, "one run and one retry");
    assert!(!s.0.join("failing/s0/explore/sharded/report.json").exists());
}
