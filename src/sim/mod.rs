//! The rapier3d world: a fixed object, the spherical tactile probe and (later) the gripper.
pub mod gripper;
pub mod probe;
pub mod table;
pub mod table_trial;
pub mod trial;
pub mod world;

pub use probe::{Contact, MoveResult, PokeResult, Probe};
pub use world::TactileWorld;
