//! The trajectory store: exploration data on disk, loaded back bit-identical.
//!
//! # Format, version 2
//!
//! All integers little-endian.
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `SAPTRAJ\n` |
//! | 4 | format version, `u32` (this build reads and writes [`FORMAT_VERSION`]) |
//! | 4 | header length `h`, `u32` |
//! | `h` | header, UTF-8 JSON ([`DatasetHeader`]): world, level, the world's and the policy's config, seed |
//! | 8 | body length `b`, `u64` |
//! | `b` | body: `u64` length `n` of the encoded trajectories, then those `n` bytes LZ4-block-compressed ([lz4_flex]) |
//! | 8 | FNV-1a 64 hash of the body, `u64` |
//!
//! The encoded trajectories are [postcard]'s encoding of `Vec<Trajectory<S>>`,
//! where `S` is the world's `Env::State`. Compression matters for worlds whose
//! states repeat a lot from step to step (the platformer's states carry the
//! snapshots of the frames its observation stacks). Version 1 files (the same
//! layout with the encoded trajectories stored uncompressed as the body) are
//! still read.
//!
//! A [`Trajectory`] holds `T + 1` states (the state before each action and the
//! final one), `T` actions as `u16` and the terminal reward as `f32`; postcard
//! stores `f32` as its four IEEE bytes, so values load back bit for bit. The
//! body is read only after the header says which world wrote it, so a file
//! from another world or version is refused with a clear error, not misread.
//! Files are written to a temporary name and renamed, so a crash never leaves
//! a half-written dataset under the real name.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

pub const MAGIC: &[u8; 8] = b"SAPTRAJ\n";
pub const FORMAT_VERSION: u32 = 2;
/// LZ4 expands at most about 255-fold; a larger claimed size is corrupt.
const MAX_EXPANSION: u64 = 255;
/// Largest header accepted (a header is a few hundred bytes of JSON).
pub const MAX_HEADER_BYTES: u32 = 1 << 20;

/// One exploration trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory<S> {
    /// The state before each action, then the final state (`actions.len() + 1`).
    pub states: Vec<S>,
    pub actions: Vec<u16>,
    /// The single sparse reward SAP learns from.
    pub terminal_reward: f32,
    /// Whether the trajectory ended in a terminal state (not by the time limit).
    pub terminated: bool,
}

