//! The `sap` command line (and, later, the explorer's HTTP server).
//!
//! Subcommands are thin: they parse flags and a TOML config into the typed
//! experiment structs of `sap-models`, call the library, and write run folders
//! that hold the config, seed and git revision next to their outputs.

pub mod bench;
pub mod cli;
pub mod platformer;
pub mod run;
