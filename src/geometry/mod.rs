//! Geometry that the simulator, the surfaces and the planners share: triangle meshes and their
//! mass properties and repair, mesh files, rigid poses and surface sampling.
pub mod grid_index;
pub mod io;
pub mod mesh;
pub mod pose;
pub mod primitives;
pub mod repair;
pub mod sampling;

pub use mesh::{MassProperties, TriMesh};
pub use pose::Pose;
pub use repair::{repair, RepairReport};
