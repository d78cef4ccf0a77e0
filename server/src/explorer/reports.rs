//! Evaluation results in the page: the `report.json` files under the run
//! folder `sap serve --runs` names, listed and served parsed, so that only
//! files that are reports (and only those under the folder) are ever read.

use super::error::ApiError;
use sap_models::eval::Report;
use serde::Serialize;
use std::path::{Path, PathBuf};
use utoipa::ToSchema;

/// How deep under the run folder reports are looked for.
const MAX_DEPTH: usize = 4;
/// Reports listed at most, and the largest one read.
pub const MAX_REPORTS: usize = 200;
pub const MAX_REPORT_BYTES: u64 = 4 << 20;

/// A report found under the run folder.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct ReportInfo {
    /// Its folder relative to the run folder, `/`-separated: the name to ask for it by.
    pub path: String,
    pub bytes: u64,
}

/// Every `report.json` under `root` (sorted by path; at most [`MAX_REPORTS`]).
pub fn list(root: &Path) -> Vec<ReportInfo> {
    let mut found = vec![];
    walk(root, root, 0, &mut found);
    found.sort_by(|a, b| a.path.cmp(&b.path));
    found.truncate(MAX_REPORTS);
    found
}

fn walk(root: &Path, dir: &Path, depth: usize, found: &mut Vec<ReportInfo>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        if found.len() >= MAX_REPORTS {
            return;
        }
        let Ok(kind) = e.file_type() else { continue };
        let path = e.path();
        if kind.is_dir() && depth < MAX_DEPTH {
            walk(root, &path, depth + 1, found);
        } else if kind.is_file() && e.file_name() == "report.json" {
            let folder = dir.strip_prefix(root).unwrap_or(dir);
            let name: Vec<String> = folder
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            found.push(ReportInfo {
                path: name.join("/"),
                bytes: e.metadata().map_or(0, |m| m.len()),
            });
        }
    }
}

/// The report listed as `path`, parsed: a name not in the listing is 404
/// (so nothing outside the run folder is read), a file that is not a report 422.
pub fn read(root: &Path, path: &str) -> Result<Report, ApiError> {
    let info = list(root)
        .into_iter()
        .find(|r| r.path == path)
        .ok_or_else(|| ApiError::not_found(format!("no report `{path}` in the run folder")))?;
    if info.bytes > MAX_REPORT_BYTES {
        return Err(ApiError::invalid(format!(
            "report `{path}` is {} bytes, over {MAX_REPORT_BYTES}",
            info.bytes
        )));
    }
    let file: PathBuf = root.join(&info.path).join("report.json");
    let text = std::fs::read_to_string(&file)
        .map_err(|e| ApiError::internal(format!("reading {}: {e}", file.display())))?;
    serde_json::from_str(&text)
        .map_err(|e| ApiError::invalid(format!("`{path}/report.json` is not a report: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_are_found_under_the_folder_and_nothing_else_is_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let report = r#"{"rows": [{"env": "gridworld", "method": "sap", "level": "test-1",
            "split": "test", "episodes": 10, "metric": "return", "mean": 1.5,
            "ci95_low": 1.0, "ci95_high": 2.0}]}"#;
        for (folder, text) in [("a/eval", report), ("b", "not json"), ("", report)] {
            let d = dir.path().join(folder);
            std::fs::create_dir_all(&d).expect("dir");
            std::fs::write(d.join("report.json"), text).expect("write");
        }
        std::fs::write(dir.path().join("a/notes.json"), report).expect("write");
        let paths: Vec<String> = list(dir.path()).into_iter().map(|r| r.path).collect();
        assert_eq!(paths, ["", "a/eval", "b"]);
        let r = read(dir.path(), "a/eval").expect("a report");
        assert_eq!((r.rows.len(), r.rows[0].mean), (1, 1.5));
        assert_eq!(
            read(dir.path(), "b").err().map(|e| e.status.as_u16()),
            Some(422)
        );
        for outside in ["../x", "a", "a/notes.json", "/etc"] {
            assert_eq!(
                read(dir.path(), outside).err().map(|e| e.status.as_u16()),
                Some(404),
                "{outside}"
            );
        }
        assert!(list(&dir.path().join("missing")).is_empty());
    }
}
