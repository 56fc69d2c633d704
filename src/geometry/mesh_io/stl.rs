//! STL, ASCII or binary, through `stl_io` (identical corners are merged into shared vertices).

use nalgebra::Point3;

use super::{ParseError, RawMesh};

pub(super) fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let mesh = stl_io::read_stl(&mut std::io::Cursor::new(bytes))
        .map_err(|e| ParseError::new(format!("invalid STL: {e}")))?;
    Ok(RawMesh {
        vertices: mesh
            .vertices
            .iter()
            .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
            .collect(),
        faces: mesh
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u64))
            .collect(),
    })
}
