//! Every parser of outside bytes against seeded mutations of real inputs:
//! the platformer's legends, the gridworld and reacher layouts, the
//! trajectory store, the TOML configs and the API's JSON bodies. Each must
//! answer every input with a value or a located, bounded error: no panic, no
//! allocation that kills the process, no 5xx.
//!
//! `SAP_FUZZ_INPUTS` sets the inputs per target (default 20,000, a bounded run
//! for CI); `SAP_FUZZ_SEED` the seed. Counts of full runs are in docs/testing.md.

use crate::explorer::raw;
use axum::http::StatusCode;
use rand::rngs::StdRng;
use rand::{Rng as _, RngCore as _, SeedableRng as _};
use sap_envs::level::{Format, MAX_PROBLEMS, Problem};
use std::path::PathBuf;
use std::time::Instant;

fn inputs() -> usize {
    std::env::var("SAP_FUZZ_INPUTS")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(20_000)
}

/// Mutates seeds: bit flips, random and "interesting" bytes, deletions,
/// duplicated and swapped spans, splices of two seeds, and (for text) bytes
/// from the target's own alphabet; inputs stay under `max_len`.
struct Mutator {
    rng: StdRng,
    seeds: Vec<Vec<u8>>,
    alphabet: Vec<u8>,
    max_len: usize,
}

impl Mutator {
    fn new(target: &str, seeds: Vec<Vec<u8>>, alphabet: &[u8], max_len: usize) -> Self {
        let base: u64 = std::env::var("SAP_FUZZ_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let seed = target
            .bytes()
            .fold(base, |h, b| h.rotate_left(5) ^ u64::from(b));
        assert!(!seeds.is_empty(), "{target}: no seeds");
        Self {
            rng: StdRng::seed_from_u64(seed),
            seeds,
            alphabet: alphabet.to_vec(),
            max_len,
        }
    }

    fn next(&mut self) -> Vec<u8> {
        let r = &mut self.rng;
        let mut v = self.seeds[r.random_range(0..self.seeds.len())].clone();
        for _ in 0..1 << r.random_range(0..4) {
            let at = r.random_range(0..=v.len());
            match r.random_range(0..9) {
                0 if !v.is_empty() => {
                    let i = at.min(v.len() - 1);
                    v[i] ^= 1 << r.random_range(0..8);
                }
                1 => v.insert(at, r.random()),
                2 => {
                    let b = [0, 0xff, 0x7f, 0x80, b'\n', b'"', b'0', b'-', b'[', b'{'];
                    v.insert(at, b[r.random_range(0..b.len())]);
                }
                3 if !self.alphabet.is_empty() => {
                    let b = self.alphabet[r.random_range(0..self.alphabet.len())];
                    v.insert(at, b);
                }
                4 => {
                    let end = (at + r.random_range(0..64)).min(v.len());
                    v.drain(at..end);
                }
                5 => {
                    let end = (at + r.random_range(0..256)).min(v.len());
                    let span = v[at..end].to_vec();
                    for _ in 0..r.random_range(1..16) {
                        v.splice(at..at, span.iter().copied());
                    }
                }
                6 if !v.is_empty() => {
                    // An 8-byte field overwritten with an extreme value.
                    let x = [0u64, 1, u64::MAX, 1 << 31, 1 << 40][r.random_range(0..5)];
                    for (k, b) in x.to_le_bytes().into_iter().enumerate() {
                        if let Some(c) = v.get_mut(at + k) {
                            *c = b;
                        }
                    }
                }
                7 => {
                    let other = &self.seeds[r.random_range(0..self.seeds.len())];
                    let from = r.random_range(0..=other.len());
                    v.truncate(at);
                    v.extend_from_slice(&other[from..]);
                }
                _ => {
                    let mut digits = [0u8; 4];
                    r.fill_bytes(&mut digits);
                    let n = u32::from_le_bytes(digits).to_string();
                    v.splice(at..at, n.bytes());
                }
            }
        }
        v.truncate(self.max_len);
        v
    }
}

/// Runs `check` on `inputs()` mutations, then prints the count.
fn fuzz(target: &str, mut m: Mutator, mut check: impl FnMut(&[u8]) -> bool) {
    let (n, t) = (inputs(), Instant::now());
    let mut accepted = 0;
    for i in 0..n {
        let input = m.next();
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check(&input)));
        match ok {
            Ok(true) => accepted += 1,
            Ok(false) => {}
            Err(_) => panic!(
                "{target}: input #{i} panicked (its start: {:?})",
                String::from_utf8_lossy(&input[..input.len().min(400)])
            ),
        }
    }
    eprintln!(
        "fuzz {target}: {n} inputs, {accepted} accepted, {} rejected, {:.1} s",
        n - accepted,
        t.elapsed().as_secs_f64()
    );
}

