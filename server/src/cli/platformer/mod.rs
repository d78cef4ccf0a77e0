//! The Mario worlds' commands (our engine's and, where they apply, the real
//! game's), a file per command family.

mod collect;
mod eval;
mod paper;
mod play;
mod setup;
mod train;

pub(crate) use collect::write_collection;
pub use collect::{collect, rl};
pub use eval::eval;
pub(crate) use eval::{Targets, models_of, targets};
pub use paper::{
    HORIZON_LEVELS, HORIZON_METHODS, REPRODUCE_TEST, REPRODUCE_TRAIN, objects, reconstruct,
    reproduce,
};
pub use play::{MAX_PLAY_FRAMES, parse_actions, play};
pub use setup::load_level;
pub(crate) use setup::{env_name, experiment};
pub use train::{CURVES, train};
