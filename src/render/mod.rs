//! Pictures of an episode without a GPU: a software rasteriser ([`raster`]) and what an
//! exploration frame shows ([`scene`]). `render_mode="rgb_array"` of the env is drawn here.
pub mod raster;
pub mod scene;

pub use raster::{Camera, Frame};
pub use scene::{draw, RenderOptions, SceneView};