/// A located, bounded list of problems for a text of `lines` lines.
fn located(target: &str, text: &str, problems: &[Problem]) {
    let lines = text.lines().count().max(1);
    assert!(
        !problems.is_empty() && problems.len() <= MAX_PROBLEMS,
        "{target}: {} problems",
        problems.len()
    );
    for p in problems {
        assert!(
            (1..=lines + 1).contains(&p.line) && p.col >= 1 && !p.message.is_empty(),
            "{target}: {p:?} in {lines} lines"
        );
    }
}

const PRINTABLE: &[u8] = b" !\"#$%&'()*+,-./0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[]^_`abcdefghijklmnopqrstuvwxyz{|}~\n";

/// A small Mario-AI-Framework-style layout of our own (their files are never shipped).
const MARIO_AI_SEED: &str = "\
----------------------------------------\n\
----------------------------------------\n\
-----------------?----------------------\n\
----------------------------------------\n\
-----------?--S?S?S---------------------\n\
----------------------------tt------*---\n\
---M--------------------g---tt------*---\n\
XXXXXXXXXXXXXXXXXXX--XXXXXXXXXXXXXXXXXXX\n\
XXXXXXXXXXXXXXXXXXX--XXXXXXXXXXXXXXXXXXX\n";

#[test]
fn platformer_layouts_in_every_legend() {
    let mut seeds: Vec<(Format, Vec<u8>)> = sap_datasets::levels::vglc()
        .map(|l| (l.format, l.text.as_bytes().to_vec()))
        .collect();
    for name in ["train", "caves", "keep"] {
        let level = sap_datasets::levels::shipped(name).expect("shipped");
        seeds.push((Format::Canonical, level.to_canonical().into_bytes()));
    }
    seeds.push((Format::MarioAi, MARIO_AI_SEED.as_bytes().to_vec()));
    for format in [
        Format::Canonical,
        Format::VglcProcessed,
        Format::VglcMultiLayer,
        Format::MarioAi,
    ] {
        let own: Vec<Vec<u8>> = seeds
            .iter()
            .filter(|(f, _)| *f == format)
            .map(|(_, s)| s.clone())
            .collect();
        let target = format!("level {format:?}");
        let m = Mutator::new(&target, own, PRINTABLE, 256 * 1024);
        fuzz(&target, m, |bytes| {
            let text = String::from_utf8_lossy(bytes);
            match sap_envs::level::parse(&text, "fuzz", Some(format)) {
                Ok(level) => {
                    assert!(level.width <= sap_envs::level::MAX_WIDTH);
                    true
                }
                Err(p) => {
                    located(&target, &text, &p);
                    false
                }
            }
        });
    }
}

#[test]
fn gridworld_layouts() {
    let seeds = (0..6)
        .map(|k| {
            let l = match k {
                0 => sap_envs::gridworld::LayoutId::Train,
                k => sap_envs::gridworld::LayoutId::Test(k),
            };
            let exp = sap_models::gridworld::config::GridworldExperiment::default();
            exp.world(l).expect("world").layout_text().into_bytes()
        })
        .collect();
    let m = Mutator::new("gridworld", seeds, b"0123456789abcdefgz.#\n ", 256 * 1024);
    fuzz("gridworld", m, |bytes| {
        let text = String::from_utf8_lossy(bytes);
        match sap_envs::gridworld::parse_layout(&text, 16) {
            Ok(l) => {
                assert!((2..=sap_envs::gridworld::MAX_SIZE).contains(&l.size));
                assert_eq!(l.cells.len(), l.size * l.size);
                true
            }
            Err(p) => {
                located("gridworld", &text, &p);
                false
            }
        }
    });
}

