//! The reacher's layout parser (JSON): a layout or located problems.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sap_envs::reacher::{ReacherConfig, parse_layout};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Err(problems) = parse_layout(text, &ReacherConfig::default()) {
        assert!(!problems.is_empty());
    }
});
