//! Recognition from touch (Section III-A): Alg. 1 augmentation, Triangle-Net descriptors and
//! inference, and scaled registration against the support set.
pub mod augment;
pub mod classifier;
pub mod descriptor;
pub mod oriented_registration;
pub mod registration;
pub mod support;
pub mod tactile_data;
pub mod touch_prediction;

pub use augment::{AugmentParams, Augmenter, MeshGraph, OrientedCloud};
