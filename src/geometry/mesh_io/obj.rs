//! Wavefront OBJ through `tobj` (polygons are triangulated, all objects merged); OBJ writer.

use std::io::{self, Write};

use nalgebra::Point3;

use super::{ParseError, RawMesh};
use crate::geometry::TriMesh;
use crate::units::LengthUnit;

pub(super) fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _) = tobj::load_obj_buf(&mut &bytes[..], &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| ParseError::new(format!("invalid OBJ: {e}")))?;
    let mut raw = RawMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
    };
    for model in models {
        let offset = raw.vertices.len() as u64;
        let m = model.mesh;
        raw.vertices.extend(
            m.positions
                .chunks_exact(3)
                .map(|c| Point3::new(c[0], c[1], c[2])),
        );
        raw.faces.extend(m.indices.chunks_exact(3).map(|f| {
            [
                offset + u64::from(f[0]),
                offset + u64::from(f[1]),
                offset + u64::from(f[2]),
            ]
        }));
    }
    Ok(raw)
}

/// Writes `mesh` as OBJ text (`v` and `f` lines) with coordinates in `unit`.
pub fn write_obj(mesh: &TriMesh, unit: LengthUnit, w: &mut dyn Write) -> io::Result<()> {
    let k = 1.0 / unit.metres_per_unit();
    writeln!(
        w,
        "# written by covsim {}; unit: {:?}",
        env!("CARGO_PKG_VERSION"),
        unit
    )?;
    for p in mesh.vertices() {
        writeln!(w, "v {} {} {}", p.x * k, p.y * k, p.z * k)?;
    }
    for f in mesh.faces() {
        writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
    }
    Ok(())
}
