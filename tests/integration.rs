//! End-to-end tests of the real `sap` binary: one integration-test binary,
//! its modules named after what they guard.

mod bad_input;
mod browser;
mod common;
mod explorer;
mod fuzz;
mod grid;
mod gridworld;
mod hardening;
mod layout;
mod nes;
mod platformer;
mod python;
mod ray;
mod reacher;
mod schemathesis;
mod shard;
mod viser;
