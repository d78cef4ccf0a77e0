//! Helpers: run the binary, make scratch folders, read reports.

use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

pub fn sap(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_sap"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the sap binary runs")
}

/// Runs `sap` and insists it succeeded.
pub fn sap_ok(args: &[&str]) -> Output {
    let out = sap(args);
    assert!(
        out.status.success(),
        "sap {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `sap`, insists it failed cleanly, and returns its one-line error.
pub fn sap_err(args: &[&str]) -> String {
    let out = sap(args);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(
        out.status.code(),
        Some(1),
        "sap {args:?} should exit 1; stderr: {stderr}"
    );
    assert!(
        !stderr.contains("panicked"),
        "sap {args:?} panicked: {stderr}"
    );
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected a one-line error, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    lines[0].to_string()
}

/// A fresh scratch folder under the target directory, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let dir =
            Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch folder");
        Self(dir)
    }

    pub fn path(&self, name: &str) -> String {
        self.0.join(name).display().to_string()
    }

    pub fn write(&self, name: &str, text: &str) -> String {
        std::fs::write(self.0.join(name), text).expect("write scratch file");
        self.path(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn json(path: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Checkpoint `dir/stem.safetensors` as the JSON it stands for (configs,
/// report and weights in place).
pub fn checkpoint(dir: &str, stem: &str) -> serde_json::Value {
    let path = format!("{dir}/{stem}.safetensors");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    sap_models::weights::decode(&bytes).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The report row for `method` on `level`.
pub fn row<'a>(report: &'a serde_json::Value, method: &str, level: &str) -> &'a serde_json::Value {
    report["rows"]
        .as_array()
        .and_then(|rows| {
            rows.iter()
                .find(|r| r["method"] == method && r["level"] == level)
        })
        .unwrap_or_else(|| panic!("no row for {method} on {level}"))
}

pub fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

/// `sap serve` on a free loopback port, with `args` after `serve`; stopped when dropped.
pub struct Served {
    child: Child,
    /// `http://127.0.0.1:PORT/`, as the server printed it.
    pub url: String,
}

impl Served {
    pub fn start(configure: impl FnOnce(&mut Command)) -> Self {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sap"));
        cmd.args(["serve", "--addr", "127.0.0.1:0"]);
        configure(&mut cmd);
        let mut child = cmd
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .spawn()
            .expect("sap serve starts");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("its stdout"))
            .read_line(&mut line)
            .expect("sap serve prints its URL");
        let url = line
            .trim()
            .strip_prefix("SAP Explorer at ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        Self { child, url }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
