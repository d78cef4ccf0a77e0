//! Exploration data for SAP: the noisy policies that explore a training level,
//! and the versioned on-disk store of their trajectories.
//!
//! A trajectory keeps the world's compact states (not images), the actions and
//! one terminal reward; the trainer re-cuts any view from the states through
//! the world's own [`sap_envs::ContingentView`], so nothing about a world is
//! re-implemented here. See [`store`] for the file format.
//!
//! [`explore`] holds the exploration policies and the (parallel) collection
//! loops, [`platformer`] the Mario runner and the frames it keeps, [`label`]
//! the Mario distance labels, [`levels`] the shipped layouts.

pub mod explore;
pub mod label;
pub mod levels;
pub mod platformer;
pub mod store;

pub use explore::{
    BiasedRandomWalk, CollectError, ExploreConfig, Policy, UniformRandom, collect, collect_dataset,
    collect_parallel,
};
pub use store::{Dataset, DatasetHeader, StoreError, Trajectory};
