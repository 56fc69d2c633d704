//! The authors' test NPZ: a NumPy `.npz` (zip of `.npy` arrays) with a part's `mesh_vertices`
//! (V × 3 floats) and `mesh_faces` (F × 3 integers).

use std::io::{Cursor, Read};

use nalgebra::Point3;

use super::{ParseError, RawMesh};

/// A 2-D array of 3 columns from the archive, as f64 values whatever its numeric type.
fn rows3(
    archive: &mut zip::ZipArchive<Cursor<&[u8]>>,
    name: &str,
) -> Result<Vec<[f64; 3]>, ParseError> {
    let bad = |m: String| ParseError::new(format!("{name}: {m}"));
    let mut bytes = Vec::new();
    archive
        .by_name(&format!("{name}.npy"))
        .map_err(|_| ParseError::new(format!("no array '{name}' in the archive")))?
        .read_to_end(&mut bytes)
        .map_err(|e| bad(e.to_string()))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(e.to_string()))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(bad(format!("expected shape (N, 3), found {shape:?}")));
    }
    if npy.order() != npyz::Order::C {
        return Err(bad("Fortran-order arrays are not supported".into()));
    }
    let npyz::DType::Plain(t) = npy.dtype() else {
        return Err(bad(format!(
            "expected a plain numeric array, found {}",
            npy.dtype().descr()
        )));
    };
    let values: Vec<f64> = match (t.type_char(), t.size_field()) {
        (npyz::TypeChar::Float, 4) => npy
            .into_vec::<f32>()
            .map(|v| v.into_iter().map(f64::from).collect()),
        (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>(),
        (npyz::TypeChar::Int, 4) => npy
            .into_vec::<i32>()
            .map(|v| v.into_iter().map(f64::from).collect()),
        (npyz::TypeChar::Int, 8) => npy
            .into_vec::<i64>()
            .map(|v| v.into_iter().map(|x| x as f64).collect()),
        (npyz::TypeChar::Uint, 4) => npy
            .into_vec::<u32>()
            .map(|v| v.into_iter().map(f64::from).collect()),
        (npyz::TypeChar::Uint, 8) => npy
            .into_vec::<u64>()
            .map(|v| v.into_iter().map(|x| x as f64).collect()),
        _ => return Err(bad(format!("unsupported dtype {t}"))),
    }
    .map_err(|e| bad(e.to_string()))?;
    Ok(values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

pub(super) fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let mut archive = zip::ZipArchive::new(Cursor::new(bytes))
        .map_err(|e| ParseError::new(format!("not an NPZ archive: {e}")))?;
    let vertices = rows3(&mut archive, "mesh_vertices")?;
    let faces = rows3(&mut archive, "mesh_faces")?;
    Ok(RawMesh {
        vertices: vertices
            .iter()
            .map(|v| Point3::new(v[0], v[1], v[2]))
            .collect(),
        // Negative or fractional indices map to u64::MAX, which validation reports as out of range.
        faces: faces
            .iter()
            .map(|f| {
                f.map(|v| {
                    if v >= 0.0 && v.fract() == 0.0 {
                        v as u64
                    } else {
                        u64::MAX
                    }
                })
            })
            .collect(),
    })
}
