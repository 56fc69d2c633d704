//! `program.csv`: every commanded point of the robot program, as a controller would be given
//! it: segment kind, stroke, path pose, planned time, commanded joints (units in the column
//! names: rad, or m for prismatic joints), the nozzle target (robot root frame) and, at path
//! poses, the share of the gun's flow the stroke is sprayed at.

use std::io;
use std::path::Path;

use crate::atomic_write::write_atomically;
use crate::robot::{JointKind, RobotModel};
use crate::sim::program::ProgramRun;

/// Column names of the joints of `robot`, with their units.
pub fn joint_columns(robot: &RobotModel) -> Vec<String> {
    robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute => format!("{}_rad", j.name),
            JointKind::Prismatic => format!("{}_m", j.name),
        })
        .collect()
}

/// Writes `run`'s program to `path`.
pub fn write_program_csv(path: &Path, run: &ProgramRun) -> io::Result<()> {
    write_atomically(path, |w| {
        writeln!(
            w,
            "index,segment,stroke,pose,time_s,{},nozzle_x_m,nozzle_y_m,nozzle_z_m,axis_x,axis_y,axis_z,turntable_deg,flow_scale",
            joint_columns(&run.robot).join(",")
        )?;
        for (i, (p, t)) in run.program.points.iter().zip(&run.program_times_s).enumerate() {
            let q: Vec<String> = p.joints.iter().map(|v| format!("{v:.6}")).collect();
            let (n, a) = (p.nozzle.0, p.nozzle.1);
            writeln!(
                w,
                "{i},{},{},{},{t:.4},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{}",
                p.kind.name(),
                p.stroke,
                p.pose.map_or(String::new(), |k| k.to_string()),
                q.join(","),
                n.x,
                n.y,
                n.z,
                a.x,
                a.y,
                a.z,
                p.turntable_rad.to_degrees(),
                // The gun sprays only at the poses of strokes.
                p.pose.map_or(String::new(), |_| format!("{:.4}", run.stroke_flow_scales[p.stroke]))
            )?;
        }
        Ok(())
    })
}
