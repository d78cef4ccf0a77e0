//! The explorer page in real headless Chromium: `web/tests/browser.mjs` (what
//! a person does, and the screenshots), `web/tests/defects.mjs` (the fixed
//! defects, one check each), `web/tests/instrument.mjs` (the research
//! views, each against the API) and `web/tests/truth.mjs` (the paper's
//! setting one click away, links that say what they show), with Playwright against `sap serve` on the
//! shipped networks.
//!
//! It needs Debian's `chromium` and `npm install --prefix web/tests`; `.ci/run`
//! installs both and sets `SAP_BROWSER_TESTS=1`, which makes their absence a
//! failure. Without that variable, a machine lacking them prints that the test
//! did not run. `SAP_SCREENSHOTS=web/screenshots` keeps the screenshots (the
//! README's pictures); by default they go to a scratch folder.

use std::path::{Path, PathBuf};
use std::process::Command;

/// What is missing for the browser test, if anything.
fn missing(web: &Path, chromium: &Path) -> Option<String> {
    if !chromium.exists() {
        return Some(format!("{} (apt-get install chromium)", chromium.display()));
    }
    let node = Command::new("node").arg("--version").output();
    if !node.is_ok_and(|o| o.status.success()) {
        return Some("node".into());
    }
    let pw = web.join("tests/node_modules/playwright-core");
    (!pw.exists()).then(|| format!("{} (npm install --prefix web/tests)", pw.display()))
}