#[test]
fn reacher_layouts() {
    let config = sap_envs::reacher::ReacherConfig::default();
    let seeds = ["A", "B", "C", "D"]
        .map(|n| {
            let l = sap_envs::reacher::ObstacleLayout::paper(n, &config).expect("paper layout");
            serde_json::to_vec_pretty(&l).expect("JSON")
        })
        .to_vec();
    let m = Mutator::new(
        "reacher",
        seeds,
        b"0123456789.-e,:[]{}\" minaxblocks",
        256 * 1024,
    );
    fuzz("reacher", m, |bytes| {
        let text = String::from_utf8_lossy(bytes);
        match sap_envs::reacher::parse_layout(&text, &config) {
            Ok(l) => {
                assert!(l.blocks.len() <= sap_envs::reacher::MAX_BLOCKS);
                true
            }
            Err(p) => {
                assert!(!p.is_empty() && p.len() <= 64, "{} problems", p.len());
                assert!(p.iter().all(|p| !p.at.is_empty() && !p.message.is_empty()));
                false
            }
        }
    });
}

#[test]
fn trajectory_files() {
    use sap_datasets::store::{Dataset, DatasetHeader, Trajectory};
    use sap_envs::gridworld::GridState;
    let trajectories = (0..4u16)
        .map(|k| Trajectory {
            states: (0..=k).map(|s| GridState::start(8, s, k)).collect(),
            actions: (0..k).collect(),
            terminal_reward: f32::from(k),
            terminated: k % 2 == 0,
        })
        .collect();
    let data = Dataset {
        header: DatasetHeader {
            env: "gridworld".into(),
            level: "train".into(),
            env_config: serde_json::json!({"size": 8}),
            policy: serde_json::json!({}),
            seed: 0,
        },
        trajectories,
    };
    let file = data.to_bytes().expect("bytes");
    // magic, version, header length, header, body length, body, checksum
    let header_len = u32::from_le_bytes(file[12..16].try_into().expect("4 bytes")) as usize;
    let body_at = 16 + header_len + 8;
    let body = file[body_at..file.len() - 8].to_vec();
    let path = std::path::Path::new("fuzz.sapt");
    let read = |bytes: &[u8]| match Dataset::<GridState>::from_bytes(bytes, path, "gridworld") {
        Ok(d) => {
            assert!(d.trajectories.iter().all(|t| t.states.len() == t.len() + 1));
            true
        }
        Err(e) => {
            assert!(e.to_string().starts_with("fuzz.sapt: "), "{e}");
            false
        }
    };
    let m = Mutator::new("store", vec![file.clone()], &[], 1 << 20);
    fuzz("store", m, read);
    // The body alone, its checksum made right, so that what it decodes to is tried.
    let m = Mutator::new("store body", vec![body], &[], 1 << 20);
    fuzz("store body", m, |body| {
        let mut f = file[..body_at - 8].to_vec();
        f.extend_from_slice(&(body.len() as u64).to_le_bytes());
        f.extend_from_slice(body);
        f.extend_from_slice(&sap_datasets::store::checksum(body).to_le_bytes());
        read(&f)
    });
}

