//! A second thread for the planner's short batches.
//!
//! One MPC decision runs about twenty network batches of a few hundred
//! microseconds each, with serial work between them. Starting a thread per
//! batch, or waking a pool's sleeping worker, costs 50 to 300 us on a
//! virtual machine whose idle core must be woken by the host: as much as the
//! half batch it would take over. So one helper thread stays awake (spinning)
//! for a short while after each task, and a task it has not started yet is
//! taken back and run by the caller: splitting is never slower than not.

use std::any::Any;
use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

/// How long the helper keeps looking for work after a task before it sleeps:
/// longer than the serial gaps inside a decision and between decisions.
const STAY_AWAKE: Duration = Duration::from_millis(2);

type Outcome<T> = Result<T, Box<dyn Any + Send>>;

/// A task either thread may run, whichever takes it first.
struct Slot<T> {
    job: Mutex<Option<Box<dyn FnOnce() -> T + Send>>>,
    out: Mutex<Option<Outcome<T>>>,
}

trait Task: Send + Sync {
    fn run(&self);
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl<T: Send> Task for Slot<T> {
    fn run(&self) {
        let job = lock(&self.job).take();
        if let Some(job) = job {
            let out = catch_unwind(AssertUnwindSafe(job));
            *lock(&self.out) = Some(out);
        }
    }
}

struct Queue {
    tasks: Mutex<VecDeque<Arc<dyn Task>>>,
    waiting: AtomicUsize,
    wake: Condvar,
}

impl Queue {
    fn pop(&self) -> Option<Arc<dyn Task>> {
        let task = lock(&self.tasks).pop_front();
        if task.is_some() {
            self.waiting.fetch_sub(1, Ordering::AcqRel);
        }
        task
    }

    /// The helper's loop: run tasks; spin for [`STAY_AWAKE`] after each, then sleep.
    fn serve(&self) {
        loop {
            let since = Instant::now();
            while self.waiting.load(Ordering::Acquire) == 0 && since.elapsed() < STAY_AWAKE {
                std::hint::spin_loop();
            }
            if let Some(task) = self.pop() {
                task.run();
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

/// Runs `second` on the helper while the caller runs `first`, and returns
/// both results. If the helper has not started `second` by the time `first`
/// is done, the caller runs it itself. A panic in either is raised here.
pub fn both<A, B: Send + 'static>(
    first: impl FnOnce() -> A,
    second: impl FnOnce() -> B + Send + 'static,
) -> (A, B) {
    let Some(queue) = queue() else {
        return (first(), second());
    };
    let slot = Arc::new(Slot {
        job: Mutex::new(Some(Box::new(second) as Box<dyn FnOnce() -> B + Send>)),
        out: Mutex::new(None),
    });
    queue.waiting.fetch_add(1, Ordering::AcqRel);
    lock(&queue.tasks).push_back(slot.clone());
    queue.wake.notify_one();
    let a = first();
    let job = lock(&slot.job).take();
    if let Some(job) = job {
        return (a, job());
    }
    loop {
        if let Some(out) = lock(&slot.out).take() {
            return (a, out.unwrap_or_else(|e| resume_unwind(e)));
        }
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_once_and_come_back_in_order() {
        for i in 0..200u64 {
            let (a, b) = both(|| i * 2, move || i * 3);
            assert_eq!((a, b), (i * 2, i * 3));
        }
        // Work moved to the helper comes back with the result.
        let data: Vec<u64> = (0..1000).collect();
        let (a, (b, back)) = both(
            || 7,
            move || {
                let s: u64 = data.iter().sum();
                (s, data)
            },
        );
        assert_eq!((a, b, back.len()), (7, 499_500, 1000));
    }

    #[test]
    fn a_panic_on_either_side_reaches_the_caller() {
        let r = catch_unwind(|| both(|| 1, || -> u8 { panic!("second half failed") }));
        assert!(r.is_err());
        // The helper survives and keeps working.
        assert_eq!(both(|| 1, || 2), (1, 2));
    }
}
