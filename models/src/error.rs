//! The one error type of this crate's public API. Its variants say whose
//! problem it is, so a caller answers without reading the message: the
//! user's input ([`Error::Config`], [`Error::Invalid`], [`Error::Method`],
//! [`Error::UnknownNetwork`], [`Error::Unsupported`], [`Error::Data`]), a network that is not there
//! ([`Error::MissingNetwork`]), a deadline ([`Error::Stopped`]), or our
//! failure ([`Error::Internal`], [`Error::Tensor`], I/O).

use sap_datasets::CollectError;
use sap_envs::nes::NesError;
use sap_envs::{EnvError, Invalid};
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config section refuses one of its values.
    #[error("[{section}] {problem}")]
    Config {
        section: &'static str,
        problem: Invalid,
    },
    /// A value outside any config section refused: a layout, a level, a
    /// world's settings.
    #[error(transparent)]
    Invalid(#[from] Invalid),
    /// A method name the world does not evaluate.
    #[error("unknown method `{name}` (known: {known})")]
    Method { name: String, known: String },
    /// A method asked for what it does not do: a one-step probe of a
    /// planner, attribution without sub-region scores, `rudder-perfect`.
    #[error("{0}")]
    Unsupported(String),
    /// Data that does not fit: a dataset of another world, weights of
    /// another shape, too few examples.
    #[error("{0}")]
    Data(String),
    /// A method needs a network that was not trained or not loaded.
    #[error("no trained `{0}` network")]
    MissingNetwork(String),
    /// A network name the world does not train.
    #[error("unknown network `{name}` (known: {known})")]
    UnknownNetwork { name: String, known: String },
    /// Our own failure, not the input's: encoding values of our own types.
    #[error("internal: {0}")]
    Internal(String),
    /// A rollout or a job was asked to stop before its end (a deadline).
    #[error("the rollout was stopped before its end")]
    Stopped,
    /// A tensor could not be read back from the device.
    #[error("tensor read-back: {0}")]
    Tensor(String),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Nes(#[from] NesError),
    #[error(transparent)]
    Collect(#[from] CollectError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A checkpoint that cannot be read, parsed or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a scorer checkpoint: {detail}")]
    Parse { path: PathBuf, detail: String },
    #[error("{path}: {detail}")]
    Invalid { path: PathBuf, detail: String },
}

/// A weights file or folder that cannot be read or decoded.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    #[error("{0}: not a checkpoint: {1}")]
    Format(String, String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Data that does not fit, in words.
    pub fn data(message: impl Into<String>) -> Self {
        Error::Data(message.into())
    }

    /// A method asked for what it does not do, in words.
    pub fn unsupported(message: impl Into<String>) -> Self {
        Error::Unsupported(message.into())
    }

    /// Our own failure (a value of ours that would not encode), for `map_err`.
    pub fn internal(e: impl std::fmt::Display) -> Self {
        Error::Internal(e.to_string())
    }

    /// An I/O failure on `path`, for `map_err`.
    pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The one of `known` that `name` names (`name_of` gives each its name),
    /// else an unknown method listing them: how every world parses its methods.
    pub fn pick_method<M: Copy>(
        known: &[M],
        name_of: fn(M) -> &'static str,
        name: &str,
    ) -> Result<M> {
        pick(known, name_of, name).ok_or_else(|| Error::Method {
            name: name.into(),
            known: listed(known, name_of),
        })
    }

    /// [`Error::pick_method`] for network names: how every world parses its networks.
    pub fn pick_network<N: Copy>(
        known: &[N],
        name_of: fn(N) -> &'static str,
        name: &str,
    ) -> Result<N> {
        pick(known, name_of, name).ok_or_else(|| Error::UnknownNetwork {
            name: name.into(),
            known: listed(known, name_of),
        })
    }

    /// A refusal of `section`'s.
    pub fn config(section: &'static str, problem: impl Into<String>) -> Self {
        Error::Config {
            section,
            problem: Invalid(problem.into()),
        }
    }

    /// `result`'s refusal as `section`'s.
    pub fn in_section<T>(section: &'static str, result: Result<T, Invalid>) -> Result<T> {
        result.map_err(|problem| Error::Config { section, problem })
    }
}

/// The one of `known` that `name` names.
fn pick<T: Copy>(known: &[T], name_of: fn(T) -> &'static str, name: &str) -> Option<T> {
    known.iter().copied().find(|&t| name_of(t) == name)
}

/// The names of `known`, listed for an error.
fn listed<T: Copy>(known: &[T], name_of: fn(T) -> &'static str) -> String {
    let names: Vec<&str> = known.iter().map(|&t| name_of(t)).collect();
    names.join(", ")
}
