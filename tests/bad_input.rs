//! Bad input gets a one-line error naming the file and the problem, exit 1, no panic.

use crate::common::{Scratch, sap, sap_err, sap_ok};

#[test]
fn malformed_config_names_file_line_and_column() {
    let s = Scratch::new("bad-config");
    let cfg = s.write("broken.toml", "[env]\nsize = 8\nnoise_std = = 3\n");
    let e = sap_err(&["collect", "--config", &cfg, "--out", &s.path("o")]);
    assert!(e.contains(&format!("{cfg}:3:")), "{e}");
}

#[test]
fn unknown_and_out_of_range_fields_are_named() {
    let s = Scratch::new("bad-fields");
    let cfg = s.write("unknown.toml", "[scorer]\nlearning_rate = 0.1\n");
    let e = sap_err(&["collect", "--config", &cfg, "--out", &s.path("o")]);
    assert!(
        e.contains("unknown.toml:2:1") && e.contains("learning_rate"),
        "{e}"
    );
    let cfg = s.write("range.toml", "[env]\nsize = 0\n");
    let e = sap_err(&["collect", "--config", &cfg, "--out", &s.path("o")]);
    assert!(
        e.contains("range.toml") && e.contains("[env] size = 0"),
        "{e}"
    );
    let e = sap_err(&["eval", "--methods", "sap,magic", "--out", &s.path("o")]);
    assert!(e.contains("unknown method `magic`"), "{e}");
    // An ensemble of one is SAP itself: refused rather than trained.
    let cfg = s.write("one.toml", "[ensemble]\nmembers = 1\n");
    let e = sap_err(&[
        "collect",
        "--env",
        "platformer",
        "--config",
        &cfg,
        "--out",
        &s.path("o"),
    ]);
    assert!(
        e.contains("[ensemble] members = 1 is outside 2..=16"),
        "{e}"
    );
}

#[test]
fn missing_and_damaged_datasets_are_refused() {
    let s = Scratch::new("bad-data");
    let missing = s.path("nowhere.sapt");
    let e = sap_err(&["train", "--data", &missing, "--out", &s.path("t")]);
    assert!(e.contains(&missing) && e.contains("No such file"), "{e}");

    let garbage = s.write("garbage.sapt", "definitely not trajectories");
    let e = sap_err(&["train", "--data", &garbage, "--out", &s.path("t")]);
    assert!(e.contains(&garbage) && e.contains("bad magic"), "{e}");

    // A real dataset from a future format version.
    let cfg = s.write("small.toml", "[explore]\ntrajectories = 5\n");
    sap_ok(&["collect", "--config", &cfg, "--out", &s.path("c")]);
    let mut bytes = std::fs::read(s.0.join("c/trajectories.sapt")).expect("collected");
    bytes[8..12].copy_from_slice(&9u32.to_le_bytes());
    let future = s.path("future.sapt");
    std::fs::write(&future, &bytes).expect("write");
    let e = sap_err(&["train", "--data", &future, "--out", &s.path("t")]);
    assert!(
        e.contains(&future) && e.contains("format version 9, but this build reads version 2"),
        "{e}"
    );
}

#[test]
fn missing_or_corrupt_models_are_refused() {
    let s = Scratch::new("bad-models");
    let e = sap_err(&["eval", "--models", &s.path("none"), "--out", &s.path("e")]);
    assert!(e.contains("no such models folder"), "{e}");
    std::fs::create_dir_all(s.0.join("m")).expect("dir");
    let ckpt = s.write("m/sap.json", "{\"format\": \"sap-scorer\", \"layers\": 3}");
    let e = sap_err(&[
        "eval",
        "--models",
        &s.path("m"),
        "--methods",
        "sap",
        "--out",
        &s.path("e"),
    ]);
    assert!(
        e.contains(&ckpt) && e.contains("not a scorer checkpoint"),
        "{e}"
    );
}

#[test]
fn bad_flags_are_one_line_errors() {
    let e = sap_err(&["collect", "--env", "moon", "--out", "x"]);
    assert!(e.contains("moon"), "{e}");
    let e = sap_err(&["eval", "--episodes", "lots", "--out", "x"]);
    assert!(e.contains("lots"), "{e}");
}

#[test]
fn bench_bounds_its_repeats() {
    let e = sap_err(&["bench", "--repeats", "0", "--out", "x"]);
    assert!(e.contains("--repeats 0 is outside"), "{e}");
}

#[test]
fn levels_check_reports_file_line_column_per_problem() {
    let s = Scratch::new("levels");
    let good = s.write("good.txt", "----\nXXXX\n");
    let ragged = s.write("ragged.txt", "----\n--\nXXXX\n");
    let glyphs = s.write("glyphs.txt", "-&-~\nXXXX\n");
    let out = crate::common::sap(&["levels", "check", &good, &ragged, &glyphs]);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines,
        vec![
            format!("{ragged}:2:3: ragged row: 2 columns, the first row has 4"),
            format!("{glyphs}:1:2: unknown glyph '&' in the VGLC Processed format"),
            format!("{glyphs}:1:4: unknown glyph '~' in the VGLC Processed format"),
        ]
    );
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    sap_ok(&["levels", "check", &good]);
}

