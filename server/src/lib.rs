//! The `sap` command line and the explorer's HTTP server (`sap serve`).
//!
//! Subcommands are thin: they parse flags and a TOML config into the typed
//! experiment structs of `sap-models`, call the library, and write run folders
//! that hold the config, seed and git revision next to their outputs.

pub mod bench;
pub mod cli;
pub mod config;
pub mod explorer;
pub mod nes;
pub mod platformer;
pub mod reacher;
pub mod run;
