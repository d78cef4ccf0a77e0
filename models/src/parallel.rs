//! A second thread for the planner's short batches.
//!
//! One MPC decision runs about twenty network batches of a few hundred
//! microseconds each, with serial work between them. Starting a thread per
//! batch, or waking a pool's sleeping worker, costs 50 to 300 us on a
//! virtual machine whose idle core must be woken by the host: as much as the
//! half batch it would take over. So one helper thread stays awake
//! (yielding to any thread that shares its core) for a short while after each
//! task, and the two threads claim a batch's items one by one, so a helper
//! that comes late only takes fewer of them.

use std::any::Any;
use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

/// How long the helper keeps looking for work after a task before it sleeps:
/// longer than the serial gaps inside a decision and between decisions.
const STAY_AWAKE: Duration = Duration::from_millis(2);

/// A helper's share of a [`for_each`]: it claims items until none is left
/// (and catches their panics), so running it late or never is harmless.
type Task = Box<dyn FnOnce() + Send>;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

struct Queue {
    tasks: Mutex<VecDeque<Task>>,
    waiting: AtomicUsize,
    wake: Condvar,
}

impl Queue {
    fn pop(&self) -> Option<Task> {
        let task = lock(&self.tasks).pop_front();
        if task.is_some() {
            self.waiting.fetch_sub(1, Ordering::AcqRel);
        }
        task
    }

    /// The helper's loop: run tasks; after each, look for more for [`STAY_AWAKE`], then sleep.
    fn serve(&self) {
        loop {
            let since = Instant::now();
            // Yielding, not spinning: a thread that shares this core runs first.
            while self.waiting.load(Ordering::Acquire) == 0 && since.elapsed() < STAY_AWAKE {
                std::thread::yield_now();
            }
            if let Some(task) = self.pop() {
                task();
                continue;
            }
            let mut tasks = lock(&self.tasks);
            while tasks.is_empty() {
                tasks = self
                    .wake
                    .wait(tasks)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        }
    }
}

/// The helper, started on first use; `None` if no thread could be started.
fn queue() -> Option<&'static Queue> {
    static QUEUE: OnceLock<Option<&'static Queue>> = OnceLock::new();
    *QUEUE.get_or_init(|| {
        let q: &'static Queue = Box::leak(Box::new(Queue {
            tasks: Mutex::new(VecDeque::new()),
            waiting: AtomicUsize::new(0),
            wake: Condvar::new(),
        }));
        std::thread::Builder::new()
            .name("sap-helper".into())
            .spawn(move || q.serve())
            .ok()
            .map(|_| q)
    })
}

/// How far a [`for_each`] has got, shared by the two threads.
struct Progress {
    next: AtomicUsize,
    done: AtomicUsize,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

impl Progress {
    /// Claims and runs items until none is left.
    fn work(&self, count: usize, work: &(dyn Fn(usize) + Send + Sync)) {
        loop {
            let i = self.next.fetch_add(1, Ordering::AcqRel);
            if i >= count {
                return;
            }
            if let Err(e) = catch_unwind(AssertUnwindSafe(|| work(i))) {
                lock(&self.panic).get_or_insert(e);
            }
            self.done.fetch_add(1, Ordering::AcqRel);
        }
    }
}

/// Runs `work(i)` for every `i < count`, on the caller and the helper at
/// once, each claiming the next item as it finishes one; returns when all
/// are done. A helper that wakes late (or is descheduled) costs at most the
/// item it holds. A panic in any item is raised here, after the others.
pub fn for_each(count: usize, work: Arc<dyn Fn(usize) + Send + Sync>) {
    let progress = Arc::new(Progress {
        next: AtomicUsize::new(0),
        done: AtomicUsize::new(0),
        panic: Mutex::new(None),
    });
    if count > 1
        && let Some(queue) = queue()
    {
        let (p, w) = (progress.clone(), work.clone());
        queue.waiting.fetch_add(1, Ordering::AcqRel);
        lock(&queue.tasks).push_back(Box::new(move || p.work(count, &*w)));
        queue.wake.notify_one();
    }
    progress.work(count, &*work);
    while progress.done.load(Ordering::Acquire) < count {
        std::thread::yield_now();
    }
    if let Some(e) = lock(&progress.panic).take() {
        resume_unwind(e);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_exactly_once() {
        for count in [0, 1, 2, 7, 300] {
            let hits: Arc<Vec<AtomicUsize>> =
                Arc::new((0..count).map(|_| AtomicUsize::new(0)).collect());
            let h = hits.clone();
            for_each(
                count,
                Arc::new(move |i| {
                    h[i].fetch_add(1, Ordering::Relaxed);
                }),
            );
            assert!(
                hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                "count {count}"
            );
        }
    }

    #[test]
    fn a_panic_in_any_item_reaches_the_caller_and_the_helper_survives() {
        for bad in [0, 5, 63] {
            let r = catch_unwind(|| {
                for_each(64, Arc::new(move |i| assert_ne!(i, bad, "item {i} failed")));
            });
            assert!(r.is_err());
        }
        let sum = Arc::new(AtomicUsize::new(0));
        let s = sum.clone();
        for_each(
            100,
            Arc::new(move |i| {
                s.fetch_add(i, Ordering::Relaxed);
            }),
        );
        assert_eq!(sum.load(Ordering::Relaxed), 4950);
    }
}