#[test]
fn toml_configs() {
    use sap_models::gridworld::config::GridworldExperiment;
    use sap_models::platformer::config::PlatformerExperiment;
    use sap_models::reacher::config::ReacherExperiment;
    use sap_server::run::config_from_texts;
    let mut seeds = vec![];
    use sap_server::args::World;
    for world in [World::Gridworld, World::Platformer, World::Reacher] {
        seeds.push(
            sap_server::cli::config::for_world(world)
                .expect("defaults")
                .into_bytes(),
        );
    }
    for f in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/ablation"))
        .expect("ablation configs")
        .flatten()
        .filter(|f| f.path().extension().is_some_and(|e| e == "toml"))
    {
        seeds.push(std::fs::read(f.path()).expect("read"));
    }
    let m = Mutator::new("toml", seeds, b"[]=.\"'#0123456789 truefalse\n", 256 * 1024);
    let paths = [PathBuf::from("fuzz.toml")];
    fuzz("toml", m, |bytes| {
        let texts = [String::from_utf8_lossy(bytes).into_owned()];
        let results = [
            config_from_texts::<GridworldExperiment>(&paths, &texts).map(|e| e.validate().is_ok()),
            config_from_texts::<PlatformerExperiment>(&paths, &texts).map(|e| e.validate().is_ok()),
            config_from_texts::<ReacherExperiment>(&paths, &texts).map(|e| e.validate().is_ok()),
        ];
        let mut any = false;
        for r in results {
            match r {
                Ok(valid) => any |= valid,
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.starts_with("fuzz.toml") && !e.contains('\n'), "{e}");
                }
            }
        }
        any
    });
}

#[test]
fn json_request_bodies() {
    use sap_server::explorer::world::Limits;
    let dir = tempfile::tempdir().expect("tempdir");
    let limits = Limits {
        max_episode_steps: 8,
        max_samples: 8,
        max_horizon: 4,
        ..Limits::default()
    };
    let app = crate::explorer::app(dir.path(), limits);
    let bodies = [
        (
            "/api/levels",
            r#"{"world": "gridworld", "name": "a", "text": "01\n10\n"}"#,
        ),
        (
            "/api/levels",
            r#"{"world": "platformer", "text": "; sap-level 1\n--\nXX\n"}"#,
        ),
        (
            "/api/scores/heatmap",
            r#"{"world": "gridworld", "level": "test-1", "model": "sap"}"#,
        ),
        (
            "/api/scores/heatmap",
            r#"{"world": "gridworld", "level": "test-2", "rollout": {"id": "r1", "step": 3}, "encoding": "q16"}"#,
        ),
        (
            "/api/scores/greedy",
            r#"{"world": "gridworld", "level": "train", "camera": 3}"#,
        ),
        (
            "/api/scores/regions",
            r#"{"world": "gridworld", "level": "train", "x": 2, "y": 3}"#,
        ),
        (
            "/api/scores/regions",
            r#"{"world": "gridworld", "level": "test-2", "x": 2, "y": 3, "rollout": {"id": "r2", "step": 20}}"#,
        ),
        (
            "/api/rollouts",
            r#"{"world": "gridworld", "level": "test-2", "method": "sap", "seed": 1, "horizon": 2, "samples": 4}"#,
        ),
        (
            "/api/rollouts",
            r#"{"world": "gridworld", "level": "train", "method": "random", "max_steps": 5}"#,
        ),
    ];
    let seeds = bodies
        .iter()
        .map(|(uri, body)| format!("{uri} {body}").into_bytes())
        .collect();
    let m = Mutator::new("json", seeds, b"{}[]:,\"0123456789-.eEnulltrue", 16 * 1024);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    fuzz("json", m, |bytes| {
        let text = String::from_utf8_lossy(bytes);
        let (uri, body) = text.split_once(' ').unwrap_or(("/api/rollouts", &text));
        let uri = bodies
            .iter()
            .map(|(u, _)| *u)
            .find(|u| *u == uri)
            .unwrap_or("/api/rollouts");
        let (status, answer, mime) = rt.block_on(raw(
            &app,
            "POST",
            uri,
            Some(body.to_string()),
            "application/json",
        ));
        assert!(
            !status.is_server_error() || status == StatusCode::SERVICE_UNAVAILABLE,
            "{status} for {uri} {body:?}: {}",
            String::from_utf8_lossy(&answer)
        );
        if !status.is_success() {
            assert!(mime.starts_with("application/json"), "{status} {mime}");
            let v: serde_json::Value = serde_json::from_slice(&answer).expect("JSON");
            assert!(v["code"].is_string() && v["message"].is_string(), "{v}");
        }
        status.is_success()
    });
}
