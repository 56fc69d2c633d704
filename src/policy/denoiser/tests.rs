//! The hand-written network against the candle definition (`policy::network`) and candle's
//! autograd, on the same weights and batch: output, loss and every parameter's gradient.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::policy::network;

fn tiny_config(use_history: bool) -> PolicyConfig {
    PolicyConfig {
        pointnet_widths: vec![16, 32],
        geometry_dim: 16,
        history_hidden: 32,
        history_dim: 16,
        step_embed_dim: 16,
        unet_widths: vec![16, 32, 48],
        groups: 4,
        chunk_tokens: 8,
        use_history,
        ..Default::default()
    }
}

/// Random values for every parameter (norm weights and biases included, so that none of
/// them sits at a value where a mistake would cancel).
fn random_params(layout: &ParamLayout, rng: &mut impl Rng) -> Vec<f32> {
    (0..layout.len()).map(|_| rng.random_range(-0.5..0.5)).collect()
}

fn random(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// The candle network on the same weights.
fn candle_net(config: &PolicyConfig, layout: &ParamLayout, params: &[f32]) -> (network::Denoiser, VarMap) {
    let varmap = network::var_map(&layout.to_tensors(params, "")).unwrap();
    let net = network::Denoiser::new(config, VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu)).unwrap();
    assert_eq!(varmap.all_vars().len(), layout.entries().len(), "both networks have the same tensors");
    (net, varmap)
}

fn max_abs(x: &[f32]) -> f32 {
    x.iter().fold(0.0f32, |m, v| m.max(v.abs()))
}

fn check_against_candle(config: &PolicyConfig, parts: usize, points: usize, chunks_per_part: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let net = Network::new(config);
    let params = random_params(net.layout(), &mut rng);
    let (reference, varmap) = candle_net(config, net.layout(), &params);
    let h = config.chunk_tokens;
    let chunks = parts * chunks_per_part;
    let cloud = random(parts * points * 3, &mut rng);
    let part_of_chunk: Vec<u32> = (0..chunks).map(|c| (c / chunks_per_part) as u32).collect();
    let history = random(chunks * TOKEN_DIM, &mut rng);
    let local = random(chunks * config.local_points * 3, &mut rng);
    let noisy = random(chunks * TOKEN_DIM * h, &mut rng);
    let surface_dim = net.surface_dim();
    let surface = random(chunks * surface_dim * h, &mut rng);
    let target = random(chunks * TOKEN_DIM * h, &mut rng);
    let steps: Vec<f32> = (0..chunks).map(|_| rng.random_range(0..100) as f32).collect();
    let batch = TrainingBatch {
        points: &cloud,
        parts,
        part_of_chunk: &part_of_chunk,
        history: &history,
        local: &local,
        surface: &surface,
        noisy: &noisy,
        skip: &[],
        steps: &steps,
        target: &target,
        penalty: None,
    };
    let mut grads = Gradients::new(&net);
    let loss = net.loss_and_gradient(&params, &batch, &mut grads);
    let grad = grads.sum();

    let dev = Device::Cpu;
    let g_parts = reference.encode_geometry(&Tensor::from_slice(&cloud, (parts, points, 3), &dev).unwrap()).unwrap();
    let g = g_parts.index_select(&Tensor::from_slice(&part_of_chunk, chunks, &dev).unwrap(), 0).unwrap();
    let mut x = Tensor::from_slice(&noisy, (chunks, TOKEN_DIM, h), &dev).unwrap();
    if surface_dim > 0 {
        let features = Tensor::from_slice(&surface, (chunks, surface_dim, h), &dev).unwrap();
        x = Tensor::cat(&[&x, &features], 1).unwrap();
    }
    let t = Tensor::from_slice(&steps, chunks, &dev).unwrap();
    let hist = Tensor::from_slice(&history, (chunks, TOKEN_DIM), &dev).unwrap();
    let local_tensor = (config.local_points > 0).then(|| Tensor::from_slice(&local, (chunks, config.local_points, 3), &dev).unwrap());
    let out = reference.forward(&x, &t, &g, &hist, local_tensor.as_ref()).unwrap();
    let want_loss = (&out - Tensor::from_slice(&target, (chunks, TOKEN_DIM, h), &dev).unwrap())
        .unwrap()
        .sqr()
        .unwrap()
        .mean_all()
        .unwrap();
    let grads = want_loss.backward().unwrap();
    let want_loss = want_loss.to_scalar::<f32>().unwrap();

    // Forward: the planning path (per-part geometry, then the U-Net) gives candle's output.
    let geometry = net.encode_geometry(&params, &cloud, parts);
    let geometry: Vec<f32> = part_of_chunk
        .iter()
        .flat_map(|&p| geometry[p as usize * config.geometry_dim..][..config.geometry_dim].to_vec())
        .collect();
    let ours = net.forward(&params, &noisy, &steps, &geometry, &history, &local, &surface);
    let theirs: Vec<f32> = out.flatten_all().unwrap().to_vec1().unwrap();
    let scale = max_abs(&theirs);
    let worst = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    // f32 sums in another order, through ~40 layers: measured 4–7e-7 of the largest output.
    assert!(worst <= 2e-5 * scale, "output differs by {worst} (scale {scale})");
    assert!((loss - want_loss).abs() <= 1e-5 * want_loss, "loss {loss} vs candle's {want_loss}");

    let data = varmap.data().lock().unwrap();
    let mut worst_ratio = 0.0f32;
    for entry in net.layout().entries() {
        let var = &data[&entry.name];
        let want: Vec<f32> = grads.get(var).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let got = net.layout().values(grad, &entry.name).unwrap();
        let scale = max_abs(&want).max(1e-6);
        let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        // Relative to the tensor's largest gradient: f32 reductions in different orders agree
        // to 1.6–2.5e-6 of that scale (measured); a wrong or missing term is O(1).
        assert!(worst <= 1e-4 * scale, "{}: gradient differs by {worst} (scale {scale})", entry.name);
        worst_ratio = worst_ratio.max(worst / scale);
    }
    eprintln!("output {:.1e}, loss {loss} vs {want_loss}, worst gradient / scale {worst_ratio:.1e}", worst / scale.max(1e-6));
}

