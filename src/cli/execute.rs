//! `covsim execute`: a path through IK, time-parameterisation and MuJoCo on a scene's robot.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use covsim::atomic_write::{write_atomically, write_json_atomically};
use covsim::scene::Scene;
use covsim::sim::program::{ExecutionReport, ProgramRun, load_part, run_program};
use covsim::trajectory::{PathFormat, read_path};
use nalgebra::Vector3;

#[derive(Debug, Args)]
pub struct ExecuteArgs {
    /// Scene file (TOML; `covsim scene defaults` prints one).
    #[arg(long)]
    scene: PathBuf,
    /// Path to execute, in the part frame [default: the scene part's expert path].
    #[arg(long)]
    path: Option<PathBuf>,
    /// Format of --path [default: from the extension].
    #[arg(long, value_enum)]
    path_format: Option<PathFormat>,
    /// Output folder: executed.csv and report.json.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: &ExecuteArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&a.scene)?;
    let part = load_part(&scene)?;
    let path = match &a.path {
        Some(p) => read_path(p, a.path_format)?,
        None => part.expert.clone().with_context(|| {
            format!(
                "{}: the part is a mesh file, so there is no expert path; give --path",
                a.scene.display()
            )
        })?,
    };
    eprintln!(
        "executing {} poses on {} ...",
        path.len(),
        a.scene.display()
    );
    let run = run_program(&scene, &part, &path).with_context(|| a.scene.display().to_string())?;
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let csv = a.out.join("executed.csv");
    write_executed_csv(&csv, &run).with_context(|| csv.display().to_string())?;
    let json = a.out.join("report.json");
    write_json_atomically(&json, &run.report).with_context(|| json.display().to_string())?;
    print_report(&run.report);
    println!("wrote {} and {}", csv.display(), json.display());
    Ok(())
}

fn write_executed_csv(path: &std::path::Path, run: &ProgramRun) -> std::io::Result<()> {
    let dof = run.execution.steps.first().map_or(0, |s| s.joints.len());
    write_atomically(path, |w| {
        let joints: Vec<String> = (1..=dof).map(|i| format!("q{i}_rad")).collect();
        writeln!(
            w,
            "time_s,{},x_m,y_m,z_m,dx,dy,dz,tracking_error_m",
            joints.join(",")
        )?;
        for s in &run.execution.steps {
            let pose = run.base * s.nozzle;
            let p = pose.translation.vector;
            let d = pose.rotation * Vector3::x();
            let q: Vec<String> = s.joints.iter().map(|v| format!("{v:.6}")).collect();
            writeln!(
                w,
                "{:.4},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6e}",
                s.time_s,
                q.join(","),
                p.x,
                p.y,
                p.z,
                d.x,
                d.y,
                d.z,
                s.tracking_error_m
            )?;
        }
        Ok(())
    })
}

fn print_report(r: &ExecutionReport) {
    let row = |k: &str, v: String| println!("  {k:<28} {v}");
    println!("execution report");
    row("poses", r.poses.to_string());
    row(
        "IK success",
        format!(
            "{:.2} % ({} unreachable)",
            100.0 * r.ik_success_rate,
            r.unreachable_poses
        ),
    );
    row("IK jumps", r.ik_jumps.to_string());
    row("cycle time", format!("{:.1} s", r.cycle_time_s));
    row(
        "slowed segments",
        format!(
            "{} (down to {:.0} % of the programmed speed)",
            r.slowed_segments,
            100.0 * r.min_speed_share
        ),
    );
    row(
        "tracking error max / rms",
        format!(
            "{:.2} / {:.2} mm",
            r.max_tracking_error_m * 1e3,
            r.rms_tracking_error_m * 1e3
        ),
    );
    row(
        "collisions",
        format!(
            "{} checked steps ({} while painting), links {:?}",
            r.collision_steps, r.collision_steps_painting, r.colliding_links
        ),
    );
    row(
        "joint-limit events",
        if r.joint_limit_excursions.is_empty() {
            r.joint_limit_events.to_string()
        } else {
            let joints: Vec<String> = r
                .joint_limit_excursions
                .iter()
                .map(|(name, e)| format!("{name} by {e:.2e}"))
                .collect();
            format!("{} steps ({})", r.joint_limit_events, joints.join(", "))
        },
    );
    row(
        "simulation",
        format!(
            "{} steps in {:.2} s ({:.0}x real time)",
            r.sim_steps, r.sim_wall_s, r.real_time_factor
        ),
    );
}
