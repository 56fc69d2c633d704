//! Writes the shipped demo in `scenes/demo/`: a curved panel (OBJ, mm), a raster path over it and
//! a coarser reference raster (PaintNet `trajectory.txt`, mm). Rerun with
//! `cargo run --example demo_panel` to regenerate the files byte for byte.

use std::path::Path;

use covsim::geometry::primitives::grid_plane;
use covsim::geometry::save_obj;
use covsim::trajectory::{PathWriteOptions, Trajectory, write_path};
use covsim::units::LengthUnit;
use nalgebra::{Point3, Vector3};

/// The panel bends around the y axis on a cylinder of this radius.
const BEND_RADIUS_M: f64 = 1.5;
const WIDTH_M: f64 = 1.0;
const HEIGHT_M: f64 = 0.6;

/// A point of the panel at arc coordinate `u` (along x) and height `v`, and its outward normal.
fn panel_point(u: f64, v: f64) -> (Point3<f64>, Vector3<f64>) {
    let angle = u / BEND_RADIUS_M;
    let normal = Vector3::new(angle.sin(), 0.0, angle.cos());
    (
        Point3::new(
            BEND_RADIUS_M * angle.sin(),
            v,
            BEND_RADIUS_M * (angle.cos() - 1.0),
        ),
        normal,
    )
}

/// Horizontal passes `spacing_m` apart, poses every `step_m`, alternating direction, each pass
/// overshooting the panel's side edges by `overshoot_m`; spray direction against the normal.
fn raster(spacing_m: f64, step_m: f64, overshoot_m: f64) -> Trajectory {
    let rows = (HEIGHT_M / spacing_m).round() as usize;
    let half_u = WIDTH_M / 2.0 + overshoot_m;
    let per_row = (2.0 * half_u / step_m).round() as usize;
    let (mut points, mut dirs, mut strokes) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..rows {
        let v = -HEIGHT_M / 2.0 + spacing_m * (r as f64 + 0.5);
        for i in 0..=per_row {
            let s = -half_u + 2.0 * half_u * i as f64 / per_row as f64;
            let u = if r % 2 == 0 { s } else { -s };
            let (p, n) = panel_point(u, v);
            points.push(p);
            dirs.push(-n);
            strokes.push(r as u32);
        }
    }
    Trajectory::new(points, Some(dirs), strokes).expect("a finite raster")
}

fn main() -> anyhow::Result<()> {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo");
    std::fs::create_dir_all(&out)?;
    let flat = grid_plane(WIDTH_M, HEIGHT_M, 100, 60);
    let panel = flat.map_vertices(|p| panel_point(p.x, p.y).0);
    save_obj(&panel, &out.join("panel.obj"), LengthUnit::Millimetre)?;
    let opts = PathWriteOptions::default();
    write_path(
        &raster(0.075, 0.025, 0.05),
        &out.join("panel_raster.txt"),
        &opts,
    )?;
    write_path(
        &raster(0.1, 0.025, 0.05),
        &out.join("panel_reference.txt"),
        &opts,
    )?;
    println!("wrote {}", out.display());
    Ok(())
}
