//! What an env needs of each object, built once per process and shared between env instances:
//! the model, its collision shape (BVH) and its coverage map.
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::Result;
use crate::objects::{ObjectModel, YcbLibrary};
use crate::sim::world::ObjectShape;

use super::coverage::CoverageMap;

/// An object ready for episodes.
pub struct ObjectAssets {
    /// Mesh and mass properties (object frame).
    pub model: ObjectModel,
    /// The parry trimesh.
    pub shape: ObjectShape,
    /// Coverage map for the configured radius.
    pub coverage: CoverageMap,
}

impl ObjectAssets {
    /// Builds the assets of `model` with coverage measured within `coverage_radius`.
    pub fn new(model: ObjectModel, coverage_radius: f64) -> Result<Self> {
        let shape = ObjectShape::new(&model.mesh)?;
        let coverage = CoverageMap::new(&model.mesh, coverage_radius);
        Ok(Self { model, shape, coverage })
    }
}

type Cache = Mutex<HashMap<(String, u64), Arc<ObjectAssets>>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

/// The assets of YCB object `id`, loaded on first use and cached for the process.
pub fn ycb_assets(library: &YcbLibrary, id: &str, coverage_radius: f64) -> Result<Arc<ObjectAssets>> {
    let key = (format!("{}/{id}", library.dir().display()), coverage_radius.to_bits());
    if let Some(a) = cache().lock().unwrap_or_else(|p| p.into_inner()).get(&key) {
        return Ok(a.clone());
    }
    // Built outside the lock so that two threads loading different objects do not serialise.
    let assets = Arc::new(ObjectAssets::new(library.load(id)?, coverage_radius)?);
    cache().lock().unwrap_or_else(|p| p.into_inner()).insert(key, assets.clone());
    Ok(assets)
}
