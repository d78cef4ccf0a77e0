//! Recorded rollouts kept by id, so that any step's frame can be scored
//! after the rollout was answered: each world keeps what it needs per state
//! (a Mario world its observation, the gridworld its state, the reacher
//! the hand's voxel), within a budget of states; the oldest go first.

use super::error::ApiError;
use serde::Deserialize;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use utoipa::ToSchema;

/// States each world keeps of its recorded rollouts: four rollouts at the
/// longest episode the server allows, or about 26 of the page's 300 steps
/// (a Mario state is about 7 KB, so at most some 56 MB a world).
pub const KEPT_STATES: usize = 8_000;

/// A step of a recorded rollout: its `id` from the rollout's answer and the
/// step (0 is the start; the last is the state after the last action).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StepRef {
    pub id: String,
    pub step: usize,
}

/// One kept rollout: its level and what the world keeps of each state.
#[derive(Debug)]
pub struct Recording<T> {
    pub level: String,
    pub states: Vec<T>,
}

#[derive(Debug)]
struct Shelf<T> {
    next: u64,
    held: usize,
    rollouts: VecDeque<(String, Arc<Recording<T>>)>,
}

/// A world's kept rollouts, newest last.
#[derive(Debug)]
pub struct Kept<T> {
    budget: usize,
    shelf: Mutex<Shelf<T>>,
}

impl<T> Default for Kept<T> {
    fn default() -> Self {
        Self::new(KEPT_STATES)
    }
}

impl<T> Kept<T> {
    pub fn new(budget: usize) -> Self {
        Self {
            budget,
            shelf: Mutex::new(Shelf {
                next: 0,
                held: 0,
                rollouts: VecDeque::new(),
            }),
        }
    }

    /// Keeps a rollout's states (dropping the oldest rollouts past the
    /// budget; one longer than the whole budget is kept alone) and names it.
    pub fn keep(&self, level: &str, states: Vec<T>) -> String {
        let mut shelf = self.shelf.lock().unwrap_or_else(|p| p.into_inner());
        while shelf.held + states.len() > self.budget {
            let Some((_, old)) = shelf.rollouts.pop_front() else {
                break;
            };
            shelf.held -= old.states.len();
        }
        shelf.next += 1;
        let id = format!("r{}", shelf.next);
        shelf.held += states.len();
        let recording = Arc::new(Recording {
            level: level.to_string(),
            states,
        });
        shelf.rollouts.push_back((id.clone(), recording));
        id
    }

    /// The kept rollout a step names, checked to be of `level` and to have
    /// that step: 404 for a step this server does not keep (the rollout
    /// dropped, of another level, or shorter).
    pub fn get(&self, at: &StepRef, level: &str) -> Result<Arc<Recording<T>>, ApiError> {
        let shelf = self.shelf.lock().unwrap_or_else(|p| p.into_inner());
        let r = shelf
            .rollouts
            .iter()
            .find(|(id, _)| *id == at.id)
            .map(|(_, r)| r.clone())
            .ok_or_else(|| {
                ApiError::not_found(format!(
                    "no kept rollout `{}` (the server keeps the newest {} states' worth; run it again)",
                    at.id, self.budget
                ))
            })?;
        // Not a step this server has: the rollout is of another level, or shorter.
        if r.level != level {
            return Err(ApiError::not_found(format!(
                "rollout `{}` is of level `{}`, not `{level}`",
                at.id, r.level
            )));
        }
        if at.step >= r.states.len() {
            return Err(ApiError::not_found(format!(
                "rollout `{}` has steps 0..={}, not {}",
                at.id,
                r.states.len() - 1,
                at.step
            )));
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_rollouts_go_first_and_steps_are_checked() {
        let kept = Kept::new(10);
        let a = kept.keep("train", vec![0; 4]);
        let b = kept.keep("train", vec![1; 4]);
        let at = |id: &str, step| StepRef {
            id: id.into(),
            step,
        };
        assert_eq!(kept.get(&at(&a, 3), "train").expect("kept").states[3], 0);
        // Past the end, or of another level: not a step kept here.
        assert_eq!(
            kept.get(&at(&a, 4), "train")
                .err()
                .map(|e| e.status.as_u16()),
            Some(404)
        );
        assert_eq!(
            kept.get(&at(&a, 0), "caves")
                .err()
                .map(|e| e.status.as_u16()),
            Some(404)
        );
        // A third does not fit beside both: the oldest goes.
        let c = kept.keep("caves", vec![2; 4]);
        assert_eq!(
            kept.get(&at(&a, 0), "train")
                .err()
                .map(|e| e.status.as_u16()),
            Some(404)
        );
        assert_eq!(kept.get(&at(&b, 0), "train").expect("kept").states[0], 1);
        assert_eq!(kept.get(&at(&c, 0), "caves").expect("kept").states[0], 2);
        // One longer than the budget is kept alone.
        let d = kept.keep("keep", vec![3; 12]);
        assert_eq!(
            kept.get(&at(&b, 0), "train")
                .err()
                .map(|e| e.status.as_u16()),
            Some(404)
        );
        assert_eq!(
            kept.get(&at(&d, 11), "keep").expect("kept").states.len(),
            12
        );
        assert_ne!(a, b);
    }
}
