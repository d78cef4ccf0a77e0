//! The levels one world serves, shipped and uploaded: what every world's
//! view shares (lookup, the upload flow with its checks and durable store,
//! cached pictures), so a world only says how to build and draw its levels.
//! The pictures are kept in memory up to [`PICTURE_CACHE_BYTES`] a world,
//! the least recently asked for dropped first (and drawn again if asked
//! again): the upload quota bounds the disk, this bounds the memory.

use super::error::{ApiError, LayoutProblem};
use super::store::{SaveError, Store, Stored, upload_id};
use super::world::{LevelSummary, UPLOAD};
use axum::http::StatusCode;
use sap_envs::level::Problem;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};

/// The level pictures one world keeps in memory, at most, bytes.
pub const PICTURE_CACHE_BYTES: usize = 64 << 20;

/// One level: its summary and its world (built once).
#[derive(Debug)]
pub struct Entry<W> {
    pub summary: LevelSummary,
    pub env: Arc<W>,
}

/// Level pictures by id, with when each was last asked for.
#[derive(Debug, Default)]
struct Pictures {
    by_id: HashMap<String, (Arc<Vec<u8>>, u64)>,
    bytes: usize,
    clock: u64,
}

impl Pictures {
    fn get(&mut self, id: &str) -> Option<Arc<Vec<u8>>> {
        self.clock += 1;
        let clock = self.clock;
        self.by_id.get_mut(id).map(|(png, used)| {
            *used = clock;
            png.clone()
        })
    }

    /// Keeps `png` (unless it alone is over `cap`), dropping the least recently used past `cap`.
    fn put(&mut self, id: &str, png: Arc<Vec<u8>>, cap: usize) {
        self.remove(id);
        if png.len() > cap {
            return;
        }
        while self.bytes + png.len() > cap {
            let Some(oldest) = self
                .by_id
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| k.clone())
            else {
                break;
            };
            self.remove(&oldest);
        }
        self.clock += 1;
        self.bytes += png.len();
        self.by_id.insert(id.to_string(), (png, self.clock));
    }

    fn remove(&mut self, id: &str) {
        if let Some((png, _)) = self.by_id.remove(id) {
            self.bytes -= png.len();
        }
    }
}

/// A level's world and size, as a world builds it from a layout.
#[derive(Debug)]
pub struct Built<W> {
    pub env: W,
    /// The level's name for people.
    pub name: String,
    pub width: usize,
    pub height: usize,
}

#[derive(Debug)]
pub struct Catalog<W> {
    world: &'static str,
    levels: RwLock<Vec<Arc<Entry<W>>>>,
    store: Option<Store>,
    pictures: Mutex<Pictures>,
}

/// A parser's problems as the API's 422.
pub fn problems(p: Vec<Problem>) -> ApiError {
    ApiError::layout(
        p.into_iter()
            .map(|p| LayoutProblem {
                line: p.line,
                col: p.col,
                field: None,
                message: p.message,
            })
            .collect(),
    )
}

impl<W> Catalog<W> {
    pub fn new(world: &'static str, store: Option<Store>) -> Self {
        Self {
            world,
            levels: RwLock::new(vec![]),
            store,
            pictures: Mutex::default(),
        }
    }

    /// Adds a level (a second one with the same id is ignored).
    pub fn add(&self, id: &str, built: Built<W>, source: &str) -> Result<LevelSummary, ApiError> {
        let summary = LevelSummary {
            id: id.to_string(),
            world: self.world.into(),
            name: built.name,
            source: source.into(),
            width: built.width,
            height: built.height,
        };
        let mut levels = self
            .levels
            .write()
            .map_err(|_| ApiError::internal("level list poisoned"))?;
        if !levels.iter().any(|e| e.summary.id == id) {
            levels.push(Arc::new(Entry {
                summary: summary.clone(),
                env: Arc::new(built.env),
            }));
        }
        Ok(summary)
    }

    /// Re-adds every earlier upload; one that no longer builds is skipped
    /// with a warning: it must not stop the server.
    pub fn reload(&self, mut build: impl FnMut(&Stored) -> Result<Built<W>, ApiError>) {
        for s in self.store.as_ref().map(Store::load).unwrap_or_default() {
            match build(&s).and_then(|b| self.add(&s.id, b, UPLOAD)) {
                Ok(_) => {}
                Err(e) => {
                    let e = e.body.message;
                    tracing::warn!(world = self.world, id = s.id, e, "skipping a stored upload")
                }
            }
        }
    }

