//! PaintNet `trajectory.txt`: `X;Y;Z;A;B;C;strokeId` (Euler, degrees) or `X;Y;Z;W1;W2;W3;strokeId`
//! (direction), one header row, positions in millimetres.

use std::io::{self, Write};

use nalgebra::{Point3, Vector3};

use super::{PaintNetVariant, ParseError, RawPath, parse_stroke};
use crate::trajectory::Trajectory;
use crate::trajectory::euler::{direction_from_euler_deg, euler_deg_from_direction};

const EULER_HEADER: [&str; 7] = ["X", "Y", "Z", "A", "B", "C", "strokeId"];
const DIRECTION_HEADER: [&str; 7] = ["X", "Y", "Z", "W1", "W2", "W3", "strokeId"];
const MM: f64 = 1e-3;

pub(super) fn parse(text: &str) -> Result<RawPath, ParseError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let Some((header_line, header)) = lines.by_ref().find(|(_, l)| !l.is_empty()) else {
        return Err(ParseError::whole(
            "the file is empty (expected a header and poses)",
        ));
    };
    let names: Vec<&str> = header.split(';').map(str::trim).collect();
    let matches = |h: &[&str; 7]| {
        names.len() == 7 && names.iter().zip(h).all(|(a, b)| a.eq_ignore_ascii_case(b))
    };
    let variant = if matches(&EULER_HEADER) {
        PaintNetVariant::Euler
    } else if matches(&DIRECTION_HEADER) {
        PaintNetVariant::Direction
    } else {
        return Err(ParseError::at(
            header_line,
            format!(
                "header '{header}' is neither X;Y;Z;A;B;C;strokeId nor X;Y;Z;W1;W2;W3;strokeId"
            ),
        ));
    };
    let mut raw = RawPath {
        points: Vec::new(),
        directions: Some(Vec::new()),
        strokes: Vec::new(),
        speed_scales: None,
        flow_scales: None,
    };
    for (n, line) in lines.filter(|(_, l)| !l.is_empty()) {
        let fields: Vec<&str> = line.split(';').collect();
        if fields.len() != 7 {
            return Err(ParseError::at(
                n,
                format!("expected 7 ';'-separated columns, found {}", fields.len()),
            ));
        }
        let mut v = [0.0f64; 6];
        for (k, (slot, f)) in v.iter_mut().zip(&fields).enumerate() {
            *slot = f.trim().parse().map_err(|_| {
                ParseError::at(
                    n,
                    format!(
                        "column {} ('{}') is not a number: '{}'",
                        k + 1,
                        names[k],
                        f.trim()
                    ),
                )
            })?;
            if !slot.is_finite() {
                return Err(ParseError::at(
                    n,
                    format!("column {} ('{}') is not finite", k + 1, names[k]),
                ));
            }
        }
        let direction = match variant {
            PaintNetVariant::Euler => direction_from_euler_deg(v[3], v[4], v[5]).into_inner(),
            PaintNetVariant::Direction => Vector3::new(v[3], v[4], v[5]),
        };
        raw.points.push(Point3::new(v[0], v[1], v[2]) * MM);
        raw.directions
            .as_mut()
            .expect("PaintNet always has directions")
            .push(direction);
        raw.strokes
            .push(parse_stroke(fields[6]).map_err(|m| ParseError::at(n, m))?);
    }
    if raw.points.is_empty() {
        return Err(ParseError::whole("the file has a header but no poses"));
    }
    Ok(raw)
}

pub(super) fn write(t: &Trajectory, variant: PaintNetVariant, w: &mut dyn Write) -> io::Result<()> {
    let dirs = t.directions().expect("checked by write_path");
    let header = match variant {
        PaintNetVariant::Euler => EULER_HEADER,
        PaintNetVariant::Direction => DIRECTION_HEADER,
    };
    writeln!(w, "{}", header.join(";"))?;
    for ((p, d), s) in t.points().iter().zip(dirs).zip(t.stroke_ids()) {
        let o = match variant {
            PaintNetVariant::Euler => euler_deg_from_direction(d).into(),
            PaintNetVariant::Direction => [d.x, d.y, d.z],
        };
        let p = p / MM;
        writeln!(
            w,
            "{};{};{};{};{};{};{}",
            p.x, p.y, p.z, o[0], o[1], o[2], s
        )?;
    }
    Ok(())
}
