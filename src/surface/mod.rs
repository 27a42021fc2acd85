//! Implicit surfaces from touch: the GP core, uGPIS (Section III-B), the GPIS baseline and
//! marching cubes.
pub mod gp;
pub mod gpis;
pub mod isosurface;
pub mod kernel;
pub mod kernel_sums;
pub mod marching_cubes;
mod product_grid;
pub mod thin_products;
pub mod ugpis;
pub mod vector_state;

pub use gp::{CachePrecision, ExactGp, TrainOptions, TrainReport};
pub use gpis::{Gpis, GpisParams};
pub use isosurface::{ExtractOptions, ImplicitSurface};
pub use kernel::{GpHyper, RawHyper};
pub use marching_cubes::{marching_cubes, Grid3, TriMesh};
pub use ugpis::{PointKind, Sheet, Ugpis, UgpisParams};