#[test]
fn levels_check_passes_every_real_layout() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/levels/vglc");
    let mut files = vec![];
    for dir in ["processed", "multi-layer"] {
        for e in std::fs::read_dir(root.join(dir)).expect("the shipped VGLC copies") {
            let path = e.expect("entry").path();
            if path.extension().is_some_and(|x| x == "txt") {
                files.push(path.display().to_string());
            }
        }
    }
    assert_eq!(files.len(), 28);
    let unlicensed = sap_datasets::levels::mario_ai_framework_files().unwrap_or_default();
    files.extend(unlicensed.iter().map(|f| f.display().to_string()));
    let mut args = vec!["levels", "check", "--reachable"];
    args.extend(files.iter().map(String::as_str));
    // Shipped layouts by name, too.
    args.extend(["mario-2-1", "mario-multi-5-1", "train"]);
    sap_ok(&args);
    // A wall no jump clears: valid, but its exit cannot be reached.
    let s = Scratch::new("unreachable");
    let mut rows = vec!["-".repeat(30); 3];
    rows.extend((0..10).map(|_| format!("{}#{}", "-".repeat(15), "-".repeat(14))));
    rows.push("X".repeat(30));
    let walled = s.write(
        "walled.txt",
        &format!("; sap-level 1\n{}\n", rows.join("\n")),
    );
    sap_ok(&["levels", "check", &walled]);
    let out = sap(&["levels", "check", "--reachable", &walled]);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with(&format!(
            "{walled}:1:30: the exit (column 30) is not reachable"
        )),
        "{stdout}"
    );
    // A canonical print checks clean too.
    let s = Scratch::new("canonical");
    let out = sap_ok(&["levels", "canonical", &files[0]]);
    let path = s.write("c.txt", &String::from_utf8_lossy(&out.stdout));
    sap_ok(&["levels", "check", "--format", "canonical", &path]);
}

#[test]
fn the_nes_backend_names_what_is_missing() {
    let s = Scratch::new("nes-bad");
    let not_a_rom = s.write("smb.nes", "not a ROM");
    let play = |stage: &str, rom: Option<&str>| {
        let mut args = vec!["play", "--env", "nes", "--level", stage, "--actions", "1"];
        if let Some(r) = rom {
            args.extend(["--rom", r]);
        }
        sap_err(&args)
    };
    let e = play("smb-9-1", None);
    assert!(e.contains("unknown stage `smb-9-1`"), "{e}");
    let e = play("smb-1-1", Some(&not_a_rom));
    assert!(
        e.contains("not a Super Mario Bros ROM: no iNES header"),
        "{e}"
    );
    let e = play("smb-1-1", Some("/nowhere.nes"));
    assert!(e.contains("cannot read the ROM /nowhere.nes"), "{e}");
    // collect and eval need the ROM too, and say so before any work.
    let out = s.path("out");
    let e = sap_err(&[
        "collect",
        "--env",
        "nes",
        "--rom",
        "/nowhere.nes",
        "--out",
        &out,
    ]);
    assert!(e.contains("cannot read the ROM /nowhere.nes"), "{e}");
    let e = sap_err(&[
        "collect", "--env", "nes", "--level", "smb-1-9", "--out", &out,
    ]);
    assert!(e.contains("unknown stage `smb-1-9`"), "{e}");
    let e = sap_err(&["collect", "--env", "nes", "--out", &out, "--rom"]);
    assert_eq!(
        e,
        "error: a value is required for '--rom <ROM>' but none was supplied"
    );
    let e = sap_err(&["train", "--env", "nes", "--data", &not_a_rom, "--out", &out]);
    assert!(e.contains("not a SAP trajectory file"), "{e}");
    // The explorer stops before listening when the real game it was asked
    // for cannot be served: a bad ROM, or networks without a ROM.
    let data = s.path("data");
    let serve = ["serve", "--addr", "127.0.0.1:0", "--data", &data];
    let e = sap_err(&[&serve[..], &["--rom", &not_a_rom]].concat());
    assert!(e.contains("not a Super Mario Bros ROM"), "{e}");
    let e = sap_err(&[&serve[..], &["--rom", "/nowhere.nes"]].concat());
    assert!(e.contains("cannot read the ROM /nowhere.nes"), "{e}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sap"))
        .args(serve)
        .args(["--nes-models", &data])
        .env_remove("SAP_SMB_ROM")
        .output()
        .expect("sap runs");
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{e}");
    assert!(
        e.contains("--nes-models needs the real game: no Super Mario Bros ROM given"),
        "{e}"
    );
}
