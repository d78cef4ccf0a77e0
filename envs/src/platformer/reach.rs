//! Can the exit of a level be reached at all? A search over the engine's own
//! movement (the real physics, tiles and lifts; enemies removed, since they
//! are the agent's problem, not the layout's), with the agent's five actions
//! held for whole agent steps and no sticky actions.
//!
//! Best-first on `x_pos` with states merged when they agree on position (2 px),
//! velocity (1/8 px per frame horizontally, 1/4 vertically), the jump flags and,
//! on levels with lifts, the lifts' phase; so it finds a way quickly when there
//! is one and gives up after `budget` expansions when there is none.

use super::engine::{Layout, Status, World};
use super::physics::SUB;
use super::{ACTION_NAMES, PlatformerConfig, buttons};
use std::collections::{BinaryHeap, HashSet};

/// What the search found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reach {
    pub reachable: bool,
    /// Furthest `x_pos` reached.
    pub best_x: i32,
    /// States expanded.
    pub expanded: usize,
    /// The actions of a way to the exit (empty if none was found).
    pub actions: Vec<u8>,
}

type Key = (i32, i32, i32, i32, u8, u32);

fn key(w: &World, lift_phase: u32) -> Key {
    let b = &w.body;
    let flags = u8::from(b.on_ground) | u8::from(b.jumping) << 1 | u8::from(b.a_before) << 2;
    (
        b.x / SUB / 2,
        b.y / SUB / 2,
        b.vx / (SUB / 8),
        b.vy / (SUB / 4),
        flags,
        lift_phase,
    )
}

/// Searches for a way from the start to the exit of `layout`.
pub fn exit_reachable(layout: &Layout, config: &PlatformerConfig, budget: usize) -> Reach {
    let mut layout = layout.clone();
    layout.spawns.retain(|&(_, _, t)| {
        matches!(
            t,
            crate::level::Thing::LiftHorizontal | crate::level::Thing::LiftVertical
        )
    });
    layout.cannons.clear();
    let has_lifts = !layout.spawns.is_empty();
    let period = config.creatures.lift_period.max(1);
    let phase = |w: &World| if has_lifts { (w.frame % period) / 4 } else { 0 };
    let start = layout.start_world(&config.creatures);
    // Nodes: world, parent, action.
    let mut nodes: Vec<(World, usize, u8)> = vec![(start.clone(), usize::MAX, 0)];
    let mut seen: HashSet<Key> = HashSet::new();
    seen.insert(key(&start, phase(&start)));
    let mut heap = BinaryHeap::new();
    heap.push((start.body.x, 0usize));
    let mut best_x = start.body.x / SUB;
    let mut expanded = 0;
    while let Some((_, i)) = heap.pop() {
        if expanded >= budget {
            break;
        }
        expanded += 1;
        for action in 0..ACTION_NAMES.len() {
            let mut w = nodes[i].0.clone();
            for _ in 0..config.frames_per_step {
                layout.frame(&mut w, &config.physics, &config.creatures, buttons(action));
            }
            match w.status {
                Status::Dead => continue,
                Status::Flag => {
                    let mut actions = vec![action as u8];
                    let mut j = i;
                    while j != 0 {
                        actions.push(nodes[j].2);
                        j = nodes[j].1;
                    }
                    actions.reverse();
                    return Reach {
                        reachable: true,
                        best_x: w.body.x / SUB,
                        expanded,
                        actions,
                    };
                }
                Status::Alive => {}
            }
            if seen.insert(key(&w, phase(&w))) {
                best_x = best_x.max(w.body.x / SUB);
                heap.push((w.body.x, nodes.len()));
                nodes.push((w, i, action as u8));
            }
        }
    }
    Reach {
        reachable: false,
        best_x,
        expanded,
        actions: Vec::new(),
    }
}
