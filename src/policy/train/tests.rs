//! Training: overfitting one part, exact resumption, shapes and seeding, settings a resume refuses.

use super::*;
use crate::dataset::Category;
use crate::geometry::Normalization;
use crate::policy::tokens::{POSES_PER_TOKEN, POSE_DIM, TOKEN_DIM, Token, TokenNormalizer};

/// A small config that trains in seconds.
pub(crate) fn tiny_config() -> PolicyConfig {
    PolicyConfig {
        points: 64,
        pointnet_widths: vec![16, 32],
        geometry_dim: 16,
        history_hidden: 32,
        history_dim: 16,
        step_embed_dim: 16,
        unet_widths: vec![16, 32],
        groups: 4,
        chunk_tokens: 8,
        ..Default::default()
    }
}

/// A part whose path is a zig-zag of `tokens` tokens over a flat cloud.
pub(crate) fn zigzag_part(tokens: usize) -> PolicyPart {
    let n = tokens * POSES_PER_TOKEN;
    let mut out = Vec::new();
    for t in 0..tokens {
        let mut token: Token = [0.0; TOKEN_DIM];
        for k in 0..POSES_PER_TOKEN {
            let i = t * POSES_PER_TOKEN + k;
            let s = i as f32 / (n - 1) as f32;
            let pose = [s * 2.0 - 1.0, (s * 12.0).sin() * 0.5, 0.3, 0.0, 0.0, -1.0, s];
            token[k * POSE_DIM..(k + 1) * POSE_DIM].copy_from_slice(&pose);
        }
        out.push(token);
    }
    PolicyPart {
        category: Category::Cuboids,
        id: "zigzag".into(),
        points: (0..64).map(|i| [(i % 8) as f32 / 4.0 - 1.0, (i / 8) as f32 / 4.0 - 1.0, 0.0]).collect(),
        tokens: out,
        normalization: Normalization {
            center_m: [0.0; 3],
            scale_m: 1.0,
        },
        mesh: Some(crate::geometry::primitives::grid_plane(2.0, 2.0, 4, 4)),
    }
}

/// [`zigzag_part`] on the curved sheet z = `bend` · y²: the cloud, the mesh (16 × 16 cells) and
/// the path's poses lie on it, so the surface's normal turns along the path and the sheet does
/// not pass through the centre of the tokens' range (the origin of the network's space).
fn zigzag_part_on_sheet(tokens: usize, bend: f32) -> PolicyPart {
    let mut part = zigzag_part(tokens);
    for token in &mut part.tokens {
        for k in 0..POSES_PER_TOKEN {
            let y = token[k * POSE_DIM + 1];
            token[k * POSE_DIM + 2] = bend * y * y;
        }
    }
    for p in &mut part.points {
        p[2] = bend * p[1] * p[1];
    }
    let sheet = crate::geometry::primitives::grid_plane(2.0, 2.0, 16, 16);
    part.mesh = Some(sheet.map_vertices(|v| nalgebra::Point3::new(v.x, v.y, f64::from(bend) * v.y * v.y)));
    part
}

#[test]
fn overfitting_one_part_drives_the_loss_down() {
    let config = PolicyConfig {
        prediction: Prediction::Sample,
        ..tiny_config()
    };
    overfit_one_part(&config, 0.0, 600);
}

/// Local geometry, relative tokens and history noise on: the planner feeds the network the
/// patches it was trained on and maps relative chunks back, so the path is still the
/// demonstration. Relative chunks carry each chunk's error into the next one, so this
/// needs more steps: measured largest deviation 0.33 after 600 steps (relative alone), 0.06
/// after 2000 (all on).
#[test]
fn overfitting_with_every_conditioning_option_on_still_plans_the_demonstration() {
    let config = PolicyConfig {
        prediction: Prediction::Sample,
        local_points: 8,
        local_widths: vec![8, 16],
        local_dim: 8,
        relative_tokens: true,
        ..tiny_config()
    };
    overfit_one_part(&config, 0.02, 2000);
}

/// Surface features and the direct path on: the trainer computes the features on the noisy chunks, the planner on its own,
/// and a plan without the part's surface is refused. The tiny net needs more steps here to stop
/// where the demonstration does: 27 tokens for 24 after 600 steps, within ±2 after 1200.
#[test]
fn overfitting_with_surface_features_still_plans_the_demonstration() {
    let config = PolicyConfig {
        prediction: Prediction::Sample,
        surface_features: true,
        direct_path: true,
        ..tiny_config()
    };
    let policy = overfit_one_part(&config, 0.0, 1200);
    let refused = crate::policy::plan_tokens(&policy, &[zigzag_part(24).points], &[], None, &Default::default());
    assert!(matches!(refused, Err(PolicyError::NeedsMesh { .. })), "{:?}", refused.err());
}