#[test]
fn the_page_works_in_headless_chromium() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let web = root.join("web");
    let chromium = std::env::var_os("CHROMIUM").map_or("/usr/bin/chromium".into(), PathBuf::from);
    if let Some(what) = missing(&web, &chromium) {
        assert!(
            std::env::var_os("SAP_BROWSER_TESTS").is_none(),
            "SAP_BROWSER_TESTS is set but {what} is missing"
        );
        eprintln!("NOT RUN: the browser test needs {what}; .ci/run installs it");
        return;
    }
    let scratch = tempfile::tempdir().expect("scratch folder");
    let shots = std::env::var_os("SAP_SCREENSHOTS")
        .map_or_else(|| scratch.path().join("shots"), |d| root.join(d));
    // The real game joins when its ROM is installed (in CI it is).
    let nes = crate::nes::reference();
    // An evaluation report for the page's results panel: its numbers are
    // the test's own, the plot is what is checked.
    let runs = scratch.path().join("runs/demo-eval");
    std::fs::create_dir_all(&runs).expect("runs folder");
    let rows: Vec<serde_json::Value> = [("train", "train"), ("caves", "test"), ("keep", "test")]
        .iter()
        .enumerate()
        .flat_map(|(k, (level, split))| {
            [("sap", 1.4), ("mbhp", 1.0), ("bc", 0.6)].map(|(method, f)| {
                let mean = f * 500.0 * (k + 1) as f64;
                serde_json::json!({"env": "platformer", "method": method, "level": level,
                    "split": split, "episodes": 30, "metric": "distance", "mean": mean,
                    "ci95_low": mean - 80.0, "ci95_high": mean + 80.0})
            })
        })
        .collect();
    std::fs::write(
        runs.join("report.json"),
        serde_json::json!({ "rows": rows }).to_string(),
    )
    .expect("report");
    let server = crate::common::Served::start(|c| {
        c.arg("--data").arg(scratch.path().join("data"));
        c.arg("--runs").arg(scratch.path().join("runs"));
        if let Some((_, rom)) = &nes {
            c.arg("--rom").arg(rom);
        }
    });
    let url = server.url.clone();
    // A real level (a shipped VGLC copy) that the shipped networks never saw.
    let level = root.join("datasets/levels/vglc/processed/mario-1-2.txt");
    assert!(level.exists(), "{} is present", level.display());
    let out = Command::new("node")
        .arg(web.join("tests/browser.mjs"))
        .arg(&url)
        .arg(&level)
        .arg(&shots)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("node runs");
    // The page's fixed defects, each checked as a person meets it.
    let defects = Command::new("node")
        .arg(web.join("tests/defects.mjs"))
        .arg(&url)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("node runs");
    // The research views, each checked against the API.
    let instrument = Command::new("node")
        .arg(web.join("tests/instrument.mjs"))
        .arg(&url)
        .arg(&shots)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("node runs");
    // The paper's setting and links that say what they show.
    let truth = Command::new("node")
        .arg(web.join("tests/truth.mjs"))
        .arg(&url)
        .arg(&shots)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("node runs");
    drop(server);
    let (tso, tse) = (
        String::from_utf8_lossy(&truth.stdout),
        String::from_utf8_lossy(&truth.stderr),
    );
    println!("{tso}");
    assert!(truth.status.success(), "truth checks failed:\n{tso}\n{tse}");
    for check in [
        "the paper's first",
        "one click on the header's link",
        "the drawn greedy actions are the API's",
        "Back returns",
        "follows a pasted link",
        "a level that is gone says so",
        "an unknown world says so",
        "the model card panel shows",
        "is not drawn on 2-1",
        "shows the creatures where they are",
        "does not follow to the reacher",
        "re-ticked at the same step",
        "reaches the longer rollout's last step",
        "the compared method's series",
        "gridworld's plot names its own quantity",
        "reacher's metric so far ends at the rollout's result",
        "Cancel stops waiting",
        "negative steps and seed are named",
        "placeholders fit",
        "a typed name survives",
        "Delete asks before deleting",
        "Escape closes the tooltip",
        "frame is in view",
        "does not wrap its control",
        "the panel stays beside the frame",
        "drawn at the width it is shown",
        "during a rollout the CSV is its steps",
        "the JSON is that step's map",
        "the PNG caption says what is shown",
        "the CSV has both models and their difference",
        "shows its hidden rewards beside SAP's",
        "imagination error at step",
        "a linked rollout says it is re-planned",
    ] {
        assert!(
            tso.lines()
                .any(|l| l.starts_with("ok: ") && l.contains(check)),
            "no `{check}` check in:\n{tso}"
        );
    }
    let (iso, ise) = (
        String::from_utf8_lossy(&instrument.stdout),
        String::from_utf8_lossy(&instrument.stderr),
    );
    println!("{iso}");
    assert!(
        instrument.status.success(),
        "research view checks failed:\n{iso}\n{ise}"
    );
    for check in [
        "map is the API's scores of that step's frame",
        "the plotted step scores are the API's",
        "the difference map is the API's",
        "the fixed scale holds",
        "every row of the report is plotted",
        "the deleted upload is gone",
        "the page asks for packed maps",
        "tiles are gray",
    ] {
        assert!(
            iso.lines()
                .any(|l| l.starts_with("ok: ") && l.contains(check)),
            "no `{check}` check in:\n{iso}"
        );
    }
    let (dso, dse) = (
        String::from_utf8_lossy(&defects.stdout),
        String::from_utf8_lossy(&defects.stderr),
    );
    println!("{dso}");
    assert!(
        defects.status.success(),
        "defect checks failed:\n{dso}\n{dse}"
    );
    assert!(
        dso.matches("\nok: ").count() >= 20,
        "too few defect checks ran:\n{dso}"
    );
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    println!("{so}");
    assert!(out.status.success(), "browser test failed:\n{so}\n{se}");
    for check in [
        "tooltip value",
        "animates",
        "bad upload",
        "appears in the level list",
        "gridworld tooltip value",
        "gridworld rollout reports returns",
        "uploaded gridworld layout is selected",
        "reacher tooltip value",
        "reacher rollout reports progress",
        "what the networks see",
        "names its field",
    ] {
        assert!(so.contains(check), "no `{check}` check in:\n{so}");
    }
    for shot in [
        "greedy-map",
        "heatmap-right",
        "placed-agent",
        "rollout",
        "object-grid",
        "upload-error",
        "uploaded-level",
        "gridworld-greedy",
        "gridworld-rollout",
        "reacher-greedy",
        "reacher-rollout",
        "step-scores",
        "side-by-side",
        "evaluation-results",
        "fig3c",
        "model-cards",
    ] {
        let png = shots.join(format!("{shot}.png"));
        let len = std::fs::metadata(&png).map_or(0, |m| m.len());
        assert!(len > 10_000, "{} is {len} bytes", png.display());
    }
    if nes.is_some() {
        assert!(
            so.contains("drawn on the picture it saw"),
            "no real-game check in:\n{so}"
        );
        assert!(shots.join("nes-rollout.png").exists());
    }
}
