//! `covsim eval`: the main job. A path executed on a scene's robot, the paint it deposits, and
//! the paper's geometric metrics beside the execution-aware ones; writes metrics.json, report.md,
//! eval.rrd and thickness.png.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use covsim::atomic_write::{StagedFolder, write_atomically, write_json_atomically};
use covsim::eval::{EvalMetrics, PathEvaluation, eval_metrics, evaluate_path};
use covsim::report::program_csv::write_program_csv;
use covsim::report::thickness_png::film_caption;
use covsim::report::{comparison_rows, markdown_table, write_rrd, write_thickness_png};
use covsim::scene::Scene;
use covsim::sim::program::{ScenePart, load_part};
use covsim::sim::robot_check::UnreachablePoses;
use covsim::speed_plan::{SpeedPlanOptions, plan_speeds_in_scene};
use covsim::spray::face_to_vertex;
use covsim::trajectory::{PathFormat, PathWriteOptions, Trajectory, read_path, write_path};

/// Where the path comes from when no file is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Planner {
    /// The expert raster planner (the scene part's demonstration).
    Expert,
    /// The shipped diffusion policy, the paper's method.
    Policy,
    /// The shipped policy through the deployable guided planner (surface guidance, bounded
    /// repair, execution-aware choice among --candidates per chunk).
    Guided,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Scene file (TOML; `covsim scene defaults` prints one).
    #[arg(long)]
    scene: PathBuf,
    /// Path to evaluate, in the part frame.
    #[arg(long, conflicts_with = "planner")]
    path: Option<PathBuf>,
    /// Format of --path and --reference [default: from the extension].
    #[arg(long, value_enum)]
    path_format: Option<PathFormat>,
    /// Plan the path instead of reading one [default: expert, when no --path].
    #[arg(long, value_enum)]
    planner: Option<Planner>,
    /// Reference path for PCD and MaskPlanner's coverage rule: a file, or `expert` for the
    /// scene part's expert path. It is executed and painted too.
    #[arg(long)]
    reference: Option<String>,
    /// DDIM steps K for --planner policy|guided.
    #[arg(long, default_value_t = 100)]
    ddim_steps: usize,
    /// The policy of --planner policy|guided: a model folder (`covsim train` output).
    #[arg(long, default_value = super::plan::DEFAULT_MODEL)]
    model: PathBuf,
    /// Candidates per chunk of --planner guided.
    #[arg(long, default_value_t = covsim::policy::GuidedOptions::default().candidates)]
    candidates: usize,
    /// Re-time the path's strokes so that their film stays in spec: each stroke segment runs at
    /// its own share of the scene's stroke speed, within --speed-scale-range, and each stroke
    /// is sprayed at its own share of the gun's flow, within --flow-scale-range, planned on the
    /// scene's executed program (docs/speed-plan.md). Any path; --planner guided does it unless
    /// --no-speed-plan. Replaces a speed plan the path file carries.
    #[arg(long, conflicts_with = "no_speed_plan")]
    speed_plan: bool,
    /// --planner guided runs its strokes at the scene's stroke speed and the gun's flow, without
    /// a speed plan.
    #[arg(long)]
    no_speed_plan: bool,
    /// Slowest and fastest share of the scene's stroke speed a --speed-plan may give a segment,
    /// as MIN,MAX.
    #[arg(long, value_parser = parse_scale_range, default_value = "0.5,2.5")]
    speed_scale_range: (f64, f64),
    /// Least and largest share of the gun's flow a --speed-plan may spray a stroke at, as
    /// MIN,MAX (one flow per stroke, set while the gun is off; 1,1: the gun's flow throughout;
    /// a MAX above 1 lets it spray more than the gun's flow). The nominal timing (the scene's
    /// speed, the gun's flow) is always among the timings measured and may be kept.
    #[arg(long, value_parser = parse_scale_range, default_value = "0.5,1")]
    flow_scale_range: (f64, f64),
    /// Output folder (created): metrics.json, report.md, eval.rrd, thickness.png, program.csv,
    /// and path.csv when the path was planned or speed-planned here.
    #[arg(long)]
    out: PathBuf,
    /// Exit with code 3 when the path's verdict is FAIL (see `covsim execute --strict`); the
    /// verdict is in metrics.json either way.
    #[arg(long)]
    strict: bool,
    /// The physics engine that runs the program [default: the scene's `sim.engine`, mujoco]
    /// (`covsim execute --engine both` compares the two).
    #[arg(long, value_enum)]
    engine: Option<covsim::sim::EngineKind>,
    // Last: the flags' help heading holds for the arguments after them.
    #[command(flatten)]
    guided_flags: super::guided_flags::GuidedFlags,
}

/// `MIN,MAX`, two numbers (their ranges are the speed plan's to check).
fn parse_scale_range(text: &str) -> Result<(f64, f64), String> {
    let numbers: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match numbers[..] {
        [min, max] => Ok((min, max)),
        _ => Err(format!("expected MIN,MAX (two numbers), got {text:?}")),
    }
}

