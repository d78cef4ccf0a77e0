//! The gridworld's layout parser: a layout or bounded, located problems.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sap_envs::gridworld::parse_layout;
use sap_envs::level::MAX_PROBLEMS;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Err(problems) = parse_layout(text, 16) {
        assert!(!problems.is_empty() && problems.len() <= MAX_PROBLEMS);
        let lines = text.lines().count().max(1);
        for p in &problems {
            assert!(p.line <= lines + 1, "problem at line {} of {lines}", p.line);
        }
    }
});
