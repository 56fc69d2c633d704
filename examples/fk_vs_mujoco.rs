//! covsim's forward kinematics of a scene's robot against MuJoCo's reading of the same URDF, as
//! `covsim execute` gives it to MuJoCo: the largest nozzle position and orientation differences
//! over random joint positions within the limits.
//!
//! `cargo run --release --example fk_vs_mujoco -- SCENE.toml [CONFIGURATIONS]`

use std::path::PathBuf;

use anyhow::Context;
use covsim::scene::Scene;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let scene_path = PathBuf::from(args.next().context("usage: fk_vs_mujoco SCENE.toml [CONFIGURATIONS]")?);
    let configurations: usize = args.next().map_or(Ok(1000), |n| n.parse()).context("CONFIGURATIONS is a count")?;
    let scene = Scene::load(&scene_path)?;
    let robot = scene.robot.load_model()?;
    let agreement = covsim::sim::fk_agreement(&scene.robot.source(), &robot, configurations, 42)?;
    println!(
        "{}: {} joints, {} configurations: nozzle position differs by up to {:.3e} m, orientation by up to {:.3e} rad",
        scene_path.display(),
        robot.dof(),
        agreement.configurations,
        agreement.max_position_m,
        agreement.max_angle_rad
    );
    Ok(())
}
