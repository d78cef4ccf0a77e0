//! The shipped weights open in Python: `docs/examples/score_region.py`
//! (safetensors and numpy, nothing of ours) scores sub-regions of the shipped
//! gridworld scorer to the same values as `sap`.

use sap_models::checkpoint::ScorerCheckpoint;
use sap_models::weights::WeightSource;
use std::path::Path;
use std::process::Command;

/// A Python with safetensors and numpy, or `None` where there is none and
/// `SAP_PYTHON_TESTS` (which CI sets) does not ask for one.
fn python() -> Option<String> {
    let python = std::env::var("SAP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import safetensors, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    assert!(
        std::env::var_os("SAP_PYTHON_TESTS").is_none(),
        "SAP_PYTHON_TESTS is set but {python} cannot import safetensors and numpy"
    );
    eprintln!(
        "NOT RUN: the Python weights check needs safetensors and numpy; .ci/run installs them"
    );
    None
}

#[test]
fn python_scores_a_shipped_sub_region_as_sap_does() {
    let Some(python) = python() else {
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let file = root.join("models/weights/gridworld/sap.safetensors");
    let net = ScorerCheckpoint::read(&WeightSource::Shipped("gridworld"), "sap")
        .expect("reads")
        .expect("shipped")
        .net();
    let shape = net.layout.view;
    // A view of distinct, seeded sub-regions.
    let mut rng = sap_envs::seed::rng(3);
    let view: Vec<f32> = (0..shape.len())
        .map(|_| rand::Rng::random_range(&mut rng, 0.0..1.0))
        .collect();
    let ours = net.by_action(&view);
    for (action, region) in [(0, 0), (2, 5), (net.layout.actions - 1, shape.regions - 1)] {
        let row = &view[region * shape.region_dim..(region + 1) * shape.region_dim];
        let out = Command::new(&python)
            .arg(root.join("docs/examples/score_region.py"))
            .arg(&file)
            .arg(action.to_string())
            .arg(region.to_string())
            .arg(serde_json::to_string(row).expect("json"))
            .output()
            .expect("python runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let theirs: f32 = String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .expect("a number");
        let want = ours[action][region];
        assert!(
            (theirs - want).abs() <= 1e-4 * want.abs().max(1.0),
            "action {action}, region {region}: python {theirs}, sap {want}"
        );
    }
}