impl<S> Trajectory<S> {
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// What a dataset is: enough to rebuild the world it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetHeader {
    /// World name (`EnvSpec::name`).
    pub env: String,
    /// Level (layout) the data was collected on.
    pub level: String,
    /// The world's configuration, as the world serialises it.
    pub env_config: serde_json::Value,
    /// The exploration policy's configuration.
    pub policy: serde_json::Value,
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Dataset<S> {
    pub header: DatasetHeader,
    pub trajectories: Vec<Trajectory<S>>,
}

/// Why a dataset could not be read or written; the message starts with the path.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// (Not a `source`: the message already says it, and error chains would repeat it.)
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a SAP trajectory file (bad magic bytes)")]
    BadMagic { path: PathBuf },
    #[error("{path}: dataset format version {found}, but this build reads version {expected}")]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path}: file is truncated ({what})")]
    Truncated { path: PathBuf, what: &'static str },
    #[error("{path}: corrupt {what}: {detail}")]
    Corrupt {
        path: PathBuf,
        what: &'static str,
        detail: String,
    },
    #[error("{path}: dataset was collected in world `{found}`, expected `{expected}`")]
    WrongEnv {
        path: PathBuf,
        found: String,
        expected: String,
    },
    /// The dataset could not be encoded (a state that does not serialise).
    #[error("cannot encode the dataset: {0}")]
    Encode(String),
}

/// The body checksum (FNV-1a), for tools that write or check files.
pub fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

impl<S: Serialize + DeserializeOwned> Dataset<S> {
    /// Encodes the dataset as the bytes of the file format.
    pub fn to_bytes(&self) -> Result<Vec<u8>, StoreError> {
        let encode = |e: &dyn std::fmt::Display| StoreError::Encode(e.to_string());
        let header = serde_json::to_vec(&self.header).map_err(|e| encode(&e))?;
        let raw = postcard::to_stdvec(&self.trajectories).map_err(|e| encode(&e))?;
        let mut body = (raw.len() as u64).to_le_bytes().to_vec();
        body.extend(lz4_flex::block::compress(&raw));
        let header_len = u32::try_from(header.len()).map_err(|_| encode(&"header too large"))?;
        let mut out = Vec::with_capacity(32 + header.len() + body.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&header_len.to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(&body);
        out.extend_from_slice(&checksum(&body).to_le_bytes());
        Ok(out)
    }

    /// Writes atomically: temporary file, fsync, rename.
    pub fn write(&self, path: &Path) -> Result<(), StoreError> {
        let io = |error| StoreError::Io {
            path: path.to_path_buf(),
            error,
        };
        let bytes = self.to_bytes()?;
        let tmp = path.with_extension("tmp");
        {
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(&bytes).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a dataset written by any world, checking it came from `expected_env`.
    pub fn read(path: &Path, expected_env: &str) -> Result<Self, StoreError> {
        let bytes = std::fs::read(path).map_err(|error| StoreError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_bytes(&bytes, path, expected_env)
    }

    pub fn from_bytes(bytes: &[u8], path: &Path, expected_env: &str) -> Result<Self, StoreError> {
        let p = || path.to_path_buf();
        let mut r = Reader { bytes, at: 0, path };
        if r.take(8, "magic")? != MAGIC {
            return Err(StoreError::BadMagic { path: p() });
        }
        let version = u32::from_le_bytes(r.array("version")?);
        if version != FORMAT_VERSION && version != 1 {
            return Err(StoreError::Version {
                path: p(),
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        let header_len = u32::from_le_bytes(r.array("header length")?);
        if header_len > MAX_HEADER_BYTES {
            return Err(StoreError::Corrupt {
                path: p(),
                what: "header",
                detail: format!("length {header_len}"),
            });
        }
        let header: DatasetHeader = serde_json::from_slice(r.take(header_len as usize, "header")?)
            .map_err(|e| StoreError::Corrupt {
                path: p(),
                what: "header",
                detail: e.to_string(),
            })?;
        if header.env != expected_env {
            return Err(StoreError::WrongEnv {
                path: p(),
                found: header.env,
                expected: expected_env.to_string(),
            });
        }
        let body_len = u64::from_le_bytes(r.array("body length")?);
        let body_len = usize::try_from(body_len)
            .ok()
            .filter(|&n| n <= bytes.len())
            .ok_or(StoreError::Truncated {
                path: p(),
                what: "body",
            })?;
        let body = r.take(body_len, "body")?;
        let hash = u64::from_le_bytes(r.array("checksum")?);
        if hash != checksum(body) {
            return Err(StoreError::Corrupt {
                path: p(),
                what: "body",
                detail: "checksum mismatch".into(),
            });
        }
        if r.at != bytes.len() {
            return Err(StoreError::Corrupt {
                path: p(),
                what: "file",
                detail: "trailing bytes".into(),
            });
        }
        let corrupt = |detail: String| StoreError::Corrupt {
            path: p(),
            what: "body",
            detail,
        };
        let raw = if version == 1 {
            std::borrow::Cow::Borrowed(body)
        } else {
            let (len, packed) = body
                .split_first_chunk::<8>()
                .ok_or_else(|| corrupt("no length".into()))?;
            let len = u64::from_le_bytes(*len);
            if len > MAX_EXPANSION.saturating_mul(packed.len() as u64 + 16) {
                return Err(corrupt(format!("claims {len} bytes from {}", packed.len())));
            }
            let raw = lz4_flex::block::decompress(packed, len as usize)
                .map_err(|e| corrupt(e.to_string()))?;
            std::borrow::Cow::Owned(raw)
        };
        let trajectories: Vec<Trajectory<S>> =
            postcard::from_bytes(&raw).map_err(|e| StoreError::Corrupt {
                path: p(),
                what: "body",
                detail: e.to_string(),
            })?;
        for (i, t) in trajectories.iter().enumerate() {
            if t.states.len() != t.actions.len() + 1 || !t.terminal_reward.is_finite() {
                return Err(StoreError::Corrupt {
                    path: p(),
                    what: "trajectory",
                    detail: format!(
                        "#{i}: {} states for {} actions, reward {}",
                        t.states.len(),
                        t.actions.len(),
                        t.terminal_reward
                    ),
                });
            }
        }
        Ok(Self {
            header,
            trajectories,
        })
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], StoreError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| StoreError::Truncated {
            path: self.path.to_path_buf(),
            what,
        })?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], StoreError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::{BiasedRandomWalk, ExploreConfig, collect};
    use sap_envs::gridworld::{GridState, Gridworld, GridworldConfig, LayoutId};

    fn dataset() -> Dataset<GridState> {
        let cfg = GridworldConfig::default();
        let mut env = Gridworld::new(&cfg, LayoutId::Train).expect("valid");
        let mut p = BiasedRandomWalk::new(ExploreConfig::default());
        let trajectories = collect(&mut env, &mut p, 30, 3, &mut |_| {}).expect("collects");
        let header = DatasetHeader {
            env: "gridworld".into(),
            level: "train".into(),
            env_config: serde_json::to_value(&cfg).expect("serialises"),
            policy: serde_json::to_value(ExploreConfig::default()).expect("serialises"),
            seed: 3,
        };
        Dataset {
            header,
            trajectories,
        }
    }

    #[test]
    fn round_trip_is_bit_identical() {
        let d = dataset();
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("data.sapt");
        d.write(&path).expect("writes");
        let back = Dataset::<GridState>::read(&path, "gridworld").expect("reads");
        assert_eq!(back, d);
        for (a, b) in back.trajectories.iter().zip(&d.trajectories) {
            assert_eq!(a.terminal_reward.to_bits(), b.terminal_reward.to_bits());
        }
        assert_eq!(
            back.to_bytes().expect("encodes"),
            std::fs::read(&path).expect("file")
        );
    }

    #[test]
    fn version_1_files_are_still_read() {
        let d = dataset();
        let header = serde_json::to_vec(&d.header).expect("json");
        let body = postcard::to_stdvec(&d.trajectories).expect("postcard");
        let mut v1 = MAGIC.to_vec();
        v1.extend_from_slice(&1u32.to_le_bytes());
        v1.extend_from_slice(&(header.len() as u32).to_le_bytes());
        v1.extend_from_slice(&header);
        v1.extend_from_slice(&(body.len() as u64).to_le_bytes());
        v1.extend_from_slice(&body);
        v1.extend_from_slice(&checksum(&body).to_le_bytes());
        let back = Dataset::<GridState>::from_bytes(&v1, Path::new("v1"), "gridworld");
        assert_eq!(back.expect("reads v1"), d);
    }

    #[test]
    fn damaged_files_get_errors_naming_the_file() {
        let bytes = dataset().to_bytes().expect("encodes");
        let path = Path::new("x.sapt");
        let read = |b: &[u8]| {
            Dataset::<GridState>::from_bytes(b, path, "gridworld")
                .map(|_| ())
                .expect_err("refused")
                .to_string()
        };

        let mut v3 = bytes.clone();
        v3[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert_eq!(
            read(&v3),
            "x.sapt: dataset format version 3, but this build reads version 2"
        );
        // A body claiming to inflate far beyond what LZ4 can is refused before allocating.
        let header_end = 16 + u32::from_le_bytes(bytes[12..16].try_into().expect("4")) as usize;
        let mut bomb = bytes.clone();
        bomb[header_end + 8..header_end + 16].copy_from_slice(&u64::MAX.to_le_bytes());
        let n = bomb.len();
        let hash = checksum(&bomb[header_end + 8..n - 8]);
        bomb[n - 8..].copy_from_slice(&hash.to_le_bytes());
        assert!(read(&bomb).contains("claims"), "{}", read(&bomb));

        assert!(read(b"hello world, not a dataset").contains("bad magic"));
        assert!(read(&bytes[..bytes.len() - 3]).contains("truncated"));
        let mut flipped = bytes.clone();
        let n = flipped.len();
        flipped[n - 20] ^= 0xff;
        assert!(read(&flipped).contains("checksum"));
        let other = Dataset::<GridState>::from_bytes(&bytes, path, "platformer")
            .map(|_| ())
            .expect_err("wrong env");
        assert!(
            other
                .to_string()
                .contains("world `gridworld`, expected `platformer`")
        );
        // Every prefix is refused without a panic.
        for cut in 0..bytes.len().min(400) {
            assert!(Dataset::<GridState>::from_bytes(&bytes[..cut], path, "gridworld").is_err());
        }
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = Dataset::<GridState>::read(Path::new("/nonexistent/d.sapt"), "gridworld")
            .expect_err("missing");
        assert!(e.to_string().starts_with("/nonexistent/d.sapt: "));
    }
}