#[test]
fn loss_output_and_gradients_match_candle_autograd() {
    check_against_candle(&tiny_config(true), 3, 64, 2);
}

#[test]
fn without_history_the_gradients_match_candle_too() {
    check_against_candle(&tiny_config(false), 2, 48, 3);
}

/// The local PointNet (`policy::local_geometry`) and its place at the end of the condition.
#[test]
fn with_local_geometry_the_gradients_match_candle_too() {
    let config = PolicyConfig {
        local_points: 12,
        local_widths: vec![8, 16],
        local_dim: 8,
        ..tiny_config(true)
    };
    check_against_candle(&config, 2, 48, 3);
}

/// The surface features (`policy::surface_features`) as extra input channels of the U-Net.
#[test]
fn with_surface_features_the_gradients_match_candle_too() {
    let config = PolicyConfig {
        surface_features: true,
        ..tiny_config(true)
    };
    check_against_candle(&config, 2, 48, 3);
}

/// The direct path from the input to the output, with and without surface features.
#[test]
fn with_the_direct_path_the_gradients_match_candle_too() {
    for surface_features in [false, true] {
        let config = PolicyConfig {
            surface_features,
            direct_path: true,
            ..tiny_config(true)
        };
        check_against_candle(&config, 2, 48, 3);
    }
}