    pub fn summaries(&self) -> Vec<LevelSummary> {
        self.levels
            .read()
            .map(|l| l.iter().map(|e| e.summary.clone()).collect())
            .unwrap_or_default()
    }

    pub fn entry(&self, id: &str) -> Result<Arc<Entry<W>>, ApiError> {
        let levels = self
            .levels
            .read()
            .map_err(|_| ApiError::internal("level list poisoned"))?;
        levels
            .iter()
            .find(|e| e.summary.id == id)
            .cloned()
            .ok_or_else(|| ApiError::not_found(format!("no {} level `{id}`", self.world)))
    }

    /// Checks the name, builds the level (`build` parses and validates),
    /// keeps its text durably and adds it; the same text again is the same level.
    pub fn upload(
        &self,
        name: &str,
        text: &str,
        build: impl FnOnce(&str) -> Result<Built<W>, ApiError>,
    ) -> Result<LevelSummary, ApiError> {
        let name = name.trim();
        let name = if name.is_empty() { "upload" } else { name };
        if name.chars().count() > 80 || name.chars().any(char::is_control) {
            return Err(ApiError::invalid(
                "a level name is at most 80 printable characters",
            ));
        }
        let id = upload_id(self.world, text);
        if let Ok(e) = self.entry(&id) {
            return Ok(e.summary.clone());
        }
        let built = build(name)?;
        if let Some(store) = &self.store {
            let stored = Stored {
                id: id.clone(),
                name: name.to_string(),
                text: text.to_string(),
            };
            store.save(&stored).map_err(|err| match err {
                SaveError::Full(..) => ApiError::new(
                    StatusCode::INSUFFICIENT_STORAGE,
                    "store_full",
                    err.to_string(),
                ),
                SaveError::Io(_) => ApiError::internal(err.to_string()),
            })?;
        }
        self.add(&id, built, UPLOAD)
    }

    /// Deletes an upload, from the list and the store; shipped levels stay.
    pub fn remove(&self, id: &str) -> Result<(), ApiError> {
        let e = self.entry(id)?;
        if e.summary.source != UPLOAD {
            return Err(ApiError::fixed_level(id));
        }
        if let Some(store) = &self.store {
            store
                .remove(id)
                .map_err(|err| ApiError::internal(format!("deleting upload `{id}`: {err}")))?;
        }
        self.levels
            .write()
            .map_err(|_| ApiError::internal("level list poisoned"))?
            .retain(|e| e.summary.id != id);
        if let Ok(mut p) = self.pictures.lock() {
            p.remove(id);
        }
        Ok(())
    }

    /// The level's picture as PNG, drawn by `draw` unless it is in the cache.
    pub fn png(
        &self,
        id: &str,
        draw: impl FnOnce(&W) -> image::RgbImage,
    ) -> Result<Vec<u8>, ApiError> {
        let e = self.entry(id)?;
        let cached = self.pictures.lock().ok().and_then(|mut p| p.get(id));
        if let Some(png) = cached {
            return Ok(png.as_ref().clone());
        }
        let png = Arc::new(super::world::png(draw(&e.env))?);
        if let Ok(mut p) = self.pictures.lock() {
            p.put(id, png.clone(), PICTURE_CACHE_BYTES);
        }
        Ok(png.as_ref().clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pictures_stay_under_the_cap_dropping_the_least_recently_used() {
        let mut p = Pictures::default();
        let png = |n: usize| Arc::new(vec![0u8; n]);
        p.put("a", png(40), 100);
        p.put("b", png(40), 100);
        assert!(p.get("a").is_some(), "a is now the most recent");
        p.put("c", png(40), 100);
        assert_eq!(p.bytes, 80);
        assert!(p.get("b").is_none(), "b was the least recently used");
        assert!(p.get("a").is_some() && p.get("c").is_some());
        p.put("huge", png(101), 100);
        assert!(
            p.get("huge").is_none(),
            "a picture over the cap is not kept"
        );
        p.put("a", png(10), 100);
        assert_eq!(p.bytes, 50, "a replaced, not added");
        p.remove("a");
        p.remove("c");
        assert_eq!((p.bytes, p.by_id.len()), (0, 0));
    }
}
