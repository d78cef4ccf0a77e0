//! Evaluation results in the page: the `report.json` files under the run
//! folder `sap serve --runs` names, listed and served parsed, so that only
//! files that are reports (and only those under the folder) are ever read:
//! a listed name is opened without following a final symlink and then
//! checked on the open file (a regular file, the same one its resolved path
//! inside the folder names), so a link swapped in after the listing leads
//! nowhere; the size is bounded on the open file too. Answers name reports
//! by their listed path, never by the server's own paths.

use super::error::ApiError;
use sap_models::eval::Report;
use serde::Serialize;
use std::io::Read as _;
use std::path::Path;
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
        // A name that is not UTF-8 cannot be asked for by its listed path: skipped.
        if e.file_name().to_str().is_none() {
            continue;
        }
        if kind.is_dir() && depth < MAX_DEPTH {
            walk(root, &path, depth + 1, found);
        } else if kind.is_file() && e.file_name() == "report.json" {
            let folder = dir.strip_prefix(root).unwrap_or(dir);
            let name: Option<Vec<&str>> = folder
                .components()
                .map(|c| c.as_os_str().to_str())
                .collect();
            let Some(name) = name else { continue };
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
    let missing = || ApiError::not_found(format!("no report `{path}` in the run folder"));
    let info = list(root)
        .into_iter()
        .find(|r| r.path == path)
        .ok_or_else(missing)?;
    let file = root.join(&info.path).join("report.json");
    let text = match read_inside(root, &file) {
        Ok(Some(text)) => text,
        Ok(None) => return Err(missing()),
        Err(Inside::TooLarge(n)) => {
            return Err(ApiError::invalid(format!(
                "report `{path}` is over {MAX_REPORT_BYTES} bytes ({n} read)"
            )));
        }
        Err(Inside::Io(e)) => {
            tracing::warn!(file = %file.display(), %e, "reading a listed report failed");
            return Err(ApiError::internal(format!(
                "reading report `{path}` failed"
            )));
        }
    };
    serde_json::from_str(&text)
        .map_err(|e| ApiError::invalid(format!("`{path}/report.json` is not a report: {e}")))
}

#[derive(Debug)]
enum Inside {
    TooLarge(u64),
    Io(std::io::Error),
}

/// The text of `file` if it is a regular file inside `root` on the open
/// descriptor (`None` if not: a symlink, or a path leading outside).
fn read_inside(root: &Path, file: &Path) -> Result<Option<String>, Inside> {
    let mut open = std::fs::OpenOptions::new();
    open.read(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::custom_flags(&mut open, libc::O_NOFOLLOW);
    let Ok(mut f) = open.open(file) else {
        return Ok(None);
    };
    let meta = f.metadata().map_err(Inside::Io)?;
    if !meta.is_file() {
        return Ok(None);
    }
    // The open file must be the one its path, resolved now, names inside the folder.
    let (Ok(root), Ok(real)) = (root.canonicalize(), file.canonicalize()) else {
        return Ok(None);
    };
    if !real.starts_with(&root) || !same_file(&meta, &real) {
        return Ok(None);
    }
    let mut bytes = Vec::new();
    let n = (&mut f)
        .take(MAX_REPORT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(Inside::Io)? as u64;
    if n > MAX_REPORT_BYTES {
        return Err(Inside::TooLarge(n));
    }
    Ok(Some(String::from_utf8_lossy(&bytes).into_owned()))
}

#[cfg(unix)]
fn same_file(open: &std::fs::Metadata, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    std::fs::metadata(path).is_ok_and(|m| (m.dev(), m.ino()) == (open.dev(), open.ino()))
}

#[cfg(not(unix))]
fn same_file(open: &std::fs::Metadata, path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.len() == open.len() && m.is_file())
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

    #[cfg(unix)]
    #[test]
    fn a_symlink_swapped_in_after_the_listing_reads_nothing_outside() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (root, outside) = (dir.path().join("runs"), dir.path().join("secret.json"));
        let row = |mean: f64| {
            format!(
                r#"{{"rows": [{{"env": "gridworld", "method": "sap", "level": "test-1",
                "split": "test", "episodes": 10, "metric": "return", "mean": {mean},
                "ci95_low": 1.0, "ci95_high": 2.0}}]}}"#
            )
        };
        std::fs::create_dir_all(root.join("race")).expect("dir");
        std::fs::write(&outside, row(99.0)).expect("write");
        let (file, inside) = (root.join("race/report.json"), root.join("race/inside.json"));
        std::fs::write(&inside, row(1.5)).expect("write");
        std::fs::copy(&inside, &file).expect("copy");
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let swapper = {
            let (stop, file, inside, outside) =
                (stop.clone(), file.clone(), inside.clone(), outside.clone());
            std::thread::spawn(move || {
                let tmp = file.with_extension("tmp");
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let _ = std::fs::remove_file(&tmp);
                    let _ = std::os::unix::fs::symlink(&outside, &tmp);
                    let _ = std::fs::rename(&tmp, &file);
                    let _ = std::fs::copy(&inside, &tmp);
                    let _ = std::fs::rename(&tmp, &file);
                }
            })
        };
        let (mut inside_read, mut outside_read) = (0, 0);
        for _ in 0..3000 {
            if let Ok(r) = read(&root, "race") {
                if r.rows[0].mean == 99.0 {
                    outside_read += 1;
                } else {
                    inside_read += 1;
                }
            }
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        swapper.join().expect("swapper");
        assert_eq!(
            outside_read, 0,
            "served the file outside ({inside_read} inside)"
        );
        assert!(inside_read > 0, "the report itself still reads");
        // A symlink listed nowhere and a directory link leading out read nothing either.
        std::os::unix::fs::symlink(dir.path(), root.join("up")).expect("link");
        assert!(read(&root, "up").is_err());
        assert_eq!(read_inside(&root, &outside).ok().flatten(), None);
    }

    #[cfg(unix)]
    #[test]
    fn a_folder_named_in_bytes_that_are_not_utf8_is_skipped_and_nothing_is_500() {
        use std::os::unix::ffi::OsStrExt as _;
        let dir = tempfile::tempdir().expect("tempdir");
        let odd = dir.path().join(std::ffi::OsStr::from_bytes(b"run-\xff"));
        std::fs::create_dir_all(&odd).expect("dir");
        std::fs::write(odd.join("report.json"), "{}").expect("write");
        assert!(list(dir.path()).is_empty(), "{:?}", list(dir.path()));
        let e = read(dir.path(), "run-\u{fffd}").expect_err("not listed");
        assert_eq!(e.status.as_u16(), 404);
        assert!(!e.body.message.contains(&dir.path().display().to_string()));
    }
}
