//! Uploaded layouts on disk: one file per layout under a server-made id,
//! written atomically (temporary file, fsync, rename) so a crash never leaves
//! half a layout, and read back at start-up.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Upload ids: `u-` and 16 hex digits of the text's hash, so the same text
/// uploaded twice is one layout.
pub fn upload_id(world: &str, text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in world.bytes().chain([0]).chain(text.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("u-{h:016x}")
}

#[derive(Debug, Clone)]
pub struct Store {
    dir: PathBuf,
}

/// One stored upload: its id, the name its uploader gave, and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    pub id: String,
    pub name: String,
    pub text: String,
}

impl Store {
    /// Uses (and creates) `dir/<world>/`.
    pub fn open(dir: &Path, world: &str) -> std::io::Result<Self> {
        let dir = dir.join(world);
        std::fs::create_dir_all(&dir)?;
        Ok(Self { dir })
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
                let id = path.file_stem()?.to_str()?.to_string();
                if path.extension()? != "txt" || !id.starts_with("u-") {
                    return None;
                }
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

    /// Writes an upload (its name on the first line, then the text).
    pub fn save(&self, s: &Stored) -> std::io::Result<()> {
        let path = self.dir.join(format!("{}.txt", s.id));
        let tmp = self.dir.join(format!(".{}.tmp", s.id));
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(s.name.as_bytes())?;
            f.write_all(b"\n")?;
            f.write_all(s.text.as_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, &path)?;
        // The rename itself is durable once the folder is synced.
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }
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
}
