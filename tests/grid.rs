//! `sap grid`: a grid file expands to a job list whose jobs, run in order
//! by any scheduler (here a loop), write the reports the unsharded commands
//! write; bad grids are refused before anything runs.

use crate::common::{Scratch, sap_err, sap_ok};
use std::path::Path;

/// The gridworld at a few seconds per job.
pub const GRID_TINY: &str = "[explore]\ntrajectories = 200\n[scorer]\niterations = 300\n\
                             lr_decay_at = 200\n[eval]\ntest_layouts = 2\nepisodes = 3\n";

/// A job as `sap grid` prints it.
pub struct Job {
    pub id: String,
    pub needs: Vec<String>,
    pub argv: Vec<String>,
    pub done: String,
}

/// The job list of grid file `grid`.
pub fn jobs(grid: &str) -> Vec<Job> {
    let out = sap_ok(&["grid", grid]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let strings = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .expect("an array")
            .iter()
            .map(|s| s.as_str().expect("a string").to_string())
            .collect()
    };
    text.lines()
        .map(|l| {
            let j: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            Job {
                id: j["id"].as_str().expect("id").into(),
                needs: strings(&j["needs"]),
                argv: strings(&j["argv"]),
                done: j["done"].as_str().expect("done").into(),
            }
        })
        .collect()
}

