//! MuJoCo is linked and loads: a small MJCF model steps, and a ball in free fall follows
//! z(t) = z0 − g t²/2 to within the integrator's first-order error.

use mujoco_rs::prelude::*;

const FALLING_BALL: &str = r#"
<mujoco>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>
  <worldbody>
    <body name="ball" pos="0 0 10">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"#;

#[test]
fn free_fall_matches_closed_form() {
    let model = MjModel::from_xml_string(FALLING_BALL).expect("MJCF loads");
    let mut data = MjData::new(&model);
    let steps = 1000;
    for _ in 0..steps {
        data.step();
    }
    let t = data.time();
    assert!((t - 1.0).abs() < 1e-9, "time after 1000 steps of 1 ms: {t}");
    let z = data.qpos()[2];
    let expected = 10.0 - 0.5 * 9.81 * t * t;
    // Semi-implicit Euler over n steps of h falls by g h² n(n+1)/2, i.e. g·h·t/2 more than the
    // closed form: 4.9 mm at h = 1 ms, t = 1 s.
    let integrator_error = 0.5 * 9.81 * 0.001 * t;
    assert!(
        (z - (expected - integrator_error)).abs() < 1e-6,
        "z = {z}, closed form {expected}"
    );
}
