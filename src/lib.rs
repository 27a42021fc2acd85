//! fistd: the Rust core of the FIST-D tactile exploration environment.
//!
//! The crate is free of PyO3 outside [`python`], so every module tests with plain `cargo test`.
pub mod env;
pub mod error;
pub mod geometry;
pub mod grasp;
pub mod objects;
pub mod parallel;
pub mod pipeline;
mod python;
pub mod recognition;
pub mod render;
pub mod rng;
pub mod sim;
pub mod surface;

pub use error::{FistdError, Result};