fn bytes(path: impl AsRef<Path>) -> String {
    let p = path.as_ref();
    String::from_utf8_lossy(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .into()
}

#[test]
fn a_gridworld_grid_runs_in_list_order_and_its_merged_shards_equal_the_whole_eval() {
    let s = Scratch::new("grid-gridworld");
    let cfg = s.write("tiny.toml", GRID_TINY);
    let grid = s.write(
        "grid.toml",
        &format!(
            "env = \"gridworld\"\nout = {:?}\nseeds = [0, 5]\nconfig = [{cfg:?}]\n\
             [[data]]\nname = \"explore\"\n\
             [[eval]]\nname = \"sharded\"\nshards = 3\n\
             [[eval]]\nname = \"whole\"\n",
            s.path("out")
        ),
    );
    let jobs = jobs(&grid);
    let ids: Vec<&str> = jobs.iter().map(|j| j.id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "collect/s0/explore",
            "train/s0/explore",
            "eval/s0/explore/sharded/0of3",
            "eval/s0/explore/sharded/1of3",
            "eval/s0/explore/sharded/2of3",
            "merge/s0/explore/sharded",
            "eval/s0/explore/whole",
            "collect/s5/explore",
            "train/s5/explore",
            "eval/s5/explore/sharded/0of3",
            "eval/s5/explore/sharded/1of3",
            "eval/s5/explore/sharded/2of3",
            "merge/s5/explore/sharded",
            "eval/s5/explore/whole",
        ]
    );
    for (i, j) in jobs.iter().enumerate() {
        assert_eq!(j.argv[0], "sap");
        for n in &j.needs {
            assert!(ids[..i].contains(&n.as_str()), "{}: needs {n} later", j.id);
        }
    }
    for j in &jobs {
        assert!(!Path::new(&j.done).exists(), "{}: done before it ran", j.id);
        let args: Vec<&str> = j.argv[1..].iter().map(String::as_str).collect();
        sap_ok(&args);
        assert!(Path::new(&j.done).exists(), "{}: no {}", j.id, j.done);
    }
    let report = |seed: u64, eval: &str| {
        bytes(format!(
            "{}/s{seed}/explore/{eval}/report.json",
            s.path("out")
        ))
    };
    for seed in [0, 5] {
        assert_eq!(
            report(seed, "sharded"),
            report(seed, "whole"),
            "seed {seed}"
        );
    }
    assert_ne!(
        report(0, "whole"),
        report(5, "whole"),
        "the seeds' runs are the same"
    );
    // The two seeds' evaluations over seeds: each row the mean of the two.
    let whole = |seed: u64| format!("{}/s{seed}/explore/whole", s.path("out"));
    let out = s.path("seeds");
    sap_ok(&[
        "report",
        "seeds",
        &whole(0),
        &whole(5),
        "--out",
        &out,
        "--pair",
        "sap:random",
    ]);
    let study = crate::common::json(&format!("{out}/report.json"));
    assert_eq!(study["seeds"], serde_json::json!([0, 5]));
    let each: Vec<serde_json::Value> = [0, 5]
        .map(|seed| crate::common::json(&format!("{}/report.json", whole(seed))))
        .to_vec();
    let rows = study["rows"].as_array().expect("rows");
    for row in each[0]["rows"].as_array().expect("rows") {
        let (m, l) = (row["method"].as_str(), row["level"].as_str());
        let find = |rows: &[serde_json::Value]| {
            rows.iter()
                .find(|r| r["method"].as_str() == m && r["level"].as_str() == l)
                .map(|r| r["mean"].as_f64().expect("mean"))
                .expect("the row")
        };
        let other = find(each[1]["rows"].as_array().expect("rows"));
        let mean = find(rows);
        let want = (row["mean"].as_f64().expect("mean") + other) / 2.0;
        assert!((mean - want).abs() < 1e-9, "{m:?} {l:?}: {mean} vs {want}");
    }
    let paired = study["paired"].as_array().expect("pairs");
    assert!(
        paired
            .iter()
            .any(|p| p["a"] == "sap" && p["b"] == "random" && p["level"] == "mean"),
        "{paired:?}"
    );
    assert!(bytes(format!("{out}/report.md")).contains("## Paired differences"));
    // Another study on the same seeds (here the sharded evaluation, equal to
    // the whole one) pairs seed by seed: every difference is 0.
    let sharded = |seed: u64| format!("{}/s{seed}/explore/sharded", s.path("out"));
    let out = s.path("also");
    sap_ok(&[
        "report",
        "seeds",
        &whole(0),
        &whole(5),
        "--tag",
        "again",
        "--also",
        &sharded(5),
        &sharded(0),
        "--out",
        &out,
        "--pair",
        "sap@again:sap",
    ]);
    let study = crate::common::json(&format!("{out}/report.json"));
    let paired = study["paired"].as_array().expect("pairs");
    assert!(paired.len() >= 2, "{paired:?}");
    for p in paired {
        assert_eq!((&p["a"], &p["b"]), (&"sap@again".into(), &"sap".into()));
        assert_eq!(p["mean"].as_f64(), Some(0.0), "{p:?}");
    }
    let e = sap_err(&[
        "report",
        "seeds",
        &whole(0),
        &whole(5),
        "--tag",
        "half",
        "--also",
        &sharded(0),
        "--out",
        &s.path("half"),
    ]);
    assert!(e.contains("`--tag half` has seeds [0]"), "{e}");
    // One seed's evaluation twice is not a study of two seeds.
    let e = sap_err(&[
        "report",
        "seeds",
        &whole(0),
        &whole(0),
        "--out",
        &s.path("twice"),
    ]);
    assert!(e.contains("seed 0 is given twice"), "{e}");
}

