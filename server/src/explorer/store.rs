//! Uploaded layouts on disk: one file per layout under a server-made id,
//! written atomically (temporary file, fsync, rename) so a crash never leaves
//! half a layout, and read back at start-up.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Upload ids: `u-` and 16 hex digits of the text's hash, so the same text
/// uploaded twice is one layout.
pub fn upload_id(world: &str, text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in world.bytes().chain([0]).chain(text.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("u-{h:016x}")
}

/// How much one world's uploads may hold on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct Quota {
    pub max_uploads: usize,
    pub max_bytes: u64,
}

impl Default for Quota {
    fn default() -> Self {
        Self {
            max_uploads: 500,
            max_bytes: 32 << 20,
        }
    }
}

/// Why an upload was not kept.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    #[error("the upload store is full ({0} of its {1}); remove uploads from the data folder")]
    Full(String, String),
    #[error("storing the upload: {0}")]
    Io(#[from] std::io::Error),
}

#[derive(Debug, Clone)]
pub struct Store {
    dir: PathBuf,
    quota: Quota,
    /// Uploads and bytes on disk; held while writing, so concurrent saves of
    /// one text neither race on its file nor count it twice.
    usage: Arc<Mutex<(usize, u64)>>,
}

/// One stored upload: its id, the name its uploader gave, and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    pub id: String,
    pub name: String,
    pub text: String,
}

/// Temporary files are named apart per process and per save, so two writers
/// of one id never share one.
static NEXT_TMP: AtomicU64 = AtomicU64::new(0);

impl Store {
    /// Uses (and creates) `dir/<world>/` under the default [`Quota`]. Removes
    /// the temporary files a killed server left there (one server per folder).
    pub fn open(dir: &Path, world: &str) -> std::io::Result<Self> {
        let dir = dir.join(world);
        std::fs::create_dir_all(&dir)?;
        let (mut count, mut bytes, mut orphans) = (0, 0, 0);
        for e in std::fs::read_dir(&dir)?.flatten() {
            let name = e.file_name();
            let name = name.to_string_lossy();
            if name.starts_with('.') && name.ends_with(".tmp") {
                std::fs::remove_file(e.path())?;
                orphans += 1;
            } else if is_upload(&e.path()) {
                count += 1;
                bytes += e.metadata().map_or(0, |m| m.len());
            }
        }
        if orphans > 0 {
            tracing::warn!(
                ?dir,
                orphans,
                "removed unfinished uploads of an earlier run"
            );
        }
        Ok(Self {
            dir,
            quota: Quota::default(),
            usage: Arc::new(Mutex::new((count, bytes))),
        })
    }

    pub fn with_quota(self, quota: Quota) -> Self {
        Self { quota, ..self }
    }

    /// Every stored upload, oldest name first; unreadable files are skipped
    /// with a warning (they cannot be served, and must not stop the server).
    pub fn load(&self) -> Vec<Stored> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return vec![];
        };
        let mut out: Vec<Stored> = entries
            .flatten()
            .filter_map(|e| {
                let path = e.path();
                if !is_upload(&path) {
                    return None;
                }
                let id = path.file_stem()?.to_str()?.to_string();
                let text = std::fs::read_to_string(&path)
                    .map_err(|err| tracing::warn!(?path, %err, "skipping an unreadable upload"))
                    .ok()?;
                let (name, text) = text.split_once('\n')?;
                Some(Stored {
                    id,
                    name: name.to_string(),
                    text: text.to_string(),
                })
            })
            .collect();
        out.sort_by(|a, b| a.id.cmp(&b.id));
        out
    }

    /// Writes an upload (its name on the first line, then the text) unless
    /// its id is stored already; refuses one past the quota.
    pub fn save(&self, s: &Stored) -> Result<(), SaveError> {
        let path = self.dir.join(format!("{}.txt", s.id));
        let mut usage = self.usage.lock().unwrap_or_else(|p| p.into_inner());
        if path.exists() {
            return Ok(());
        }
        let size = (s.name.len() + 1 + s.text.len()) as u64;
        let (count, bytes) = *usage;
        if count >= self.quota.max_uploads {
            let q = self.quota.max_uploads;
            return Err(SaveError::Full(format!("{count} uploads"), format!("{q}")));
        }
        if bytes + size > self.quota.max_bytes {
            let q = self.quota.max_bytes;
            return Err(SaveError::Full(format!("{bytes} bytes"), format!("{q}")));
        }
        let n = NEXT_TMP.fetch_add(1, Ordering::Relaxed);
        let tmp = self
            .dir
            .join(format!(".{}.{}-{n}.tmp", s.id, std::process::id()));
        let written = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(s.name.as_bytes())?;
            f.write_all(b"\n")?;
            f.write_all(s.text.as_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, &path)
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
        }
        // The rename itself is durable once the folder is synced.
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        *usage = (count + 1, bytes + size);
        Ok(())
    }
}

