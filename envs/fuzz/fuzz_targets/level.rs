//! The platformer's level parser, every legend: the first byte picks the
//! legend (or detection), the rest is the text. Every input must give a
//! level or at most `MAX_PROBLEMS` problems, each inside the text.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sap_envs::level::{Format, MAX_PROBLEMS, parse};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let format = match pick % 5 {
        0 => None,
        1 => Some(Format::Canonical),
        2 => Some(Format::VglcProcessed),
        3 => Some(Format::VglcMultiLayer),
        _ => Some(Format::MarioAi),
    };
    if let Err(problems) = parse(text, "fuzz", format) {
        assert!(
            !problems.is_empty() && problems.len() <= MAX_PROBLEMS,
            "{} problems: {problems:?}",
            problems.len()
        );
        let lines = text.lines().count().max(1);
        for p in &problems {
            assert!(p.line <= lines + 1, "problem at line {} of {lines}", p.line);
        }
    }
});
