//! The documented scene file of `covsim scene defaults`.

use super::{PartSource, Scene};
use crate::spray::FluxProfile;

/// A complete scene file with every key documented, holding the defaults.
pub fn defaults_toml() -> String {
    let s = Scene::default();
    let (b, p) = (s.robot.base, s.part.pose);
    let PartSource::Procedural {
        category,
        seed,
        index,
    } = s.part.source
    else {
        unreachable!("the default part is procedural")
    };
    format!(
        r#"# covsim scene. Lengths in metres unless a key says otherwise; relative paths are relative
# to this file.

[robot]
urdf = "{urdf}"            # the arm (URDF)
tool_link = "{tool}"                                   # nozzle TCP link; its x axis is the spray axis
home_deg = {home:?}              # revolute joint positions before the program starts, degrees
home_mm = {home_mm:?}                 # prismatic joints (the rail, see robots/README.md), mm
base = {{ xyz_m = {bx:?}, rpy_deg = {br:?} }}   # root link pose in the world (rpy: URDF convention)
# package_paths = ["ros_ws/src"]          # folders holding ROS packages for package:// mesh URIs
# tool = {{ parent_link = "tool0", xyz_m = [0.3, 0, 0], rpy_deg = [0, 0, 0], gun_radius_m = 0.03 }}
#                                          # a gun for a URDF without a nozzle link: tool_link names the frame it adds

[part]
# kind = "procedural": category, seed and index as in `covsim dataset generate`
# kind = "dataset":    root = "../data/benchmark", category = "cuboids", id = "00000"
# kind = "mesh":       file = "part.obj", unit = "mm", category = "cuboids" (a path must then be given)
source = {{ kind = "procedural", category = "{cat}", seed = {seed}, index = {index} }}
pose = {{ xyz_m = {px:?}, rpy_deg = {pr:?} }}   # part frame in the world; part +z faces the gun
turntable = {{ speed_deg_s = {tt:?} }}       # optional: turns the part in 90° steps between strokes
# turntable = {{ speed_deg_s = {tt:?}, table = {{ radius_m = 0.4, thickness_m = 0.05 }} }}  # with its plate under the part as an obstacle

[gun]
standoff_m = {standoff:?}            # nozzle to deposit point along the spray axis
cone_half_angle_deg = {cone:?}
flow_cc_min = {flow:?}             # paint flow, cm^3/min
profile = {{ kind = "beta", beta = {beta:?} }}   # footprint at the standoff: beta (1 - r²/R²)^(beta-1), or {{ kind = "gaussian", sigma_share = 0.4 }}
solids_share = {solids:?}           # volume solids of the paint (the dry film)
transfer_efficiency = {te:?}    # share of the solids that stays on a surface filling the cone
max_range_m = {range:?}            # paint farther than this from the nozzle is lost

[film]
target_um = {target:?}             # target dry film thickness
tolerance_um = {tol:?}          # in spec: target ± tolerance
threshold_um = {thr:?}          # a face counts as painted from this film on
relative_threshold = {rel:?}     # relative coverage threshold, share of the target
max_edge_mm = {edge:?}           # the part is refined to this edge length for deposition
deposition_interval_s = {interval:?}  # paint is deposited from the executed nozzle pose this often
sweep_samples = {sweep}              # samples whose occlusion is decided at their sweep's ends (1: each on its own)
snapshots = {snapshots}               # film snapshots in the rerun log
# min_coverage = 0.95             # eval's verdict fails below this coverage (share of the area ≥ threshold_um)
# min_in_spec = 0.8               # eval's verdict fails below this share of the area within target ± tolerance

[motion]
tcp_speed_mm_s = {tcp:?}            # nozzle speed along strokes
transition_speed_mm_s = {trans:?}     # nozzle speed between strokes
joint_speed_share = {share:?}          # share of the URDF joint speed limits the program may use
joint_acceleration_deg_s2 = {acc:?}  # acceleration limit, every revolute joint
prismatic_acceleration_mm_s2 = {lin_acc:?}  # acceleration limit of prismatic joints (a rail)
clearance_mm = {clear:?}            # approach and retreat over this distance along the spray axis
approach_speed_mm_s = {appr:?}      # nozzle speed of approaches and retreats
planning_margin_mm = {margin:?}       # transitions keep this far from the part where they can (0: exact shapes)
max_hop_mm = {hop:?}              # strokes whose ends lie this close are joined by a gun-off hop, not retreat + transition + approach (0: never)

[sim]
timestep_s = {dt:?}             # simulation timestep (either engine)
servo_bandwidth_hz = {bw:?}     # closed-loop bandwidth of every joint servo
servo_damping_ratio = {zeta:?}     # damping ratio of every joint servo
engine = "mujoco"             # physics engine: "mujoco" or "rapier" (`covsim execute --engine both` compares)
"#,
        urdf = s.robot.urdf.display(),
        tool = s.robot.tool_link,
        home = s.robot.home_deg,
        home_mm = s.robot.home_mm,
        bx = b.xyz_m,
        br = b.rpy_deg,
        cat = category.name(),
        px = p.xyz_m,
        pr = p.rpy_deg,
        tt = s.part.turntable.map_or(0.0, |t| t.speed_deg_s),
        standoff = s.gun.standoff_m,
        cone = s.gun.cone_half_angle_deg,
        flow = s.gun.flow_cc_min,
        beta = match s.gun.profile {
            FluxProfile::Beta { beta } => beta,
            FluxProfile::Gaussian { .. } => unreachable!("the default profile is beta"),
        },
        solids = s.gun.solids_share,
        te = s.gun.transfer_efficiency,
        range = s.gun.max_range_m,
        target = s.film.target_um,
        tol = s.film.tolerance_um,
        thr = s.film.threshold_um,
        rel = s.film.relative_threshold,
        edge = s.film.max_edge_mm,
        interval = s.film.deposition_interval_s,
        sweep = s.film.sweep_samples,
        snapshots = s.film.snapshots,
        tcp = s.motion.tcp_speed_mm_s,
        trans = s.motion.transition_speed_mm_s,
        share = s.motion.joint_speed_share,
        acc = s.motion.joint_acceleration_deg_s2,
        lin_acc = s.motion.prismatic_acceleration_mm_s2,
        clear = s.motion.clearance_mm,
        appr = s.motion.approach_speed_mm_s,
        margin = s.motion.planning_margin_mm,
        hop = s.motion.max_hop_mm,
        dt = s.sim.timestep_s,
        bw = s.sim.servo_bandwidth_hz,
        zeta = s.sim.servo_damping_ratio,
    )
}
