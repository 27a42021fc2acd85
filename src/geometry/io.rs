//! Mesh files: STL (binary and ASCII), OBJ and PLY in through maintained crates; PLY, OBJ and
//! binary STL out. Loaded meshes are welded (STL stores a triangle soup).
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use nalgebra::Point3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

use super::TriMesh;
use crate::error::{FistdError, Result};

/// The file formats [`load`] and [`save`] understand, by extension.
pub const FORMATS: &str = ".stl, .obj, .ply";

/// Vertices closer than this (metres) are merged on load: far below any sensor's resolution, far
/// above the float32 rounding of STL coordinates.
pub const WELD_TOLERANCE: f64 = 1e-7;

fn io_err(path: &Path, e: impl std::fmt::Display) -> FistdError {
    FistdError::Io(format!("cannot read mesh file {}: {e}", path.display()))
}

fn extension(path: &Path) -> Result<String> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some(e @ ("stl" | "obj" | "ply")) => Ok(e.to_string()),
        _ => Err(FistdError::InvalidArgument(format!(
            "unknown mesh format for {}; valid extensions: {FORMATS}",
            path.display()
        ))),
    }
}

/// Loads a triangle mesh from an STL, OBJ or PLY file (polygons are fan-triangulated), welded
/// and validated.
pub fn load(path: &Path) -> Result<TriMesh> {
    load_with_rounding(path).map(|(mesh, _)| mesh)
}

/// [`load`], and the rounding step (m) of the coordinates as the file stores them: half a float32
/// ulp at the largest coordinate for STL and float PLY files, 0 for double PLY and text OBJ (read
/// in f64). A float32 file of a small object far from the origin has lost its shape to this.
pub fn load_with_rounding(path: &Path) -> Result<(TriMesh, f64)> {
    let ext = extension(path)?;
    if !path.is_file() {
        return Err(FistdError::Io(format!("mesh file {} does not exist", path.display())));
    }
    let ((vertices, faces), single) = match ext.as_str() {
        "stl" => (read_stl(path)?, true),
        "obj" => (read_obj(path)?, false),
        _ => read_ply(path)?,
    };
    let largest = vertices.iter().flat_map(|v| v.iter().map(|c| c.abs())).fold(0.0, f64::max);
    let rounding = if single { f32_half_ulp(largest) } else { 0.0 };
    Ok((TriMesh::new(vertices, faces)?.welded(WELD_TOLERANCE)?, rounding))
}

/// Half the spacing of float32 numbers at magnitude `x`: the worst rounding of a coordinate there.
fn f32_half_ulp(x: f64) -> f64 {
    let x = x as f32;
    (f32::from_bits(x.to_bits() + 1) - x) as f64 / 2.0
}

type Raw = (Vec<Point3<f64>>, Vec<[u32; 3]>);

fn read_stl(path: &Path) -> Result<Raw> {
    let mut f = BufReader::new(File::open(path).map_err(|e| io_err(path, e))?);
    let mesh = stl_io::read_stl(&mut f).map_err(|e| io_err(path, e))?;
    let v = mesh.vertices.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect();
    let f = mesh.faces.iter().map(|t| t.vertices.map(|i| i as u32)).collect();
    Ok((v, f))
}

fn read_obj(path: &Path) -> Result<Raw> {
    let opts = tobj::LoadOptions { triangulate: true, single_index: true, ..Default::default() };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| io_err(path, e))?;
    let (mut v, mut f) = (Vec::new(), Vec::new());
    for m in models {
        let base = v.len() as u32;
        v.extend(m.mesh.positions.chunks_exact(3).map(|p| Point3::new(p[0], p[1], p[2])));
        f.extend(m.mesh.indices.chunks_exact(3).map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
    Ok((v, f))
}

fn scalar(p: Option<&Property>) -> Option<f64> {
    Some(match p? {
        Property::Float(x) => *x as f64,
        Property::Double(x) => *x,
        Property::Int(x) => *x as f64,
        Property::UInt(x) => *x as f64,
        Property::Short(x) => *x as f64,
        Property::UShort(x) => *x as f64,
        Property::Char(x) => *x as f64,
        Property::UChar(x) => *x as f64,
        _ => return None,
    })
}

fn index_list(p: Option<&Property>) -> Option<Vec<i64>> {
    Some(match p? {
        Property::ListInt(l) => l.iter().map(|&i| i as i64).collect(),
        Property::ListUInt(l) => l.iter().map(|&i| i as i64).collect(),
        Property::ListShort(l) => l.iter().map(|&i| i as i64).collect(),
        Property::ListUShort(l) => l.iter().map(|&i| i as i64).collect(),
        Property::ListChar(l) => l.iter().map(|&i| i as i64).collect(),
        Property::ListUChar(l) => l.iter().map(|&i| i as i64).collect(),
        _ => return None,
    })
}

/// The PLY's vertices and faces, and whether any coordinate was stored as float32.
fn read_ply(path: &Path) -> Result<(Raw, bool)> {
    let mut f = BufReader::new(File::open(path).map_err(|e| io_err(path, e))?);
    let ply = Parser::<DefaultElement>::new().read_ply(&mut f).map_err(|e| io_err(path, e))?;
    let none = Vec::new();
    let verts = ply.payload.get("vertex").unwrap_or(&none);
    let mut v = Vec::with_capacity(verts.len());
    let single = verts
        .first()
        .is_some_and(|e| ["x", "y", "z"].iter().any(|k| matches!(e.get(*k), Some(Property::Float(_)))));
    for (i, e) in verts.iter().enumerate() {
        match (scalar(e.get("x")), scalar(e.get("y")), scalar(e.get("z"))) {
            (Some(x), Some(y), Some(z)) => v.push(Point3::new(x, y, z)),
            _ => return Err(io_err(path, format!("vertex {i} lacks numeric x, y, z"))),
        }
    }
    let mut f = Vec::new();
    for (i, e) in ply.payload.get("face").unwrap_or(&none).iter().enumerate() {
        let list = index_list(e.get("vertex_indices").or_else(|| e.get("vertex_index")))
            .ok_or_else(|| io_err(path, format!("face {i} lacks a vertex_indices list")))?;
        if list.iter().any(|&k| k < 0 || k > u32::MAX as i64) {
            return Err(io_err(path, format!("face {i} has a negative index")));
        }
        for k in 1..list.len().saturating_sub(1) {
            f.push([list[0] as u32, list[k] as u32, list[k + 1] as u32]);
        }
    }
    Ok(((v, f), single))
}

/// Writes `mesh` to `path` in the format its extension names: binary little-endian PLY, OBJ, or
/// binary STL (with face normals).
pub fn save(mesh: &TriMesh, path: &Path) -> Result<()> {
    let ext = extension(path)?;
    let err = |e: std::io::Error| FistdError::Io(format!("cannot write {}: {e}", path.display()));
    let mut w = BufWriter::new(File::create(path).map_err(err)?);
    match ext.as_str() {
        "ply" => write_ply(mesh, &mut w),
        "obj" => write_obj(mesh, &mut w),
        _ => write_stl(mesh, &mut w),
    }
    .and_then(|_| w.flush())
    .map_err(err)
}

fn write_ply(mesh: &TriMesh, w: &mut impl Write) -> std::io::Result<()> {
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment written by fistd\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\nelement face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        mesh.vertices().len(),
        mesh.faces().len()
    )?;
    for v in mesh.vertices() {
        for c in v.iter() {
            w.write_all(&c.to_le_bytes())?;
        }
    }
    for f in mesh.faces() {
        w.write_all(&[3u8])?;
        for &i in f {
            w.write_all(&(i as i32).to_le_bytes())?;
        }
    }
    Ok(())
}

