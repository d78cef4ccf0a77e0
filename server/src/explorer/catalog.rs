//! The levels one world serves, shipped and uploaded: what every world's
//! view shares (lookup, the upload flow with its checks and durable store,
//! cached pictures), so a world only says how to build and draw its levels.

use super::error::{ApiError, LayoutProblem};
use super::store::{SaveError, Store, Stored, upload_id};
use super::world::LevelSummary;
use axum::http::StatusCode;
use sap_envs::level::Problem;
use std::sync::{Arc, OnceLock, RwLock};

/// One level: its summary, its world (built once) and its picture (drawn once).
#[derive(Debug)]
pub struct Entry<W> {
    pub summary: LevelSummary,
    pub env: Arc<W>,
    png: OnceLock<Vec<u8>>,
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
                png: OnceLock::new(),
            }));
        }
        Ok(summary)
    }

    /// Re-adds every earlier upload; one that no longer builds is skipped
    /// with a warning: it must not stop the server.
    pub fn reload(&self, mut build: impl FnMut(&Stored) -> Result<Built<W>, ApiError>) {
        for s in self.store.as_ref().map(Store::load).unwrap_or_default() {
            match build(&s).and_then(|b| self.add(&s.id, b, "upload")) {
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
        self.add(&id, built, "upload")
    }

    /// Deletes an upload, from the list and the store; shipped levels stay.
    pub fn remove(&self, id: &str) -> Result<(), ApiError> {
        let e = self.entry(id)?;
        if e.summary.source != "upload" {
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
        Ok(())
    }

    /// The level's picture as PNG, drawn by `draw` the first time.
    pub fn png(
        &self,
        id: &str,
        draw: impl FnOnce(&W) -> image::RgbImage,
    ) -> Result<Vec<u8>, ApiError> {
        let e = self.entry(id)?;
        if let Some(png) = e.png.get() {
            return Ok(png.clone());
        }
        let png = super::world::png(draw(&e.env))?;
        Ok(e.png.get_or_init(|| png).clone())
    }
}