#[test]
fn mario_networks_trained_in_separate_jobs_evaluate_as_when_trained_together() {
    let s = Scratch::new("grid-mario");
    let tiny = s.write(
        "tiny.toml",
        "[explore]\ntrajectories = 12\n\n[scorer]\niterations = 4\nbatch = 4\n\n\
         [dynamics]\niterations = 4\nsamples = 300\n\n[env]\nmax_steps = 40\n\n\
         [plan]\nsamples = 8\nhorizon = 3\n\n[eval]\nepisodes = 4\n",
    );
    let grid = s.write(
        "grid.toml",
        &format!(
            "env = \"platformer\"\nout = {:?}\nconfig = [{tiny:?}]\n\
             [[data]]\nname = \"apart\"\nlevel = \"mario-1-1\"\nnets = [[\"sap\"], [\"dynamics\"]]\n\
             [[data]]\nname = \"together\"\nlevel = \"mario-1-1\"\nnets = [[\"sap\", \"dynamics\"]]\n\
             [[eval]]\nname = \"eval\"\nlevels = [\"mario-1-1\", \"mario-2-1\"]\n\
             methods = [\"sap\", \"mbhp\"]\nshards = 2\n\
             [[eval]]\nname = \"mbhp\"\nlevels = [\"mario-2-1\"]\nmethods = [\"mbhp\"]\n\
             nets = [\"dynamics\"]\n",
            s.path("out")
        ),
    );
    let jobs = jobs(&grid);
    assert_eq!(jobs.len(), 2 * (1 + 2 + 3 + 1) - 1);
    let eval = jobs
        .iter()
        .find(|j| j.id == "eval/s0/apart/eval/1of2")
        .expect("a shard");
    let models: Vec<&String> = eval.argv.iter().skip_while(|a| *a != "--models").collect();
    assert!(
        models[1].ends_with("models-sap") && models[3].ends_with("models-dynamics"),
        "{:?}",
        eval.argv
    );
    // An evaluation of the dynamics model alone waits for its group only.
    let mbhp = jobs
        .iter()
        .find(|j| j.id == "eval/s0/apart/mbhp")
        .expect("mbhp");
    assert_eq!(mbhp.needs, ["train/s0/apart/dynamics"]);
    assert_eq!(
        mbhp.argv.iter().filter(|a| a.contains("models-")).count(),
        1
    );
    for j in &jobs {
        let args: Vec<&str> = j.argv[1..].iter().map(String::as_str).collect();
        sap_ok(&args);
    }
    for eval in ["eval", "mbhp"] {
        let report = |data: &str| bytes(format!("{}/s0/{data}/{eval}/report.json", s.path("out")));
        assert_eq!(report("apart"), report("together"), "{eval}");
    }
}

