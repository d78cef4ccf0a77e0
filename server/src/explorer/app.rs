//! The explorer's state: the worlds it serves, its limits and its two
//! worker pools, and how a request's work runs on them (load shedding,
//! deadlines, stopping at shutdown).

use super::error::ApiError;
use super::world::*;
use axum::http::StatusCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::sync::Semaphore;

/// Everything the server holds: the worlds, its limits, its workers.
pub struct Explorer {
    pub(super) worlds: Vec<Arc<dyn WorldView>>,
    pub limits: Limits,
    pub(super) permits: Arc<Semaphore>,
    pub(super) rollout_permits: Arc<Semaphore>,
    /// `Host` values answered (against DNS rebinding); empty: any.
    pub(super) hosts: Vec<String>,
    /// Set at shutdown: every running job is told to stop.
    pub(super) stopping: Arc<AtomicBool>,
    /// Where evaluation reports are looked for (`sap serve --runs`).
    pub(super) runs: Option<std::path::PathBuf>,
    /// Worlds this server knows but cannot serve, and why (the real game without a ROM).
    pub(super) unavailable: Vec<Unavailable>,
    /// What each loaded network was trained on.
    pub(super) cards: Vec<super::cards::ModelCard>,
}

/// A world the server cannot serve here: what it needs and how to provide it.
#[derive(Debug, Clone, serde::Serialize, utoipa::ToSchema)]
pub struct Unavailable {
    pub name: String,
    pub why: String,
}

impl std::fmt::Debug for Explorer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Explorer")
            .field("worlds", &self.worlds.len())
            .field("limits", &self.limits)
            .finish()
    }
}

impl Explorer {
    pub fn new(worlds: Vec<Arc<dyn WorldView>>, limits: Limits) -> Self {
        let pool = |n: usize| Arc::new(Semaphore::new(n.max(1)));
        Self {
            worlds,
            permits: pool(limits.workers),
            rollout_permits: pool(limits.rollout_workers),
            limits,
            hosts: vec![],
            stopping: Arc::default(),
            runs: None,
            unavailable: vec![],
            cards: vec![],
        }
    }

    /// The model cards of the networks the worlds were loaded with.
    pub fn with_cards(self, cards: Vec<super::cards::ModelCard>) -> Self {
        Self { cards, ..self }
    }

    /// Names worlds that exist but are not served here, with what would enable each.
    pub fn with_unavailable(self, unavailable: Vec<Unavailable>) -> Self {
        Self {
            unavailable,
            ..self
        }
    }

    /// Serves the evaluation reports under `dir`.
    pub fn with_runs(self, dir: std::path::PathBuf) -> Self {
        Self {
            runs: Some(dir),
            ..self
        }
    }

    /// Answers only requests whose `Host` is one of `hosts` (names, with or
    /// without a port; compared without case).
    pub fn with_hosts(self, hosts: Vec<String>) -> Self {
        let hosts = hosts.into_iter().map(|h| h.to_ascii_lowercase()).collect();
        Self { hosts, ..self }
    }

    pub(super) fn world(&self, name: &str) -> Result<Arc<dyn WorldView>, ApiError> {
        self.worlds
            .iter()
            .find(|w| w.info().name == name)
            .cloned()
            .ok_or_else(|| {
                if let Some(u) = self.unavailable.iter().find(|u| u.name == name) {
                    return ApiError::not_found(format!(
                        "world `{name}` is not served here: {}",
                        u.why
                    ));
                }
                let known: Vec<String> = self.worlds.iter().map(|w| w.info().name).collect();
                ApiError::not_found(format!("no world `{name}` (known: {})", known.join(", ")))
            })
    }

    /// Workers free now: for score maps, pictures and uploads, and for rollouts.
    pub fn free_workers(&self) -> (usize, usize) {
        (
            self.permits.available_permits(),
            self.rollout_permits.available_permits(),
        )
    }

    /// Tells every running job to stop (at shutdown).
    pub fn stop_work(&self) {
        self.stopping.store(true, Ordering::Relaxed);
    }

    /// Runs `work` on a rollout worker, waiting up to `limits.rollout_queue_ms`
    /// for one (else 503), within the request deadline (after which `work`'s
    /// stop flag is set). Rollouts are seconds of work each, so a long queue
    /// would only grow.
    pub async fn heavy<T: Send + 'static>(
        &self,
        work: impl FnOnce(&dyn Fn() -> bool) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let permit = permit(&self.rollout_permits, self.limits.rollout_queue_ms).await?;
        self.run(permit, work).await
    }

    /// As [`Explorer::heavy`], on the other pool, waiting up to
    /// `limits.queue_ms`: score maps take milliseconds, so a burst of them
    /// queues instead of being refused.
    pub async fn queued<T: Send + 'static>(
        &self,
        work: impl FnOnce(&dyn Fn() -> bool) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let permit = permit(&self.permits, self.limits.queue_ms).await?;
        self.run(permit, work).await
    }

    pub(super) async fn run<T: Send + 'static>(
        &self,
        permit: tokio::sync::OwnedSemaphorePermit,
        work: impl FnOnce(&dyn Fn() -> bool) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let stop = StopOnDrop(Arc::new(AtomicBool::new(false)));
        let (flag, stopping) = (stop.0.clone(), self.stopping.clone());
        let task = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            work(&|| flag.load(Ordering::Relaxed) || stopping.load(Ordering::Relaxed))
        });
        let deadline = Duration::from_secs(self.limits.timeout_secs);
        match tokio::time::timeout(deadline, task).await {
            Ok(Ok(result)) => result,
            Ok(Err(e)) => Err(ApiError::internal(format!("the worker failed: {e}"))),
            Err(_) => {
                stop.0.store(true, Ordering::Relaxed);
                Err(ApiError::new(
                    StatusCode::SERVICE_UNAVAILABLE,
                    "timeout",
                    format!("the request took longer than {deadline:?}"),
                ))
            }
        }
    }
}

/// Tells the work to stop when the request stops waiting for it: at its
/// deadline, or when its client goes away and hyper drops the request.
struct StopOnDrop(Arc<AtomicBool>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// A worker of `pool`, if one is free within `wait_ms`.
pub(super) async fn permit(
    pool: &Arc<Semaphore>,
    wait_ms: u64,
) -> Result<tokio::sync::OwnedSemaphorePermit, ApiError> {
    let wait = Duration::from_millis(wait_ms);
    tokio::time::timeout(wait, pool.clone().acquire_owned())
        .await
        .map_err(|_| ApiError::busy())?
        .map_err(|_| ApiError::busy())
}
