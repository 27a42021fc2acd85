//! Frames of an env as numpy images: the options dict and the `(H, W, 3)` uint8 array.
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::detached;
use crate::env::ExploreEnv;
use crate::render::RenderOptions;

/// The option names `render_options` accepts.
const NAMES: [&str; 9] = [
    "width",
    "height",
    "show_object",
    "show_normals",
    "show_free",
    "show_variance",
    "azimuth",
    "elevation",
    "orbit_per_touch",
];

/// Reads render options from a dict (missing keys keep their defaults; unknown keys are refused).
pub fn render_options(d: Option<&Bound<'_, PyDict>>) -> PyResult<RenderOptions> {
    let mut o = RenderOptions::default();
    let Some(d) = d else { return Ok(o) };
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        match key.as_str() {
            "width" => o.width = v.extract()?,
            "height" => o.height = v.extract()?,
            "show_object" => o.show_object = v.extract()?,
            "show_normals" => o.show_normals = v.extract()?,
            "show_free" => o.show_free = v.extract()?,
            "show_variance" => o.show_variance = v.extract()?,
            "azimuth" => o.azimuth = v.extract()?,
            "elevation" => o.elevation = v.extract()?,
            "orbit_per_touch" => o.orbit_per_touch = v.extract()?,
            _ => {
                return Err(
                    crate::invalid_arg!("unknown render option {key:?}; valid: {}", NAMES.join(", ")).into()
                )
            }
        }
    }
    o.validate()?;
    Ok(o)
}

/// The env's current frame as a fresh `(H, W, 3)` uint8 array (drawn without the GIL).
pub fn frame<'py>(
    py: Python<'py>,
    env: &ExploreEnv,
    opts: &RenderOptions,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let f = detached(py, || env.render(opts))?;
    let (w, h) = (f.width(), f.height());
    Ok(Array3::from_shape_vec((h, w, 3), f.rgb8()).expect("h x w x 3 bytes").into_pyarray(py))
}
