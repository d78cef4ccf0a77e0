//! Schemathesis (`--checks all`) against `sap serve` and the OpenAPI document
//! it serves: every answer documented, in its documented shape, bad data
//! refused with a 4xx, no 5xx. Settings: `tests/schemathesis.toml`.
//!
//! It needs schemathesis 4.32.5 (`pip install schemathesis==4.32.5`); `.ci/run`
//! installs it in a venv, names it in `SAP_SCHEMATHESIS` and sets
//! `SAP_SCHEMATHESIS_TESTS=1`, which makes its absence a failure. Without
//! that variable, a machine lacking it prints that the test did not run.

use std::path::Path;
use std::process::Command;

#[test]
fn schemathesis_finds_nothing() {
    let st = std::env::var("SAP_SCHEMATHESIS").unwrap_or_else(|_| "schemathesis".into());
    let version = Command::new(&st).arg("--version").output();
    let Ok(version) = version
        .as_ref()
        .map(|o| String::from_utf8_lossy(&o.stdout).to_string())
    else {
        assert!(
            std::env::var_os("SAP_SCHEMATHESIS_TESTS").is_none(),
            "SAP_SCHEMATHESIS_TESTS is set but `{st}` does not run"
        );
        eprintln!("NOT RUN: the API contract test needs schemathesis; .ci/run installs it");
        return;
    };
    assert!(
        version.contains("4.32.5"),
        "pinned to 4.32.5, found {version}"
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scratch = tempfile::tempdir().expect("scratch folder");
    let server = crate::common::Served::start(|c| {
        c.arg("--data").arg(scratch.path());
    });
    let out = Command::new(&st)
        .arg("--config-file")
        .arg(root.join("tests/schemathesis.toml"))
        .args([
            "run",
            &format!("{}api/openapi.json", server.url),
            "--checks",
            "all",
        ])
        .args(["--max-examples", "100", "--seed", "0", "--no-color"])
        // The heaviest request (a whole Mario rollout with attribution, nine
        // decisions a step) takes seconds; the server bounds it (503 past its
        // own limit), not schemathesis's 10-second default.
        .args(["--request-timeout", "60", "--max-response-time", "60"])
        .current_dir(scratch.path())
        .output()
        .expect("schemathesis runs");
    drop(server);
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{report}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(report.contains(" passed"), "{report}");
}