/// With the surface anchor one demonstration on a curved sheet is still learnt (the loss falls
/// 20-fold) and planned to its length, and the anchor carries real signal there: on the
/// demonstration itself its skip term reaches past 0.3 (min-max units), so a plan that left it
/// out would miss the sheet by that. It is learnt worse than without the anchor, measured:
/// loss 0.30 → 2.6e-3 against 0.32 → 9e-5, positions 0.49 off against 0.015 — a single
/// demonstration is what sample prediction learns best, since its clean pose hardly depends on
/// the noisy one, and the anchor makes the network cancel a noise-dependent term. Whether the
/// anchor helps is a question for the real data (models/README.md).
#[test]
fn with_the_surface_anchor_a_demonstration_on_a_sheet_is_learnt() {
    let config = PolicyConfig {
        prediction: Prediction::Sample,
        surface_features: true,
        surface_anchor: true,
        ..tiny_config()
    };
    let part = zigzag_part_on_sheet(24, 0.5);
    let (planned, demo, (first, last)) = overfit_part(&config, part.clone(), 0.0, 2400);
    eprintln!("loss {first} → {last}, {} tokens, position deviation {}", planned.len(), largest_position_deviation(&planned, &demo));
    assert!(last < 0.05 * first, "loss {first} → {last}");
    assert!(planned.len().abs_diff(demo.len()) <= 2, "{} tokens planned for a {}-token demonstration", planned.len(), demo.len());
    // The skip term on the clean demonstration (ᾱ = 1), in the run's token space.
    let normalizer = crate::policy::tokens::TokenNormalizer::fit(&part.tokens);
    let h = part.tokens.len();
    let mapped: Vec<Token> = part.tokens.iter().map(|t| normalizer.normalize(t)).collect();
    let x: Vec<f32> = (0..TOKEN_DIM).flat_map(|c| mapped.iter().map(move |t| t[c])).collect();
    let surface = crate::policy::surface_features::PartSurface::new(part.mesh.as_ref().unwrap());
    let skip = crate::policy::surface_features::chunk_surface(&x, h, &normalizer, &[&surface], Some(&[1.0])).skip;
    let largest = skip.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(largest > 0.3, "largest skip term on the demonstration {largest}");
}

/// Trains `steps` steps on one zig-zag part; the loss falls 20-fold and the plan (own
/// stopping rule) is the demonstration to 0.1 and ±2 tokens.
fn overfit_one_part(config: &PolicyConfig, history_noise: f64, steps: usize) -> crate::policy::Policy {
    let dir = tempfile::tempdir().unwrap();
    let (planned, demo, (first, last)) = overfit_part_into(dir.path(), config, zigzag_part(24), history_noise, steps);
    // Measured: 0.2 → 5e-4 over 600 steps (sample prediction learns a single part fast).
    assert!(last < 0.05 * first, "loss {first} → {last}");
    // The sampled path, with the model's own stopping rule, lies close to the demonstration.
    assert!(planned.len().abs_diff(demo.len()) <= 2, "{} tokens planned for a {}-token demonstration", planned.len(), demo.len());
    let worst = planned
        .iter()
        .zip(&demo)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0f32, f32::max);
    assert!(worst < 0.1, "largest deviation from the demonstration {worst}");
    crate::policy::Policy::load(dir.path()).unwrap()
}

/// The largest difference of a planned position from the demonstration's, token by token.
fn largest_position_deviation(planned: &[Token], demo: &[Token]) -> f32 {
    planned
        .iter()
        .zip(demo)
        .flat_map(|(a, b)| (0..POSES_PER_TOKEN).flat_map(move |k| (0..3).map(move |c| (a[k * POSE_DIM + c] - b[k * POSE_DIM + c]).abs())))
        .fold(0.0f32, f32::max)
}

/// [`overfit_part_into`] in a temporary folder.
fn overfit_part(config: &PolicyConfig, part: PolicyPart, history_noise: f64, steps: usize) -> (Vec<Token>, Vec<Token>, (f64, f64)) {
    let dir = tempfile::tempdir().unwrap();
    overfit_part_into(dir.path(), config, part, history_noise, steps)
}

