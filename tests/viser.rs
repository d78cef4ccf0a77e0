//! The optional 3D view, `web/viser/reacher_view.py`, against `sap serve`
//! on the shipped networks: it builds its scene from the API's voxels, a
//! SAP rollout and the hand's sub-region scores.
//!
//! It needs Python 3 with viser (`pip install viser`); `.ci/run` installs it
//! and sets `SAP_VISER_TESTS=1`, which makes its absence a failure. Without
//! that variable, a machine lacking it prints that the test did not run.

use std::path::Path;
use std::process::Command;

#[test]
fn the_viser_view_draws_a_reacher_rollout() {
    let has_viser = Command::new("python3")
        .args(["-c", "import viser"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_viser {
        assert!(
            std::env::var_os("SAP_VISER_TESTS").is_none(),
            "SAP_VISER_TESTS is set but python3 cannot import viser"
        );
        eprintln!("NOT RUN: the viser test needs `pip install viser`; .ci/run installs it");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scratch = tempfile::tempdir().expect("scratch folder");
    let server = crate::common::Served::start(|c| {
        c.arg("--data").arg(scratch.path());
    });
    let url = server.url.clone();
    // viser's own port: a free one, found by binding and releasing it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let out = Command::new("python3")
        .arg(root.join("web/viser/reacher_view.py"))
        .args([
            "--server",
            &url,
            "--level",
            "C",
            "--samples",
            "128",
            "--check",
        ])
        .args(["--port", &port.to_string()])
        .output()
        .expect("python3 runs");
    drop(server);
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the viser view failed:\n{so}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = so
        .lines()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or_else(|| panic!("no JSON summary in:\n{so}"));
    // The table, C's three blocks and the goal plane; the hand's 26 regions.
    assert_eq!(summary["boxes"], 5, "{summary}");
    assert_eq!(summary["regions"], 26, "{summary}");
    assert_eq!(
        summary["terminated"], true,
        "SAP reaches C's goal: {summary}"
    );
    let steps = summary["steps"].as_u64().expect("steps");
    assert_eq!(summary["path"].as_u64(), Some(steps + 1));
    assert!(steps < 250, "{summary}");
    assert!(
        summary["end"][1].as_i64() >= Some(100),
        "ends at the goal plane: {summary}"
    );
}
