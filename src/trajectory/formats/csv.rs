//! CSV with a header naming its columns: `x,y,z` (metres) required, `dx,dy,dz` (spray direction)
//! together or not at all, `stroke` optional (0 when absent), `speed_scale` optional (a speed
//! plan: the stroke segment ending at the pose runs at that share of the scene's stroke speed),
//! `flow_scale` optional (the pose's stroke is sprayed at that share of the gun's flow, one
//! value per stroke); any order.

use std::io::{self, Write};

use nalgebra::{Point3, Vector3};

use super::{ParseError, RawPath, parse_stroke};
use crate::trajectory::Trajectory;

const KNOWN: [&str; 9] = ["x", "y", "z", "dx", "dy", "dz", "stroke", "speed_scale", "flow_scale"];

pub(super) fn parse(text: &str) -> Result<RawPath, ParseError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let Some((header_line, header)) = lines.by_ref().find(|(_, l)| !l.is_empty()) else {
        return Err(ParseError::whole(
            "the file is empty (expected a header x,y,z[,dx,dy,dz][,stroke])",
        ));
    };
    let names: Vec<String> = header
        .split(',')
        .map(|s| s.trim().to_ascii_lowercase())
        .collect();
    let mut column = [None; 9];
    for (i, name) in names.iter().enumerate() {
        let k = KNOWN.iter().position(|k| k == name).ok_or_else(|| {
            ParseError::at(
                header_line,
                format!("unknown column '{name}' (known: {})", KNOWN.join(",")),
            )
        })?;
        if column[k].replace(i).is_some() {
            return Err(ParseError::at(
                header_line,
                format!("column '{name}' appears twice"),
            ));
        }
    }
    let [Some(x), Some(y), Some(z), dx, dy, dz, stroke, speed, flow] = column else {
        return Err(ParseError::at(
            header_line,
            "the header needs columns x, y and z",
        ));
    };
    let direction = match (dx, dy, dz) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        (None, None, None) => None,
        _ => {
            return Err(ParseError::at(
                header_line,
                "give all of dx, dy, dz or none",
            ));
        }
    };
    let mut raw = RawPath {
        points: Vec::new(),
        directions: direction.map(|_| Vec::new()),
        strokes: Vec::new(),
        speed_scales: speed.map(|_| Vec::new()),
        flow_scales: flow.map(|_| Vec::new()),
    };
    for (n, line) in lines.filter(|(_, l)| !l.is_empty()) {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(ParseError::at(
                n,
                format!(
                    "expected {} columns as in the header, found {}",
                    names.len(),
                    fields.len()
                ),
            ));
        }
        let num = |i: usize| -> Result<f64, ParseError> {
            let v: f64 = fields[i].parse().map_err(|_| {
                ParseError::at(
                    n,
                    format!("column '{}' is not a number: '{}'", names[i], fields[i]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(ParseError::at(
                    n,
                    format!("column '{}' is not finite", names[i]),
                ))
            }
        };
        raw.points.push(Point3::new(num(x)?, num(y)?, num(z)?));
        if let (Some([a, b, c]), Some(out)) = (direction, raw.directions.as_mut()) {
            out.push(Vector3::new(num(a)?, num(b)?, num(c)?));
        }
        raw.strokes.push(match stroke {
            Some(s) => parse_stroke(fields[s]).map_err(|m| ParseError::at(n, m))?,
            None => 0,
        });
        if let (Some(i), Some(out)) = (speed, raw.speed_scales.as_mut()) {
            out.push(num(i)?);
        }
        if let (Some(i), Some(out)) = (flow, raw.flow_scales.as_mut()) {
            out.push(num(i)?);
        }
    }
    if raw.points.is_empty() {
        return Err(ParseError::whole("the file has a header but no poses"));
    }
    Ok(raw)
}

pub(super) fn write(t: &Trajectory, w: &mut dyn Write) -> io::Result<()> {
    let speed = if t.speed_scales().is_some() { ",speed_scale" } else { "" };
    let flow = if t.flow_scales().is_some() { ",flow_scale" } else { "" };
    let dirs = t.directions();
    writeln!(w, "{}{speed}{flow}", if dirs.is_some() { "x,y,z,dx,dy,dz,stroke" } else { "x,y,z,stroke" })?;
    for (i, (p, s)) in t.points().iter().zip(t.stroke_ids()).enumerate() {
        write!(w, "{},{},{}", p.x, p.y, p.z)?;
        if let Some(d) = dirs {
            write!(w, ",{},{},{}", d[i].x, d[i].y, d[i].z)?;
        }
        write!(w, ",{s}")?;
        if let Some(k) = t.speed_scales() {
            write!(w, ",{}", k[i])?;
        }
        if let Some(k) = t.flow_scales() {
            write!(w, ",{}", k[i])?;
        }
        writeln!(w)?;
    }
    Ok(())
}