/// Trains `steps` steps on `part` into `dir` and plans it with the model's own stopping rule;
/// returns the planned tokens, the demonstration's, and the first and last loss.
fn overfit_part_into(dir: &std::path::Path, config: &PolicyConfig, part: PolicyPart, history_noise: f64, steps: usize) -> (Vec<Token>, Vec<Token>, (f64, f64)) {
    let parts = vec![part];
    let options = TrainOptions {
        steps,
        parts_per_batch: 2,
        chunks_per_part: 8,
        learning_rate: 3e-3,
        checkpoint_every: steps / 2,
        history_noise,
        ..Default::default()
    };
    let report = train(&parts, config, &options, dir, |_, _| {}).unwrap();
    let policy = crate::policy::Policy::load(dir).unwrap();
    let surfaces: Vec<_> = if config.surface_features {
        vec![crate::policy::surface_features::PartSurface::new(parts[0].mesh.as_ref().unwrap())]
    } else {
        Vec::new()
    };
    let planned = crate::policy::plan_tokens(
        &policy,
        &[parts[0].points.clone()],
        &surfaces,
        None,
        &crate::policy::PlanOptions {
            ddim_steps: 10,
            ..Default::default()
        },
    )
    .unwrap()
    .pop()
    .unwrap();
    (planned, parts[0].tokens.clone(), (report.first_loss, report.last_loss))
}