#[test]
fn bad_grids_are_refused_naming_the_problem() {
    let s = Scratch::new("grid-bad");
    let ok_eval = "[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\n";
    let refused = |name: &str, text: &str, says: &str| {
        let f = s.write(name, text);
        let e = sap_err(&["grid", &f]);
        assert!(e.contains(says), "{name}: {e}");
    };
    refused(
        "reacher.toml",
        &format!("env = \"reacher\"\nout = \"o\"\n{ok_eval}"),
        "the reacher's evaluation does not shard",
    );
    refused(
        "unknown.toml",
        &format!("env = \"gridworld\"\nout = \"o\"\nshard = 2\n{ok_eval}"),
        "unknown.toml:3:1: unknown field `shard`",
    );
    refused(
        "empty.toml",
        "env = \"gridworld\"\nout = \"o\"\ndata = []\neval = []\n",
        "at least one seed and one [[data]]",
    );
    refused(
        "seeds.toml",
        &format!("env = \"gridworld\"\nout = \"o\"\nseeds = [1, 1]\n{ok_eval}"),
        "seed 1 is listed twice",
    );
    refused(
        "name.toml",
        "env = \"gridworld\"\nout = \"o\"\n[[data]]\nname = \"a/b\"\n[[eval]]\nname = \"e\"\n",
        "data name \"a/b\": use 1 to 64 letters",
    );
    refused(
        "twice.toml",
        "env = \"gridworld\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\n[[eval]]\nname = \"e\"\n",
        "eval name \"e\" is used twice",
    );
    refused(
        "shards.toml",
        "env = \"gridworld\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\nshards = 0\n",
        "shards 0 not in 1..=10000",
    );
    refused(
        "preset.toml",
        "env = \"gridworld\"\nout = \"o\"\nconfig = [\"no-such-preset\"]\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\n",
        "no-such-preset",
    );
    refused(
        "method.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\nmethods = [\"sap\", \"teleport\"]\n",
        "data \"d\": eval \"e\": ",
    );
    refused(
        "level.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\nlevels = [\"mario-9-9\"]\n",
        "mario-9-9:1:1: no such file, nor a shipped level",
    );
    refused(
        "gridlevel.toml",
        "env = \"gridworld\"\nout = \"o\"\n[[data]]\nname = \"d\"\nlevel = \"x\"\n[[eval]]\nname = \"e\"\n",
        "gridworld layouts are named by the config",
    );
    refused(
        "nets.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\nnets = [[\"sap\"], [\"sap\", \"bc\"]]\n[[eval]]\nname = \"e\"\n",
        "network \"sap\" is in two groups",
    );
    refused(
        "policy.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\npolicy = \"rnd\"\n[[eval]]\nname = \"e\"\n",
        "policy \"rnd\": expected explore or privileged",
    );
    refused(
        "size.toml",
        "env = \"gridworld\"\nout = \"o\"\nseeds = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\nshards = 10000\n",
        "more than 100000",
    );
    refused(
        "evalnets.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\nnets = [\"sap\"]\n",
        "eval \"e\": nets picks among the data setting's nets groups",
    );
    refused(
        "evalnet.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\nnets = [[\"sap\"]]\n[[eval]]\nname = \"e\"\nnets = [\"bc\"]\n",
        "eval \"e\": network \"bc\" is in none of the nets groups",
    );
    refused(
        "probeshards.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\ncommand = \"probe\"\nshards = 2\n",
        "eval \"e\": a probe is one job",
    );
    refused(
        "probemethod.toml",
        "env = \"platformer\"\nout = \"o\"\n[[data]]\nname = \"d\"\n[[eval]]\nname = \"e\"\ncommand = \"probe\"\nmethods = [\"oracle\"]\n",
        "`oracle` has no one-step score",
    );
    let e = sap_err(&["grid", &s.path("missing.toml")]);
    assert!(e.contains("missing.toml: cannot read"), "{e}");
}

/// The grids the docs give expand to job lists as they are.
#[test]
fn the_documented_grids_expand() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/examples/grids");
    let mut grids: Vec<_> = std::fs::read_dir(&dir)
        .expect("the grids folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    grids.sort();
    assert!(grids.len() >= 3, "{grids:?}");
    for g in grids {
        let jobs = jobs(&g.display().to_string());
        // A grid evaluates what it trains, or (without [[eval]]) only trains.
        let text = std::fs::read_to_string(&g).expect("the grid");
        let evaluates = text.lines().any(|l| l.trim_start().starts_with("[[eval]]"));
        let kind = if evaluates { "eval/" } else { "train/" };
        assert!(
            jobs.iter().any(|j| j.id.starts_with(kind)),
            "{}: no {kind} job",
            g.display()
        );
    }
}

/// The seed study's probes: one `sap probe` per seed, of all four networks.
#[test]
fn a_probe_evaluation_is_one_sap_probe_job_of_the_seeds_networks() {
    let g = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/examples/grids/mario-seeds.toml");
    let jobs = jobs(&g.display().to_string());
    let probes: Vec<&Job> = jobs.iter().filter(|j| j.argv[1] == "probe").collect();
    assert_eq!(probes.len(), 5);
    for p in probes {
        assert!(
            p.id.starts_with("eval/") && p.id.ends_with("/probe"),
            "{}",
            p.id
        );
        assert_eq!(p.needs.len(), 4, "{}", p.id);
        assert!(p.done.ends_with("/probe/run.json"), "{}", p.done);
        let methods = ["--methods", "sap,sap-nospatial,bc,mbhp"];
        assert!(p.argv.windows(2).any(|w| w == methods), "{:?}", p.argv);
        assert!(!p.argv.iter().any(|a| a == "--episodes"));
    }
}
