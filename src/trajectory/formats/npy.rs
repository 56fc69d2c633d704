//! NumPy `.npy`: a C-order 2-D float32/float64 array, one row per pose, metres. Columns by count:
//! 3 `x y z`, 4 `x y z stroke`, 6 `x y z dx dy dz`, 7 `x y z dx dy dz stroke`.

use std::io::{self, Cursor, Write};

use nalgebra::{Point3, Vector3};
use npyz::WriterBuilder;

use super::{ParseError, RawPath, parse_stroke};
use crate::trajectory::Trajectory;

/// The element count the header's `'shape': (…)` declares, in u128 so that no shape overflows;
/// `None` when the header has no readable shape (npyz then reports what is wrong).
fn declared_elements(bytes: &[u8]) -> Option<u128> {
    let end = bytes.iter().take(65_536).position(|&b| b == b'\n')?;
    let header = String::from_utf8_lossy(&bytes[..end]);
    let start = header.find("'shape'")?;
    let open = start + header[start..].find('(')?;
    let close = open + header[open..].find(')')?;
    header[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .try_fold(1u128, |n, d| n.checked_mul(d.parse::<u128>().ok()?))
}

pub(super) fn parse(bytes: &[u8]) -> Result<RawPath, ParseError> {
    let bad = |e: io::Error| ParseError::whole(format!("invalid NPY: {e}"));
    // Checked before npyz reads the header: it multiplies the shape in usize.
    if declared_elements(bytes).is_some_and(|n| n > bytes.len() as u128) {
        return Err(ParseError::whole(format!(
            "the header's shape needs more data than the file's {} bytes",
            bytes.len()
        )));
    }
    let npy = npyz::NpyFile::new(bytes).map_err(bad)?;
    let shape = npy.shape().to_vec();
    if npy.order() != npyz::Order::C {
        return Err(ParseError::whole(
            "Fortran-order arrays are not supported; save in C order",
        ));
    }
    let [rows, cols] = shape[..] else {
        return Err(ParseError::whole(format!(
            "expected a 2-D array, found shape {shape:?}"
        )));
    };
    if ![3, 4, 6, 7].contains(&cols) {
        return Err(ParseError::whole(format!(
            "expected 3, 4, 6 or 7 columns (x y z [dx dy dz] [stroke]), found {cols}"
        )));
    }
    // The header's shape must fit in the file before anything is allocated for it.
    if let npyz::DType::Plain(t) = npy.dtype() {
        let needed = rows.checked_mul(cols).and_then(|n| n.checked_mul(t.size_field()));
        if needed.is_none_or(|n| n > bytes.len() as u64) {
            return Err(ParseError::whole(format!(
                "the header's shape [{rows}, {cols}] needs more data than the file's {} bytes",
                bytes.len()
            )));
        }
    }
    let data: Vec<f64> = match npy.dtype() {
        npyz::DType::Plain(t) if t.size_field() == 4 && t.type_char() == npyz::TypeChar::Float => {
            npyz::NpyFile::new(bytes)
                .and_then(|f| f.into_vec::<f32>())
                .map_err(bad)?
                .into_iter()
                .map(f64::from)
                .collect()
        }
        npyz::DType::Plain(t) if t.size_field() == 8 && t.type_char() == npyz::TypeChar::Float => {
            npy.into_vec::<f64>().map_err(bad)?
        }
        other => {
            return Err(ParseError::whole(format!(
                "expected float32 or float64 data, found {}",
                other.descr()
            )));
        }
    };
    let (rows, cols) = (rows as usize, cols as usize);
    let has_dir = cols >= 6;
    let mut raw = RawPath {
        points: Vec::with_capacity(rows),
        directions: has_dir.then(|| Vec::with_capacity(rows)),
        strokes: Vec::with_capacity(rows),
        speed_scales: None,
        flow_scales: None,
    };
    for (r, row) in data.chunks_exact(cols).enumerate() {
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(ParseError::whole(format!(
                "row {r}, column {c} is not finite"
            )));
        }
        raw.points.push(Point3::new(row[0], row[1], row[2]));
        if let Some(d) = raw.directions.as_mut() {
            d.push(Vector3::new(row[3], row[4], row[5]));
        }
        raw.strokes.push(match cols {
            4 | 7 => parse_stroke(&row[cols - 1].to_string())
                .map_err(|m| ParseError::whole(format!("row {r}: {m}")))?,
            _ => 0,
        });
    }
    Ok(raw)
}

pub(super) fn write(t: &Trajectory, w: &mut dyn Write) -> io::Result<()> {
    let cols = if t.directions().is_some() { 7 } else { 4 };
    let mut buf = Cursor::new(Vec::new());
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[t.len() as u64, cols])
        .writer(&mut buf)
        .begin_nd()?;
    for i in 0..t.len() {
        let pose = t.pose(i);
        writer.extend(pose.point.iter().copied())?;
        if let Some(d) = pose.direction {
            writer.extend(d.iter().copied())?;
        }
        writer.push(&f64::from(pose.stroke))?;
    }
    writer.finish()?;
    w.write_all(buf.get_ref())
}
