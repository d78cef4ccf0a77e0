//! The explorer: an axum server over every world's levels, learned scores
//! and rollouts, and the static page that draws them. [`router`] builds the
//! whole service, so tests drive it without a socket; [`serve`] runs it.
//!
//! CPU-heavy requests run in `spawn_blocking` behind two semaphores, one for
//! rollouts (seconds each) and one for everything else (milliseconds), so a
//! score map never waits behind rollouts: when a pool's permits stay taken
//! for a short, bounded wait a request is refused with 503 (load shedding)
//! instead of queueing without bound; each has a deadline, after which its
//! work is told to stop, as all work is when the server shuts down.

mod app;
pub mod cards;
pub mod catalog;
pub mod conn;
pub mod error;
mod extract;
pub mod gridworld;
mod guard;
pub mod kept;
mod listen;
pub mod nes;
pub mod platformer;
pub mod reacher;
pub mod reports;
mod routes;
pub mod store;
pub mod world;

pub use app::{Explorer, Unavailable};
pub use extract::{ApiJson, ApiPath, ApiQuery};
pub use guard::allowed_hosts;
pub use listen::serve;
pub use routes::{openapi_doc, router};
