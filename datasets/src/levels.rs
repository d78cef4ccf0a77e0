//! The level layouts we ship, compiled into the binary so every command finds
//! them wherever it runs:
//! - our own (`datasets/levels/`, canonical format): `train` is the default
//!   training level; `caves` (underground) and `keep` (castle) are the default
//!   unseen levels, with other configurations and themes;
//! - the original game's, from VGLC (`datasets/levels/vglc/`, MIT, see its
//!   `SOURCE.md`): `mario-W-S` (Processed, the paper's experiment) and
//!   `mario-multi-W-S` (Multi-layer structural layer, which keeps the enemies'
//!   kinds).

use sap_envs::level::{self, Format, Level};
use std::path::{Path, PathBuf};

/// `(name, canonical text)` of each of our own layouts, training level first.
pub const SHIPPED: [(&str, &str); 3] = [
    ("train", include_str!("../levels/train.txt")),
    ("caves", include_str!("../levels/caves.txt")),
    ("keep", include_str!("../levels/keep.txt")),
];

pub const TRAIN: &str = "train";
pub const TEST: [&str; 2] = ["caves", "keep"];

/// One shipped VGLC layout: its name, its file's text and that file's format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VglcLevel {
    pub name: &'static str,
    pub text: &'static str,
    pub format: Format,
}

macro_rules! vglc {
    ($folder:literal, $prefix:literal, $format:expr, [$($stage:literal),+ $(,)?]) => {
        [$(VglcLevel {
            name: concat!($prefix, $stage),
            text: include_str!(concat!("../levels/vglc/", $folder, "/mario-", $stage, ".txt")),
            format: $format,
        }),+]
    };
}

/// VGLC Processed (every enemy is `E`): the paper's training and test levels.
pub const VGLC_PROCESSED: [VglcLevel; 15] = vglc!(
    "processed",
    "mario-",
    Format::VglcProcessed,
    [
        "1-1", "1-2", "1-3", "2-1", "3-1", "3-3", "4-1", "4-2", "5-1", "5-3", "6-1", "6-2", "6-3",
        "7-1", "8-1"
    ]
);

/// VGLC Multi-layer, structural layer (goombas, koopas, piranha plants ... apart).
pub const VGLC_MULTI_LAYER: [VglcLevel; 13] = vglc!(
    "multi-layer",
    "mario-multi-",
    Format::VglcMultiLayer,
    [
        "1-1", "2-1", "3-1", "3-2", "4-1", "5-1", "5-2", "6-1", "6-2", "7-1", "8-1", "8-2", "8-3"
    ]
);

/// Every VGLC layout shipped, Processed first.
pub fn vglc() -> impl Iterator<Item = &'static VglcLevel> {
    VGLC_PROCESSED.iter().chain(&VGLC_MULTI_LAYER)
}

/// Every shipped layout's name: ours, then VGLC's.
pub fn names() -> impl Iterator<Item = &'static str> {
    SHIPPED
        .iter()
        .map(|(n, _)| *n)
        .chain(vglc().map(|l| l.name))
}

/// A shipped layout by name (ours or VGLC's).
pub fn shipped(name: &str) -> Option<Level> {
    if let Some((_, text)) = SHIPPED.iter().find(|(n, _)| *n == name) {
        return level::parse(text, name, Some(Format::Canonical)).ok();
    }
    let l = vglc().find(|l| l.name == name)?;
    level::parse(l.text, name, Some(l.format)).ok()
}

/// Set (to anything but `0`) where `../shared` must be present: CI sets it.
pub const SHARED_TESTS_VAR: &str = "SAP_SHARED_TESTS";

/// The Mario-AI-Framework layouts in `../shared/levels` (next to the
/// checkout), for tests. They have no licence, so they are never shipped: the
/// one way tests reach `../shared`. `None` where the folder is absent (a user's
/// clone), unless [`SHARED_TESTS_VAR`] is set, which makes absence a failure.
pub fn mario_ai_framework_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/levels/mario-ai-framework/original");
    if dir.is_dir() {
        return Some(dir);
    }
    let required = std::env::var(SHARED_TESTS_VAR).is_ok_and(|v| v != "0");
    assert!(
        !required,
        "{}: missing, and {SHARED_TESTS_VAR} requires it",
        dir.display()
    );
    eprintln!("skipped: {} is absent", dir.display());
    None
}

