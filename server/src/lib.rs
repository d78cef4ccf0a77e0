//! The `sap` command line and the explorer's HTTP server (`sap serve`).
//!
//! Subcommands are thin: they parse flags and a TOML config into the typed
//! experiment structs of `sap-models`, call the library, and write run folders
//! that hold the config, seed and git revision next to their outputs.
//!
//! [`cli`] holds the clap types and dispatches each command to a module of
//! its own, which never imports `cli`: [`gridworld`], [`platformer`],
//! [`reacher`] and [`nes`] (a world's `collect`, `train`, `eval`, ...),
//! [`levels`], [`serve`], [`report`] (sharded evaluations' partial reports
//! and their merge), [`grid`] (an experiment grid as a job list) and [`bench`](mod@bench) (with the straightforward references
//! the fast paths are measured against). They share [`args`] (the common
//! flags, progress bars, reading a layout), [`rom`] (finding the real game's ROM), [`run`] (run folders, layered
//! TOML configs over a world's defaults) and [`config`] (`sap config`).
//! [`explorer`] is the HTTP API and the page.

pub mod args;
pub mod bench;
pub mod cli;
pub mod config;
pub mod explorer;
pub mod grid;
pub mod gridworld;
pub mod levels;
pub mod nes;
pub mod platformer;
pub mod probe;
pub mod reacher;
pub mod report;
pub mod rom;
pub mod run;
pub mod serve;
