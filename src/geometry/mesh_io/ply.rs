//! PLY, ASCII or binary (either endianness), through `ply-rs-bw`. Reads `vertex` x/y/z and the
//! `face` list `vertex_indices` (or `vertex_index`); polygons are triangulated as fans.

use nalgebra::Point3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

use super::{ParseError, RawMesh};

pub(super) fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut &bytes[..])
        .map_err(|e| ParseError {
            line: e.line(),
            message: format!("invalid PLY: {e}"),
        })?;
    let vertices = ply
        .payload
        .get("vertex")
        .map(Vec::as_slice)
        .unwrap_or_default();
    let faces = ply
        .payload
        .get("face")
        .map(Vec::as_slice)
        .unwrap_or_default();
    let mut raw = RawMesh {
        vertices: Vec::with_capacity(vertices.len()),
        faces: Vec::new(),
    };
    for (i, v) in vertices.iter().enumerate() {
        let coord = |name: &str| {
            v.get(name).and_then(scalar).ok_or_else(|| {
                ParseError::new(format!("vertex {i} has no numeric property '{name}'"))
            })
        };
        raw.vertices
            .push(Point3::new(coord("x")?, coord("y")?, coord("z")?));
    }
    for (i, f) in faces.iter().enumerate() {
        let list = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(index_list)
            .ok_or_else(|| {
                ParseError::new(format!("face {i} has no integer list 'vertex_indices'"))
            })?;
        if list.len() < 3 {
            return Err(ParseError::new(format!(
                "face {i} has {} vertices, at least 3 needed",
                list.len()
            )));
        }
        for k in 1..list.len() - 1 {
            raw.faces.push([list[0], list[k], list[k + 1]]);
        }
    }
    Ok(raw)
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => f64::from(v),
        Property::UChar(v) => f64::from(v),
        Property::Short(v) => f64::from(v),
        Property::UShort(v) => f64::from(v),
        Property::Int(v) => f64::from(v),
        Property::UInt(v) => f64::from(v),
        Property::Float(v) => f64::from(v),
        Property::Double(v) => v,
        _ => return None,
    })
}

/// Face indices; a negative index maps to `u64::MAX` so that validation reports it as out of range.
fn index_list(p: &Property) -> Option<Vec<u64>> {
    fn signed(v: impl Iterator<Item = i64>) -> Vec<u64> {
        v.map(|i| u64::try_from(i).unwrap_or(u64::MAX)).collect()
    }
    Some(match p {
        Property::ListChar(v) => signed(v.iter().map(|&i| i64::from(i))),
        Property::ListUChar(v) => v.iter().map(|&i| u64::from(i)).collect(),
        Property::ListShort(v) => signed(v.iter().map(|&i| i64::from(i))),
        Property::ListUShort(v) => v.iter().map(|&i| u64::from(i)).collect(),
        Property::ListInt(v) => signed(v.iter().map(|&i| i64::from(i))),
        Property::ListUInt(v) => v.iter().map(|&i| u64::from(i)).collect(),
        _ => return None,
    })
}