/// The 15 Mario-AI-Framework layout files, sorted (`lvl-N` is the N-th of
/// [`VGLC_PROCESSED`]), where present.
pub fn mario_ai_framework_files() -> Option<Vec<PathBuf>> {
    let dir = mario_ai_framework_dir()?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    assert_eq!(files.len(), 15, "{}", dir.display());
    Some(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_layout_parses_under_its_name() {
        for name in names() {
            let l = shipped(name).unwrap_or_else(|| panic!("{name} parses"));
            assert_eq!(l.name, name);
            assert!(
                l.width >= 140,
                "{name} is a full-length level ({})",
                l.width
            );
        }
        assert_eq!(names().count(), 3 + 15 + 13);
        assert!(shipped("nowhere").is_none());
    }

    /// The copies are VGLC's files as published: 14 rows, no CR (Processed
    /// files end with `\n`, some Multi-layer ones do not), and the formats
    /// the parser detects on its own.
    #[test]
    fn vglc_copies_are_whole_and_detected_in_their_format() {
        for l in vglc() {
            assert!(!l.text.contains('\r'), "{}", l.name);
            if l.format == Format::VglcProcessed {
                assert!(l.text.ends_with('\n'), "{}", l.name);
            }
            assert_eq!(l.text.lines().count(), 14, "{}", l.name);
            let detected = level::parse(l.text, l.name, None).expect("parses");
            let given = level::parse(l.text, l.name, Some(l.format)).expect("parses");
            assert_eq!(detected, given, "{} is detected as {:?}", l.name, l.format);
        }
        let w = |n| shipped(n).expect("shipped").width;
        // Widths from `../shared/levels/README.md`.
        assert_eq!(
            (w("mario-1-1"), w("mario-2-1"), w("mario-8-1")),
            (202, 197, 373)
        );
        assert_eq!(w("mario-multi-3-2"), 208);
    }

    /// Every real layout (VGLC's shipped copies, and Mario-AI-Framework's
    /// where present) is detected in its own format, and the canonical print
    /// parses back to the same level.
    #[test]
    fn every_real_layout_is_detected_and_round_trips() {
        let mut texts: Vec<(String, String, Format)> = vglc()
            .map(|l| (l.name.to_string(), l.text.to_string(), l.format))
            .collect();
        for f in mario_ai_framework_files().unwrap_or_default() {
            let text = std::fs::read_to_string(&f).expect("readable");
            texts.push((f.display().to_string(), text, Format::MarioAi));
        }
        for (name, text, format) in texts {
            assert_eq!(level::detect(&text), format, "{name}");
            let l = level::parse(&text, "x", None).unwrap_or_else(|p| panic!("{name}: {p:?}"));
            assert!(l.width >= 100, "{name}");
            assert_eq!(parse_canonical(&l), Ok(l), "{name}");
        }
    }

    fn parse_canonical(l: &Level) -> Result<Level, Vec<level::Problem>> {
        level::parse(&l.to_canonical(), "x", None)
    }

    /// Every real layout plays, and a search of the movement (no enemies, no
    /// sticky actions) finds its exit.
    #[test]
    fn every_real_layout_has_a_reachable_exit() {
        use sap_envs::platformer::{Layout, PlatformerConfig, TILE, reach};
        let mut levels: Vec<Level> = vglc().map(|l| shipped(l.name).expect("parses")).collect();
        for f in mario_ai_framework_files().unwrap_or_default() {
            let text = std::fs::read_to_string(&f).expect("readable");
            levels.push(level::parse(&text, &f.display().to_string(), None).expect("valid"));
        }
        let config = PlatformerConfig {
            sticky: 0.0,
            ..Default::default()
        };
        let mut unreachable = vec![];
        for level in levels {
            let name = level.name.clone();
            let layout = Layout::new(level);
            let r = reach::exit_reachable(&layout, &config, 200_000);
            if !r.reachable {
                unreachable.push(format!(
                    "{name}: best x {} of {}",
                    r.best_x,
                    layout.exit_column * TILE
                ));
            }
        }
        assert!(unreachable.is_empty(), "{unreachable:#?}");
    }

    #[test]
    fn the_world_on_a_real_layout_honours_the_env_contract() {
        use sap_envs::platformer::{Platformer, PlatformerConfig};
        let level = shipped("mario-1-1").expect("shipped");
        let make = || {
            Platformer::new(
                level.clone(),
                PlatformerConfig {
                    max_steps: 300,
                    ..Default::default()
                },
            )
            .expect("config")
        };
        sap_envs::conformance::check(make, &[0, 1, 7]).expect("conformance");
    }

    /// Tests reach `../shared` through [`mario_ai_framework_dir`] alone, so
    /// a clone without it passes and CI (which sets [`SHARED_TESTS_VAR`])
    /// cannot skip them: no other source names that folder in code.
    #[test]
    fn only_the_gated_helper_reads_the_shared_folder() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut offenders = vec![];
        let mut stack = vec![root.clone()];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).expect("readable").flatten() {
                let p = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                if p.is_dir() {
                    if !name.starts_with('.') && name != "target" && name != "node_modules" {
                        stack.push(p);
                    }
                    continue;
                }
                let code = ["rs", "mjs", "js", "py", "sh"];
                if !p.extension().is_some_and(|x| code.iter().any(|c| x == *c)) {
                    continue;
                }
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let in_code = text
                    .lines()
                    .filter(|l| {
                        !l.trim_start().starts_with("//") && !l.trim_start().starts_with('#')
                    })
                    .any(|l| {
                        l.contains("shared/levels")
                            || l.contains("\"../shared")
                            || l.contains("../../shared")
                    });
                if in_code && !p.ends_with("datasets/src/levels.rs") {
                    offenders.push(p.display().to_string());
                }
            }
        }
        assert!(
            offenders.is_empty(),
            "read ../shared without the gate: {offenders:?}"
        );
    }
}
