//! The `sap` command line and the explorer's HTTP server (`sap serve`).
//!
//! Subcommands are thin: they parse flags and a TOML config into the typed
//! experiment structs of `sap-models`, call the library, and write run folders
//! that hold the config, seed and git revision next to their outputs.
//!
//! [`cli`] holds the clap types and, a file or folder per command family,
//! the commands: each world's (`cli::gridworld`, `cli::platformer`,
//! `cli::reacher`, `cli::nes`, `cli::probe`: `collect`, `train`, `eval`, ...)
//! and the world-free ones (`cli::levels`, `cli::serve`, `cli::report`,
//! sharded evaluations' partial reports and their merge, `cli::grid`, an
//! experiment grid as a job list, `cli::bench`, with the straightforward
//! references the fast paths are measured against, and `cli::config`). They
//! share [`args`] (the common flags, progress bars, reading a layout),
//! [`rom`] (finding the real game's ROM) and [`run`] (run folders, layered
//! TOML configs over a world's defaults). [`explorer`] is the HTTP API and
//! the page; it uses no command.

pub mod args;
pub mod cli;
pub mod explorer;
pub mod rom;
pub mod run;