fn write_obj(mesh: &TriMesh, w: &mut impl Write) -> std::io::Result<()> {
    writeln!(w, "# written by fistd")?;
    for v in mesh.vertices() {
        writeln!(w, "v {:.9} {:.9} {:.9}", v.x, v.y, v.z)?;
    }
    for [a, b, c] in mesh.faces() {
        writeln!(w, "f {} {} {}", a + 1, b + 1, c + 1)?;
    }
    Ok(())
}

fn write_stl(mesh: &TriMesh, w: &mut impl Write) -> std::io::Result<()> {
    let mut header = [0u8; 80];
    header[..17].copy_from_slice(b"written by fistd ");
    w.write_all(&header)?;
    w.write_all(&(mesh.faces().len() as u32).to_le_bytes())?;
    for f in 0..mesh.faces().len() {
        let n = mesh.face_normal(f);
        let corners = mesh.triangle(f);
        for c in std::iter::once(n).chain(corners.iter().map(|p| p.coords)) {
            for x in c.iter() {
                w.write_all(&(*x as f32).to_le_bytes())?;
            }
        }
        w.write_all(&[0, 0])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn every_format_round_trips() {
        let dir = std::env::temp_dir().join(format!("fistd-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = TriMesh::cylinder(0.02, 0.05, 24).unwrap();
        let v0 = m.mass_properties(1.0).unwrap().volume;
        for ext in ["ply", "obj", "stl"] {
            let p = dir.join(format!("cyl.{ext}"));
            save(&m, &p).unwrap();
            let back = load(&p).unwrap();
            assert_eq!(back.faces().len(), m.faces().len(), "{ext}");
            assert_eq!(back.vertices().len(), m.vertices().len(), "{ext}");
            let v = back.mass_properties(1.0).unwrap().volume;
            assert!((v / v0 - 1.0).abs() < 1e-5, "{ext}: {v} vs {v0}");
        }
        // Far from the origin an STL (float32) has lost its shape; the rounding says by how much.
        let far = m.map_vertices(|v| v + Vector3::new(1e5, 0.0, 0.0));
        let p = dir.join("far.stl");
        save(&far, &p).unwrap();
        let (_, rounding) = load_with_rounding(&p).unwrap();
        assert_eq!(rounding, 2f64.powi(-8), "half the float32 spacing at 1e5");
        let p = dir.join("far.ply");
        save(&far, &p).unwrap();
        assert_eq!(load_with_rounding(&p).unwrap().1, 0.0, "the PLY writer stores doubles");
        // ASCII STL goes through the same reader.
        let p = dir.join("tri.stl");
        std::fs::write(
            &p,
            "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
            vertex 0 1 0\nendloop\nendfacet\nendsolid t\n",
        )
        .unwrap();
        let t = load(&p).unwrap();
        assert_eq!((t.vertices().len(), t.faces().len()), (3, 1));
        assert!((t.face_normal(0) - Vector3::z()).norm() < 1e-12);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_paths_say_what_is_valid() {
        let e = load(Path::new("/nonexistent/x.stl")).unwrap_err();
        assert!(matches!(e, FistdError::Io(_)) && e.to_string().contains("does not exist"));
        let e = load(Path::new("mesh.xyz")).unwrap_err();
        assert!(e.to_string().contains(".stl, .obj, .ply"));
    }
}
