//! SAP's learning and planning: the scoring networks and their trainer, the
//! MPC planner, baselines, evaluation reports and checkpoints.
//!
//! Imports flow one way, from generic leaves to SAP to the worlds:
//!
//! - Leaves, used by every world: [`layer`] (layer parameters as plain
//!   arrays and their seeded initialisation), [`mlp`], [`im2col`] (a
//!   convolution as a gather and one matrix product), [`rows`] (the
//!   deduplicated input rows networks run on), [`parallel`] (the helper
//!   thread that shares a batch), [`supervised`] (the Adam loop of the
//!   dynamics models, behaviour cloning and RUDDER), [`rudder`] (RUDDER's
//!   LSTM and its MPC for any world's step features), [`error`] (the one
//!   [`Error`](error::Error) of this crate's API).
//! - SAP: [`aggregate`] (the aggregation fit: per-step scores summed over a
//!   trajectory, fitted to its terminal reward), [`scorer`] (the MLP scorer
//!   and its no-spatial ablation), [`plan`] (random-shooting MPC over any
//!   [`plan::Scorer`] and [`plan::Dynamics`]), [`eval`] (episodes, summaries,
//!   reports), [`shard`] (an evaluation split into shards and merged again),
//!   [`rollout`] (recorded episodes with each decision's
//!   candidates, for the explorer), [`checkpoint`] and [`weights`] (files).
//! - Worlds: [`gridworld`], [`platformer`] (our Mario engine and the real
//!   game: the appendix's CNNs for training and inference, the frozen-frame
//!   planner, labels and views, baselines: RUDDER's CNN, DARLA) and
//!   [`reacher`] (the voxel dynamics, RUDDER's features, the explanations
//!   the explorer draws). Each world's
//!   experiment type holds every default of its run, and each parses its
//!   method names into its own `Method` once.

/// A world's `Method` read and written as its name (its `parse` and
/// `Display`; with `name`, `Display` writes `name()`), so a config's method
/// list is parsed once, when it is read.
macro_rules! method_by_name {
    ($method:ty, name) => {
        impl std::fmt::Display for $method {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        method_by_name!($method);
    };
    ($method:ty) => {
        impl TryFrom<String> for $method {
            type Error = crate::error::Error;
            fn try_from(name: String) -> crate::error::Result<Self> {
                <$method>::parse(&name)
            }
        }

        impl From<$method> for String {
            fn from(m: $method) -> String {
                m.to_string()
            }
        }
    };
}

pub mod aggregate;
pub mod checkpoint;
pub mod error;
pub mod eval;
pub mod gridworld;
pub mod im2col;
pub mod layer;
pub mod mlp;
pub mod parallel;
pub mod plan;
pub mod platformer;
pub mod reacher;
pub mod rollout;
pub mod rows;
pub mod rudder;
pub mod scorer;
pub mod shard;
pub mod supervised;
pub mod weights;

/// The worlds SAP runs in, by the one name every flag, file header, report
/// and API request uses for each.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum World {
    /// The hidden-reward gridworld.
    Gridworld,
    /// Our Mario-like engine.
    Platformer,
    /// The 3D blocked reacher.
    Reacher,
    /// The real Super Mario Bros on the NES emulator.
    Nes,
}

impl World {
    pub const ALL: [World; 4] = [
        World::Gridworld,
        World::Platformer,
        World::Reacher,
        World::Nes,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            World::Gridworld => "gridworld",
            World::Platformer => "platformer",
            World::Reacher => "reacher",
            World::Nes => "nes",
        }
    }
}

impl std::fmt::Display for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for World {
    type Err = error::Error;
    fn from_str(name: &str) -> error::Result<World> {
        World::ALL
            .into_iter()
            .find(|w| w.name() == name)
            .ok_or_else(|| {
                error::Error::Invalid(sap_envs::Invalid(format!(
                    "unknown world `{name}` (known: {})",
                    World::ALL.map(World::name).join(", ")
                )))
            })
    }
}