/// A network widened to read surface features and to add the direct path, from one that does
/// neither (`ParamLayout::widened_from`, the warm start), outputs what the narrow one did,
/// whatever the features hold; a layout that changes more than that is refused.
#[test]
fn a_widened_network_starts_from_the_narrow_ones_output() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let narrow_config = tiny_config(true);
    let wide_config = PolicyConfig {
        surface_features: true,
        direct_path: true,
        ..narrow_config.clone()
    };
    let (narrow, wide) = (Network::new(&narrow_config), Network::new(&wide_config));
    let params = random_params(narrow.layout(), &mut rng);
    let widened = wide.layout().widened_from(narrow.layout(), &params).unwrap();
    let (b, h) = (3, narrow_config.chunk_tokens);
    let x = random(b * TOKEN_DIM * h, &mut rng);
    let steps = [3.0, 40.0, 99.0];
    let geometry = random(b * narrow_config.geometry_dim, &mut rng);
    let history = random(b * TOKEN_DIM, &mut rng);
    let features = random(b * wide_config.surface_channels() * h, &mut rng);
    let want = narrow.forward(&params, &x, &steps, &geometry, &history, &[], &[]);
    let got = wide.forward(&widened, &x, &steps, &geometry, &history, &[], &features);
    let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(worst <= 1e-6 * max_abs(&want), "outputs differ by {worst}");
    let other = Network::new(&PolicyConfig {
        unet_widths: vec![16, 32, 64],
        ..narrow_config
    });
    assert!(matches!(other.layout().widened_from(narrow.layout(), &params), Err(ParamError::Shape { .. })));
}

#[test]
fn the_shipped_shapes_match_candle() {
    check_against_candle(&PolicyConfig::default(), 2, 128, 2);
}

/// Parameter files written from the flat buffer read back into the same buffer.
#[test]
fn tensors_round_trip_through_names() {
    let net = Network::new(&tiny_config(true));
    let params = net.layout().initial_values(5);
    let tensors = net.layout().to_tensors(&params, "model.");
    assert_eq!(net.layout().from_tensors(&tensors, "model.").unwrap(), params);
    let mut missing = tensors.clone();
    missing.remove("model.unet.out.bias");
    assert!(matches!(net.layout().from_tensors(&missing, "model."), Err(ParamError::Missing { .. })));
}


/// A skip term s added to the output is the same objective as the target moved by −s:
/// ((y + s) − t)² = (y − (t − s))², so loss and gradient agree to rounding.
#[test]
fn a_skip_term_is_the_target_moved_by_it() {
    let config = tiny_config(true);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let net = Network::new(&config);
    let params = random_params(net.layout(), &mut rng);
    let (h, parts, chunks) = (config.chunk_tokens, 2, 4);
    let cloud = random(parts * config.points * 3, &mut rng);
    let part_of_chunk: Vec<u32> = (0..chunks).map(|c| (c / 2) as u32).collect();
    let history = random(chunks * TOKEN_DIM, &mut rng);
    let noisy = random(chunks * TOKEN_DIM * h, &mut rng);
    let target = random(chunks * TOKEN_DIM * h, &mut rng);
    let skip = random(chunks * TOKEN_DIM * h, &mut rng);
    let moved: Vec<f32> = target.iter().zip(&skip).map(|(t, s)| t - s).collect();
    let steps: Vec<f32> = (0..chunks).map(|_| rng.random_range(0..100) as f32).collect();
    let run = |skip: &[f32], target: &[f32]| {
        let training = TrainingBatch {
            points: &cloud,
            parts,
            part_of_chunk: &part_of_chunk,
            history: &history,
            local: &[],
            surface: &[],
            noisy: &noisy,
            skip,
            steps: &steps,
            target,
            penalty: None,
        };
        let mut grads = Gradients::new(&net);
        let loss = net.loss_and_gradient(&params, &training, &mut grads);
        (loss, grads.sum().to_vec())
    };
    let (with_skip, grad_skip) = run(&skip, &target);
    let (moved_loss, grad_moved) = run(&[], &moved);
    assert!((with_skip - moved_loss).abs() <= 1e-5 * moved_loss.abs(), "{with_skip} vs {moved_loss}");
    let worst = grad_skip.iter().zip(&grad_moved).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(worst <= 1e-4 * max_abs(&grad_moved), "gradients differ by {worst}");
    assert!(max_abs(&grad_moved) > 0.0);
}
