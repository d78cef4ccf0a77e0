//! `sap eval --shard K/N` and `sap report merge`: shards merge to the bytes of
//! the unsharded run, a killed shard is re-run, mismatched partials refused.

use crate::common::{Scratch, json, sap_err, sap_ok};
use std::path::Path;

/// The gridworld on its shipped weights: 4 methods x (train + 2 unseen).
const GRID: &str = r#"
[eval]
test_layouts = 2
episodes = 5
methods = ["sap", "random", "oracle", "explore"]
"#;

/// Our Mario engine on its shipped networks: planning, cloning-free methods.
const MARIO: &str = "[eval]\nepisodes = 5\nmethods = [\"sap\", \"mbhp\", \"explore\"]\n\n\
                     [env]\nmax_steps = 40\n";

fn read(dir: &str, file: &str) -> Vec<u8> {
    std::fs::read(Path::new(dir).join(file)).unwrap_or_else(|e| panic!("{dir}/{file}: {e}"))
}

/// Runs `eval` whole and as `n` shards (in reverse order), merges, and
/// insists both reports are the same bytes. Returns the shard folders.
fn sharded_equals_whole(s: &Scratch, eval: &[&str], n: usize) -> Vec<String> {
    let whole = s.path("whole");
    sap_ok(&[eval, &["--out", &whole]].concat());
    let shards: Vec<String> = (0..n).map(|k| s.path(&format!("shard-{k}"))).collect();
    for k in (0..n).rev() {
        let shard = format!("{k}/{n}");
        sap_ok(&[eval, &["--shard", &shard, "--out", &shards[k]]].concat());
        assert!(
            !Path::new(&shards[k]).join("report.json").exists(),
            "a shard writes a partial, not a report"
        );
    }
    let merged = s.path("merged");
    let mut merge = vec!["report", "merge", "--out", &merged];
    merge.extend(shards.iter().map(String::as_str));
    sap_ok(&merge);
    for file in ["report.json", "report.md"] {
        assert_eq!(
            String::from_utf8_lossy(&read(&merged, file)),
            String::from_utf8_lossy(&read(&whole, file)),
            "{file}: merged shards differ from the whole run"
        );
    }
    assert_eq!(read(&merged, "config.toml"), read(&whole, "config.toml"));
    shards
}

#[test]
fn gridworld_shards_merge_to_the_whole_runs_bytes_and_mismatches_are_refused() {
    let s = Scratch::new("shard-grid");
    let cfg = s.write("grid.toml", GRID);
    let eval = [
        "eval",
        "--env",
        "gridworld",
        "--config",
        &cfg,
        "--seed",
        "3",
    ];
    let shards = sharded_equals_whole(&s, &eval, 3);
    // Cells are dealt round-robin: 60 of them, 20 each.
    let p = json(&format!("{}/partial.json", shards[1]));
    assert_eq!(p["cells"].as_array().map(Vec::len), Some(20));
    assert_eq!(p["shard"]["index"], 1);

    let out = s.path("refused");
    let merge = |dirs: &[&str], says: &str| {
        let mut args = vec!["report", "merge", "--out", &out];
        args.extend_from_slice(dirs);
        let e = sap_err(&args);
        assert!(e.contains(says), "{dirs:?}: {e}");
    };
    merge(
        &[&shards[0], &shards[2]],
        "20 missing cells: sap on train episode 1, ",
    );
    merge(
        &[&shards[0], &shards[1], &shards[2], &shards[1]],
        "20 duplicated cells",
    );
    let other = s.path("other-seed");
    let mut reseeded = eval;
    reseeded[6] = "4";
    sap_ok(&[&reseeded[..], &["--shard", "1/3", "--out", &other]].concat());
    merge(&[&shards[0], &other, &shards[2]], "its seed differs");
    merge(&[&shards[0], &s.path("whole")], "no partial.json");
    assert!(!Path::new(&out).exists(), "a refused merge writes nothing");

    for bad in ["3/3", "1", "x/2"] {
        let e = sap_err(&[&eval[..], &["--shard", bad, "--out", &out]].concat());
        assert!(e.contains("expected K/N"), "{bad}: {e}");
    }
    let e = sap_err(&["eval", "--env", "reacher", "--shard", "0/2", "--out", &out]);
    assert!(e.contains("--shard is for the gridworld"), "{e}");
}

#[test]
fn mario_shards_merge_to_the_whole_runs_bytes() {
    let s = Scratch::new("shard-mario");
    let cfg = s.write("mario.toml", MARIO);
    let eval = [
        "eval",
        "--env",
        "platformer",
        "--config",
        &cfg,
        "--level",
        "train",
        "--level",
        "mario-2-1",
    ];
    sharded_equals_whole(&s, &eval, 4);
}

#[test]
fn a_killed_shard_leaves_no_partial_and_its_rerun_merges_to_the_same_bytes() {
    let s = Scratch::new("shard-killed");
    // Long enough (seconds of planning per shard) to be killed midway.
    let cfg = s.write(
        "slow.toml",
        "[eval]\nepisodes = 6\nmethods = [\"sap\"]\n\n[env]\nmax_steps = 300\n",
    );
    let eval = [
        "eval",
        "--env",
        "platformer",
        "--config",
        &cfg,
        "--level",
        "mario-1-1",
    ];
    let whole = s.path("whole");
    sap_ok(&[&eval[..], &["--out", &whole]].concat());
    let (a, b) = (s.path("a"), s.path("b"));
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sap"))
        .args([&eval[..], &["--shard", "0/2", "--out", &a]].concat())
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("the sap binary runs");
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(
        child.try_wait().expect("waits").is_none(),
        "the shard finished before it could be killed"
    );
    child.kill().expect("kills");
    child.wait().expect("waits");
    assert!(!Path::new(&a).join("partial.json").exists());
    sap_ok(&[&eval[..], &["--shard", "1/2", "--out", &b]].concat());
    let merged = s.path("merged");
    let e = sap_err(&["report", "merge", "--out", &merged, &a, &b]);
    assert!(e.contains("did not finish: run it again"), "{e}");
    // Re-run into the same folder.
    sap_ok(&[&eval[..], &["--shard", "0/2", "--out", &a]].concat());
    sap_ok(&["report", "merge", "--out", &merged, &b, &a]);
    assert_eq!(read(&merged, "report.json"), read(&whole, "report.json"));
}