/// What to give instead of a mesh part's missing expert path.
const EXPERT_HINT: &str = "give --path, or plan one with --planner guided (or policy)";

/// Executes and paints `path`, saying how long it took.
fn evaluate(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
    what: &str,
    scene_file: &Path,
) -> anyhow::Result<PathEvaluation> {
    let started = Instant::now();
    eprintln!(
        "{what}: executing {} poses and depositing paint ...",
        path.len()
    );
    let eval =
        evaluate_path(scene, part, path).with_context(|| scene_file.display().to_string())?;
    eprintln!(
        "{what}: {:.1} s program, {} sim steps, {} spray samples on {} faces, {:.1} s wall",
        eval.run.report.cycle_time_s,
        eval.run.report.sim_steps,
        eval.samples.len(),
        eval.surface.areas().len(),
        started.elapsed().as_secs_f64()
    );
    Ok(eval)
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    // A guided planner's setting changes nothing for another path: refused, not ignored.
    if a.planner != Some(Planner::Guided) {
        let candidates = (a.candidates != covsim::policy::GuidedOptions::default().candidates).then_some("--candidates");
        if let Some(flag) = candidates.or_else(|| a.guided_flags.changed_flag()) {
            anyhow::bail!("{flag} is a setting of the guided planner: it needs --planner guided");
        }
    }
    let mut scene = Scene::load(&a.scene)?;
    if let Some(engine) = a.engine {
        scene.sim.engine = engine;
    }
    let part = load_part(&scene)?;
    // The speed plan's options are checked before anything is planned.
    let speed_plan_options = SpeedPlanOptions {
        min_scale: a.speed_scale_range.0,
        max_scale: a.speed_scale_range.1,
        min_flow_scale: a.flow_scale_range.0,
        max_flow_scale: a.flow_scale_range.1,
        ..Default::default()
    };
    if let Err(e) = speed_plan_options.check() {
        let flag = if e.name.contains("flow") { "--flow-scale-range" } else { "--speed-scale-range" };
        return Err(anyhow::Error::new(e).context(flag));
    }
    let mut repair_report = None;
    let mut robot_check = None;
    let planner = a.planner.unwrap_or(Planner::Expert);
    let (mut path, mut source) = match (&a.path, planner) {
        (Some(p), _) => (read_path(p, a.path_format)?, p.display().to_string()),
        (None, Planner::Expert) => (super::execute::scene_expert(&part, &a.scene, EXPERT_HINT)?, "expert".to_string()),
        (None, planner @ (Planner::Policy | Planner::Guided)) => {
            let policy = covsim::policy::Policy::load(&a.model).with_context(|| format!("--model {}", a.model.display()))?;
            // The scene's gun sets the guided planner's nozzle, footprint and film weights.
            let guided = (planner == Planner::Guided)
                .then(|| a.guided_flags.options(a.candidates, covsim::policy::GuidedOptions::default()))
                .transpose()?
                .map(|g| g.with_gun(&scene.gun.spray_gun()));
            let options = covsim::policy::PlanOptions {
                ddim_steps: a.ddim_steps,
                ..Default::default()
            };
            let (mut path, repair) =
                super::plan::plan_one(&policy, &part.mesh, part.category, &options, guided.as_ref())?;
            if guided.is_some() {
                // The guided planner sees the robot: poses where the arm would come within 10 mm
                // of the part, or that it cannot reach, are left out (never moved).
                let (kept, check) = covsim::sim::robot_check::check_path_on_robot(&scene, &part, &path, UnreachablePoses::LeaveOut)
                    .with_context(|| a.scene.display().to_string())?;
                eprintln!("{}", check.summary("guided"));
                path = kept;
                robot_check = Some(check);
            }
            let name = if guided.is_some() { "guided" } else { "policy" };
            let source = format!(
                "{name} {} (K = {}{})",
                a.model.display(),
                a.ddim_steps,
                guided.map_or(String::new(), |g| format!(", {} candidates", g.candidates))
            );
            repair_report = repair;
            (path, source)
        }
    };
    let speed_plan = if a.speed_plan || (a.path.is_none() && planner == Planner::Guided && !a.no_speed_plan) {
        let options = speed_plan_options;
        eprintln!(
            "speed plan: the film of each stroke segment measured on the executed program, {} runs ...",
            options.executed_passes + 1
        );
        let (timed, report) = plan_speeds_in_scene(&scene, &part, &path, &options).context("--speed-plan")?;
        eprintln!("{}", report.summary());
        path = timed;
        source.push_str(", speed-planned");
        Some(report)
    } else {
        None
    };
    let reference = match a.reference.as_deref() {
        None => None,
        Some("expert") => Some(super::execute::scene_expert(&part, &a.scene, EXPERT_HINT)?),
        Some(file) => Some(read_path(Path::new(file), a.path_format)?),
    };
    // Everything is written to a staging folder and moved into --out at the end: a run that
    // fails part-way leaves --out as it was.
    let staged = StagedFolder::new(&a.out).with_context(|| a.out.display().to_string())?;
    let eval = evaluate(&scene, &part, &path, "path", &a.scene)?;
    let reference_eval = reference
        .as_ref()
        .map(|r| evaluate(&scene, &part, r, "reference", &a.scene))
        .transpose()?;
    let spec = scene.film.spec();
    let mut metrics = eval_metrics(
        &part,
        &source,
        &path,
        &eval,
        reference.as_ref().zip(reference_eval.as_ref()),
        &scene,
    )
    .with_context(|| source.clone())?;
    metrics.repair = repair_report;
    metrics.planned_robot_check = robot_check;
    // A path planned or re-timed here is what a user deploys: it is written beside its metrics.
    let writes_path = a.path.is_none() || speed_plan.is_some();
    metrics.speed_plan = speed_plan;
    let json = staged.path("metrics.json");
    write_json_atomically(&json, &metrics).with_context(|| json.display().to_string())?;
    let png = staged.path("thickness.png");
    let face_um: Vec<f64> = eval
        .deposition
        .thickness_m
        .iter()
        .map(|t| t * 1e6)
        .collect();
    let vertex_um = face_to_vertex(eval.surface.mesh(), eval.surface.areas(), &face_um);
    let caption = film_caption(&metrics.paint, &spec);
    write_thickness_png(&png, eval.surface.mesh(), &vertex_um, &spec, &caption)?;
    let rrd = staged.path("eval.rrd");
    eprintln!("writing eval.rrd ...");
    write_rrd(&rrd, &eval, &path, reference.as_ref(), &spec)?;
    let table = markdown_table(&comparison_rows(&metrics));
    let md = staged.path("report.md");
    write_atomically(&md, |w| {
        write!(
            w,
            "{}",
            report_markdown(&a.scene, &metrics, &table, 2.0 * spec.target_um)
        )
    })
    .with_context(|| md.display().to_string())?;
    if writes_path {
        let file = staged.path("path.csv");
        write_path(&path, &file, &PathWriteOptions::default()).with_context(|| file.display().to_string())?;
    }
    let program = staged.path("program.csv");
    write_program_csv(&program, &eval.run).with_context(|| program.display().to_string())?;
    staged.commit().with_context(|| a.out.display().to_string())?;
    println!("{table}");
    println!(
        "wrote metrics.json, report.md, eval.rrd, thickness.png, program.csv{} in {}",
        if writes_path { " and path.csv" } else { "" },
        a.out.display()
    );
    super::conclude(&metrics.execution.report.verdict, a.strict)
}