#[test]
fn a_resumed_run_ends_bit_identical_to_an_uninterrupted_one() {
    let parts = vec![zigzag_part(12)];
    let options = TrainOptions {
        steps: 10,
        parts_per_batch: 2,
        chunks_per_part: 4,
        checkpoint_every: 5,
        ..Default::default()
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    train(&parts, &tiny_config(), &options, a.path(), |_, _| {}).unwrap();
    let half = TrainOptions {
        steps: 5,
        ..options.clone()
    };
    train(&parts, &tiny_config(), &half, b.path(), |_, _| {}).unwrap();
    let resumed = train(&parts, &tiny_config(), &options, b.path(), |_, _| {}).unwrap();
    assert_eq!(resumed.steps_this_run, 5);
    for file in ["model.safetensors", "checkpoint.safetensors"] {
        let x = std::fs::read(a.path().join(file)).unwrap();
        let y = std::fs::read(b.path().join(file)).unwrap();
        assert!(x == y, "{file} differs after resuming");
    }
    assert_eq!(
        std::fs::read_to_string(a.path().join("loss.csv")).unwrap().lines().count(),
        11
    );
}

/// A two-step run of the tiny config on one zig-zag part, in a fresh folder.
fn two_step_run() -> (tempfile::TempDir, Vec<PolicyPart>, TrainOptions) {
    let dir = tempfile::tempdir().unwrap();
    let parts = vec![zigzag_part(12)];
    let options = TrainOptions {
        steps: 2,
        parts_per_batch: 2,
        chunks_per_part: 2,
        checkpoint_every: 2,
        ..Default::default()
    };
    train(&parts, &tiny_config(), &options, dir.path(), |_, _| {}).unwrap();
    (dir, parts, options)
}

#[test]
fn the_network_keeps_the_chunk_shape_and_planning_is_seeded() {
    let (dir, parts, _) = two_step_run();
    let policy = crate::policy::Policy::load(dir.path()).unwrap();
    let x = vec![0.0; 3 * TOKEN_DIM * 8];
    let points = vec![0.0; 3 * 64 * 3];
    let geometry = policy.denoiser.encode_geometry(&points, 3);
    assert_eq!(geometry.len(), 3 * 16);
    let t = [0f32, 50.0, 99.0];
    let h = vec![0.0; 3 * TOKEN_DIM];
    assert_eq!(policy.denoiser.forward(&x, &t, &geometry, &h, &[], &[]).len(), 3 * TOKEN_DIM * 8);
    let plan = |seed| {
        crate::policy::plan_tokens(
            &policy,
            &[parts[0].points.clone(), parts[0].points.clone()],
            &[],
            None,
            &crate::policy::PlanOptions { ddim_steps: 3, seed, ..Default::default() },
        )
        .unwrap()
    };
    let (first, again, other) = (plan(7), plan(7), plan(8));
    assert_eq!(first, again, "same seed, same paths");
    assert_ne!(first, other, "another seed, other paths");
}

/// A run folder holding other settings is refused with the keys named, and its checkpoint is
/// left as it was (starting afresh would overwrite it).
#[test]
fn a_resume_with_other_settings_is_refused_and_keeps_the_checkpoint() {
    let (dir, parts, options) = two_step_run();
    let before = std::fs::read(dir.path().join("checkpoint.safetensors")).unwrap();
    let wider = PolicyConfig { geometry_dim: 32, ..tiny_config() };
    let longer = TrainOptions { steps: 4, ..options.clone() };
    let e = train(&parts, &wider, &longer, dir.path(), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("train_state.json") && e.contains("geometry_dim: 16 → 32"), "{e}");
    let noisy = TrainOptions { history_noise: 0.1, ..longer.clone() };
    let e = train(&parts, &tiny_config(), &noisy, dir.path(), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("history_noise: 0 → 0.1"), "{e}");
    assert_eq!(std::fs::read(dir.path().join("checkpoint.safetensors")).unwrap(), before);
    // A longer run with the same settings resumes.
    assert_eq!(train(&parts, &tiny_config(), &longer, dir.path(), |_, _| {}).unwrap().steps_this_run, 2);
}

/// A warm start begins from the init model's weights and token normaliser (a run on other
/// parts, so its normaliser differs from one fitted to these), and a resumed warm start keeps
/// that normaliser whether or not `init` is given again; a network config other than the
/// init model's is refused, naming its config.json.
#[test]
fn a_warm_start_takes_the_init_models_weights_and_normaliser_and_keeps_them_on_resume() {
    let (init, _, _) = two_step_run();
    let init_policy = crate::policy::Policy::load(init.path()).unwrap();
    // The same zig-zag at half the size: every channel's range differs from the init's.
    let mut part = zigzag_part(12);
    for token in &mut part.tokens {
        token.iter_mut().for_each(|v| *v *= 0.5);
    }
    let parts = vec![part];
    let fitted = TokenNormalizer::fit(parts.iter().flat_map(|p| &p.tokens));
    assert_ne!(fitted, init_policy.normalizer, "the test needs parts of another range");
    let warm = TrainOptions {
        steps: 1,
        parts_per_batch: 2,
        chunks_per_part: 2,
        checkpoint_every: 1,
        init: Some(init.path().to_path_buf()),
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    // Zero steps would leave the weights as they start: one step moves them only a little.
    train(&parts, &tiny_config(), &TrainOptions { learning_rate: 0.0, ..warm.clone() }, dir.path(), |_, _| {}).unwrap();
    let started = crate::policy::Policy::load(dir.path()).unwrap();
    assert_eq!(started.normalizer, init_policy.normalizer);
    // At learning rate 0 the weights stay the init's; their EMA equals them up to rounding.
    let worst = started.denoiser.params().iter().zip(init_policy.denoiser.params()).map(|(a, b)| (a - b).abs() / b.abs().max(1e-3)).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "weights moved by up to {worst} (relative)");
    let resumed = TrainOptions { steps: 2, init: None, ..warm.clone() };
    train(&parts, &tiny_config(), &resumed, dir.path(), |_, _| {}).unwrap();
    assert_eq!(crate::policy::Policy::load(dir.path()).unwrap().normalizer, init_policy.normalizer);
    let wider = PolicyConfig { geometry_dim: 32, ..tiny_config() };
    let e = train(&parts, &wider, &warm, tempfile::tempdir().unwrap().path(), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("config.json") && e.contains("--init"), "{e}");
}

/// `low_step_share` 1 draws every chunk's step from the lowest `low_steps`; 0 draws exactly what
/// a run without the option drew.
#[test]
fn low_steps_are_drawn_when_asked_and_a_uniform_draw_is_unchanged() {
    let parts = vec![zigzag_part(12)];
    let config = tiny_config();
    let uniform = TrainOptions::default();
    let low = TrainOptions {
        low_step_share: 1.0,
        low_steps: 5,
        ..Default::default()
    };
    let steps = |o: &TrainOptions| Trainer::new(&parts, &config, o).batch(3).steps;
    assert!(steps(&low).iter().all(|&s| s < 5.0), "{:?}", steps(&low));
    assert!(steps(&uniform).iter().any(|&s| s >= 5.0), "{:?}", steps(&uniform));
    let same = TrainOptions {
        low_steps: 5,
        ..Default::default()
    };
    assert_eq!(Trainer::new(&parts, &config, &same).batch(3), Trainer::new(&parts, &config, &uniform).batch(3));
}

/// The surface term on a tiny run: `zigzag_part(16)` with its poses lifted to `height(x, s)` and
/// its mesh, the plane z = 0, tilted to z = 0.3 x. Returns the plan's mean distance from the
/// tilted plane (vertically, in normalised units) and the plan itself.
fn plan_with_surface_term(height: impl Fn(f32, f32) -> f32, surface_loss: f64) -> (f32, Vec<Token>) {
    let mut part = zigzag_part(16);
    for token in &mut part.tokens {
        for k in 0..POSES_PER_TOKEN {
            token[k * POSE_DIM + 2] = height(token[k * POSE_DIM], token[k * POSE_DIM + 6]);
        }
    }
    part.mesh = part.mesh.map(|m| m.map_vertices(|p| nalgebra::Point3::new(p.x, p.y, 0.3 * p.x)));
    let parts = vec![part];
    let config = PolicyConfig {
        prediction: Prediction::Sample,
        ..tiny_config()
    };
    let dir = tempfile::tempdir().unwrap();
    let options = TrainOptions {
        steps: 600,
        parts_per_batch: 2,
        chunks_per_part: 8,
        learning_rate: 3e-3,
        checkpoint_every: 600,
        low_step_share: 0.5,
        surface_loss,
        ..Default::default()
    };
    train(&parts, &config, &options, dir.path(), |_, _| {}).unwrap();
    let policy = crate::policy::Policy::load(dir.path()).unwrap();
    let plan_options = crate::policy::PlanOptions { ddim_steps: 10, ..Default::default() };
    let planned = crate::policy::plan_tokens(&policy, &[parts[0].points.clone()], &[], None, &plan_options).unwrap().pop().unwrap();
    let off: Vec<f32> = planned
        .iter()
        .flat_map(|t| (0..POSES_PER_TOKEN).map(move |k| (t[k * POSE_DIM + 2] - 0.3 * t[k * POSE_DIM]).abs()))
        .collect();
    (off.iter().sum::<f32>() / off.len() as f32, planned)
}

/// A demonstration on the mesh: the term brings the plan nearer the surface than the DDPM loss
/// alone does after the same steps (measured 0.0059 → 0.0031 normalised units at w = 4; the
/// tiny net's precision, not the term, sets the rest, and w = 20 gives 0.0044).
#[test]
fn the_surface_term_pulls_the_plan_onto_the_mesh() {
    let on = |x: f32, _| 0.3 * x;
    let ((plain, _), (pulled, _)) = (plan_with_surface_term(on, 0.0), plan_with_surface_term(on, 4.0));
    eprintln!("mean distance from the surface {plain} without the term, {pulled} with it");
    assert!(pulled < 0.7 * plain, "{pulled} with the term, {plain} without");
}

/// A demonstration that stays 0.1 … 0.3 above the mesh (every pose an overshoot, farther than
/// `ON_SURFACE`): the term leaves it alone, and the run is the one without it, bit for bit.
#[test]
fn the_surface_term_leaves_overshoots_alone() {
    let above = |x: f32, s: f32| 0.3 * x + 0.1 + 0.2 * s;
    let ((plain, a), (_, b)) = (plan_with_surface_term(above, 0.0), plan_with_surface_term(above, 4.0));
    assert!(plain > 0.05, "the plan follows the demonstration above the mesh: {plain}");
    assert_eq!(a, b);
}

/// The surface term acts on the predicted poses, so it needs sample prediction and absolute
/// positions, and a part without its mesh is refused by name.
#[test]
fn the_surface_term_needs_sample_prediction_and_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let options = TrainOptions { steps: 1, surface_loss: 1.0, ..Default::default() };
    let epsilon = train(&[zigzag_part(8)], &tiny_config(), &options, dir.path(), |_, _| {});
    assert!(matches!(epsilon, Err(PolicyError::Settings { .. })), "{:?}", epsilon.err());
    let mut meshless = zigzag_part(8);
    meshless.mesh = None;
    let sample = PolicyConfig { prediction: Prediction::Sample, ..tiny_config() };
    let relative = PolicyConfig { relative_tokens: true, ..sample.clone() };
    let refused_relative = train(&[zigzag_part(8)], &relative, &options, dir.path(), |_, _| {});
    assert!(matches!(refused_relative, Err(PolicyError::Settings { .. })), "{:?}", refused_relative.err());
    let refused = train(&[meshless], &sample, &options, dir.path(), |_, _| {});
    assert!(matches!(refused, Err(PolicyError::NeedsMesh { .. })), "{:?}", refused.err());
}
