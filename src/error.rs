//! The crate's one error type. Every fallible public function returns [`Result`]; the Python
//! bindings map each variant to the matching Python exception (see `python/errors.rs`).
use thiserror::Error;

/// What went wrong, worded so that the message alone tells the user what is valid.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FistdError {
    /// An argument is out of its domain (NaN, negative size, wrong shape, unknown option...).
    /// Maps to `ValueError`.
    #[error("{0}")]
    InvalidArgument(String),
    /// A lookup by name failed (unknown object id). Maps to `KeyError`.
    #[error("{0}")]
    UnknownKey(String),
    /// A mesh is empty, non-finite or degenerate. Maps to `ValueError`.
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),
    /// A file could not be read or written. Maps to `OSError`.
    #[error("{0}")]
    Io(String),
    /// A numerical routine failed even after its fallbacks (e.g. Cholesky with maximal jitter).
    /// Maps to `RuntimeError`.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// An operation was called in a state that does not allow it (e.g. step before reset).
    /// Maps to `RuntimeError`.
    #[error("{0}")]
    InvalidState(String),
}

/// Shorthand used throughout the crate.
pub type Result<T, E = FistdError> = std::result::Result<T, E>;

/// Builds an [`FistdError::InvalidArgument`] with `format!` syntax.
#[macro_export]
macro_rules! invalid_arg {
    ($($t:tt)*) => { $crate::error::FistdError::InvalidArgument(format!($($t)*)) };
}

/// Returns early with [`FistdError::InvalidArgument`] unless the condition holds.
#[macro_export]
macro_rules! ensure_arg {
    ($cond:expr, $($t:tt)*) => {
        // `!(x > 0.0)` is deliberate: it also rejects NaN.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !($cond) {
            return Err($crate::invalid_arg!($($t)*).into());
        }
    };
}