fn report_markdown(scene: &Path, m: &EvalMetrics, table: &str, scale_max_um: f64) -> String {
    let p = &m.paint;
    format!(
        "# covsim eval\n\n\
         - scene: `{scene}`\n\
         - part: {category}, path: {source} ({poses} poses, {strokes} strokes)\n\
         - film: {faces} faces (edges ≤ {edge} mm), {samples} spray samples\n{speed_plan}\n\
         {table}\n\
         Planned = the paper's geometric metrics of the path as given; executed = the same metrics of the\n\
         executed deposit points (nozzle + standoff along the executed spray axis) at the planned times,\n\
         and everything measured on the film. Geometric coverage: faces within r = 0.1 (normalised by the\n\
         category scale) of a segment, across strokes (the paper's protocol).\n\n\
         Paint (dry film): sprayed {sprayed:.2} cm³ = landed {landed:.2} + missed {missed:.2} + lost to the air\n\
         {lost:.2} (balance error {balance:.2e}); deposited while the robot was in collision: {in_collision:.2} %.\n\n\
         ![thickness](thickness.png)\n\n\
         Thickness map: front, back, top and an oblique view of the part frame; colour 0 … {max:.0} µm,\n\
         grey = no paint. The rerun log `eval.rrd` replays the film building up (`covsim view <this folder>`).\n",
        scene = scene.display(),
        category = m.category,
        source = m.path_source,
        poses = m.planned.poses,
        strokes = m.planned.strokes,
        faces = p.faces,
        edge = p.max_edge_mm,
        samples = p.samples,
        sprayed = p.sprayed_cc,
        landed = p.landed_cc,
        missed = p.missed_cc,
        lost = p.lost_cc,
        balance = p.balance_error,
        in_collision = 100.0 * p.landed_in_collision_share,
        max = scale_max_um,
        speed_plan = m.speed_plan.as_ref().map_or(String::new(), |r| format!("- {}\n", r.summary())),
    )
}

#[cfg(test)]
mod tests {
    use super::parse_scale_range;

    #[test]
    fn a_scale_range_is_two_numbers() {
        assert_eq!(parse_scale_range("0.5,2.5"), Ok((0.5, 2.5)));
        assert_eq!(parse_scale_range(" 0.8 , 1.2"), Ok((0.8, 1.2)));
        for bad in ["1", "1,2,3", "a,b", ""] {
            assert!(parse_scale_range(bad).is_err(), "{bad}");
        }
    }
}
