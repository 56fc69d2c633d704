//! `covsim execute`: a path through IK, time-parameterisation and a physics engine (MuJoCo,
//! rapier, or both compared) on a scene's robot.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use covsim::atomic_write::{StagedFolder, write_atomically, write_json_atomically};
use covsim::report::program_csv::{joint_columns, write_program_csv};
use covsim::scene::Scene;
use covsim::report::write_engines_rrd;
use covsim::sim::EngineKind;
use covsim::sim::engine_comparison::compare_engines;
use covsim::sim::program::{ExecutionReport, ProgramRun, ScenePart, load_part, run_program};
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
    /// Output folder: program.csv (the commanded program), executed.csv and report.json.
    #[arg(long)]
    out: PathBuf,
    /// Exit with code 3 when the verdict is FAIL (unreachable poses, collisions, failed
    /// transitions, joint-limit events, transition speed overrun); without it the exit code is 0.
    #[arg(long)]
    strict: bool,
    /// The physics engine [default: the scene's `sim.engine`, mujoco]; `both` runs the program
    /// in MuJoCo and in rapier and compares them (engines.md, engines.json, engines.rrd; the
    /// rapier run's files in rapier/).
    #[arg(long, value_enum)]
    engine: Option<EngineChoice>,
}

/// `--engine`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineChoice {
    /// MuJoCo.
    Mujoco,
    /// rapier3d.
    Rapier,
    /// Both, compared.
    Both,
}

/// The expert path of the part of the scene at `scene` (printing what the robot check left out
/// of it), or an error saying that a mesh part has none and what to `give` instead.
pub fn scene_expert(part: &ScenePart, scene: &std::path::Path, give: &str) -> anyhow::Result<covsim::trajectory::Trajectory> {
    if let Some(check) = &part.expert_robot_check {
        eprintln!("{}", check.summary("expert"));
    }
    part.expert
        .clone()
        .with_context(|| format!("{}: the part is a mesh file, so there is no expert path; {give}", scene.display()))
}

pub fn run(a: &ExecuteArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&a.scene)?;
    let part = load_part(&scene)?;
    let path = match &a.path {
        Some(p) => read_path(p, a.path_format)?,
        None => scene_expert(&part, &a.scene, "give --path")?,
    };
    eprintln!(
        "executing {} poses on {} ...",
        path.len(),
        a.scene.display()
    );
    let mut scene = scene;
    let engines: Vec<EngineKind> = match a.engine {
        None => vec![scene.sim.engine],
        Some(EngineChoice::Mujoco) => vec![EngineKind::Mujoco],
        Some(EngineChoice::Rapier) => vec![EngineKind::Rapier],
        Some(EngineChoice::Both) => vec![EngineKind::Mujoco, EngineKind::Rapier],
    };
    let mut runs = Vec::new();
    for &engine in &engines {
        scene.sim.engine = engine;
        if engines.len() > 1 {
            eprintln!("running the program in {} ...", engine.name());
        }
        runs.push(run_program(&scene, &part, &path).with_context(|| format!("{} ({})", a.scene.display(), engine.name()))?);
    }
    // Written to a staging folder and moved into --out at the end (whole or not at all).
    let staged = StagedFolder::new(&a.out).with_context(|| a.out.display().to_string())?;
    let run = &runs[0];
    let csv = staged.path("executed.csv");
    write_executed_csv(&csv, run).with_context(|| csv.display().to_string())?;
    let program = staged.path("program.csv");
    write_program_csv(&program, run).with_context(|| program.display().to_string())?;
    let json = staged.path("report.json");
    write_json_atomically(&json, &run.report).with_context(|| json.display().to_string())?;
    let comparison = runs.get(1).map(|second| compare_engines(run, second));
    if let (Some(second), Some(comparison)) = (runs.get(1), &comparison) {
        let dir = staged.path(second.report.engine.name());
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
        let csv = dir.join("executed.csv");
        write_executed_csv(&csv, second).with_context(|| csv.display().to_string())?;
        let json = dir.join("report.json");
        write_json_atomically(&json, &second.report).with_context(|| json.display().to_string())?;
        let json = staged.path("engines.json");
        write_json_atomically(&json, comparison).with_context(|| json.display().to_string())?;
        let md = staged.path("engines.md");
        write_atomically(&md, |w| write!(w, "# {} in two engines\n\n{}", a.scene.display(), comparison.markdown()))
            .with_context(|| md.display().to_string())?;
        let rrd = staged.path("engines.rrd");
        write_engines_rrd(&rrd, &part.mesh, run, second)?;
    }
    staged.commit().with_context(|| a.out.display().to_string())?;
    for r in &runs {
        print_report(&r.report);
    }
    if let Some(comparison) = &comparison {
        println!("\n{}", comparison.markdown());
        println!("wrote {} (and rapier/, engines.md, engines.json, engines.rrd)", a.out.display());
    } else {
        println!(
            "wrote {}, {} and {}",
            a.out.join("program.csv").display(),
            a.out.join("executed.csv").display(),
            a.out.join("report.json").display()
        );
    }
    // With two engines the worse verdict counts.
    let verdict = runs.iter().map(|r| &r.report.verdict).find(|v| !v.pass).unwrap_or(&run.report.verdict);
    super::conclude(verdict, a.strict)
}

fn write_executed_csv(path: &std::path::Path, run: &ProgramRun) -> std::io::Result<()> {
    let dof = run.execution.steps.first().map_or(0, |s| s.joints.len());
    write_atomically(path, |w| {
        let joints = joint_columns(&run.robot);
        debug_assert_eq!(joints.len(), dof);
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
    println!("execution report ({})", r.engine.name());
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
    let c = &r.cycle;
    row(
        "cycle time",
        format!(
            "{:.1} s: home {:.1}, approach {:.1}, strokes {:.1}, retreat {:.1}, transitions {:.1}, hops {:.1}, turntable {:.1}",
            r.cycle_time_s,
            c.home_s,
            c.approach_s,
            c.stroke_s,
            c.retreat_s,
            c.transition_s,
            c.hop_s,
            c.turntable_wait_s
        ),
    );
    let failed = r.failed_transitions;
    let hops = r.transitions.iter().filter(|t| t.route == covsim::sim::motion::Route::Hop).count();
    row(
        "transitions",
        format!(
            "{} planned in {:.2} s ({hops} hops), {failed} without a collision-free route; max executed speed {:.0} mm/s (programmed {:.0})",
            r.transitions.len(),
            r.transition_planning_s,
            r.max_transition_speed_mm_s,
            r.transition_speed_mm_s
        ),
    );
    row(
        "joint acceleration",
        format!(
            "{:.0} deg/s² at most, executed (programmed limit {:.0})",
            r.max_joint_acceleration_deg_s2, r.joint_acceleration_limit_deg_s2
        ),
    );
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
            "{} checked steps ({} while painting, {} in inserted moves), links {:?}",
            r.collision_steps,
            r.collision_steps_painting,
            r.collision_steps_program,
            r.colliding_links
        ),
    );
    if let Some(c) = r.engine_contact_steps {
        row("engine's own contacts", format!("{c} steps with a link touching the part's surface"));
    }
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