impl Store {
    /// Deletes an upload's file (none there is no error: it is gone either way).
    pub fn remove(&self, id: &str) -> std::io::Result<()> {
        let path = self.dir.join(format!("{id}.txt"));
        let mut usage = self.usage.lock().unwrap_or_else(|p| p.into_inner());
        let size = match std::fs::metadata(&path) {
            Ok(m) => m.len(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(e),
        };
        std::fs::remove_file(&path)?;
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        *usage = (usage.0.saturating_sub(1), usage.1.saturating_sub(size));
        Ok(())
    }
}

fn is_upload(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "txt")
        && path
            .file_stem()
            .and_then(|s| s.to_str())
            .is_some_and(|s| s.starts_with("u-"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uploads_survive_a_reopen_and_ids_follow_the_text() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path(), "platformer").expect("open");
        let a = Stored {
            id: upload_id("platformer", "abc"),
            name: "my level".into(),
            text: "line 1\nline 2\n".into(),
        };
        store.save(&a).expect("save");
        assert_eq!(a.id, upload_id("platformer", "abc"));
        assert_ne!(a.id, upload_id("platformer", "abd"));
        assert_ne!(a.id, upload_id("reacher", "abc"));
        let again = Store::open(dir.path(), "platformer").expect("reopen");
        assert_eq!(again.load(), vec![a]);
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path().join("platformer"))
            .expect("dir")
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn concurrent_saves_of_one_text_all_succeed() {
        let dir = tempfile::tempdir().expect("tempdir");
        for round in 0..20 {
            let store = Store::open(dir.path(), "gridworld").expect("open");
            let s = Stored {
                id: upload_id("gridworld", &format!("{round}")),
                name: "same".into(),
                text: "00\n00\n".into(),
            };
            let failed: Vec<String> = std::thread::scope(|scope| {
                let saves: Vec<_> = (0..8).map(|_| scope.spawn(|| store.save(&s))).collect();
                saves
                    .into_iter()
                    .filter_map(|h| h.join().expect("no panic").err())
                    .map(|e| e.to_string())
                    .collect()
            });
            assert!(failed.is_empty(), "round {round}: {failed:?}");
        }
        let store = Store::open(dir.path(), "gridworld").expect("open");
        assert_eq!(store.load().len(), 20);
        assert_eq!(*store.usage.lock().expect("lock"), (20, 20 * 11));
    }

    #[test]
    fn orphans_are_removed_at_open_and_the_quota_holds() {
        let dir = tempfile::tempdir().expect("tempdir");
        let world = dir.path().join("reacher");
        std::fs::create_dir_all(&world).expect("dir");
        std::fs::write(world.join(".u-00.1-0.tmp"), "half").expect("orphan");
        std::fs::write(world.join("notes.md"), "kept").expect("other file");
        let quota = Quota {
            max_uploads: 2,
            max_bytes: 1 << 20,
        };
        let store = Store::open(dir.path(), "reacher")
            .expect("open")
            .with_quota(quota);
        assert!(!world.join(".u-00.1-0.tmp").exists());
        assert!(world.join("notes.md").exists());
        let save = |text: &str| {
            store.save(&Stored {
                id: upload_id("reacher", text),
                name: String::new(),
                text: text.into(),
            })
        };
        save("a").expect("first");
        save("b").expect("second");
        save("a").expect("a stored text again is no new upload");
        assert!(matches!(save("c"), Err(SaveError::Full(..))));
        // A removed upload frees its place; removing it again is no error.
        store.remove(&upload_id("reacher", "a")).expect("removes");
        store
            .remove(&upload_id("reacher", "a"))
            .expect("gone already");
        save("c").expect("room again");
        assert_eq!(store.load().len(), 2);
        let small = Store::open(dir.path(), "small")
            .expect("open")
            .with_quota(Quota {
                max_uploads: 10,
                max_bytes: 8,
            });
        let big = Stored {
            id: "u-big".into(),
            name: "n".into(),
            text: "more than eight bytes".into(),
        };
        assert!(matches!(small.save(&big), Err(SaveError::Full(..))));
        assert_eq!(small.load(), vec![]);
    }
}
