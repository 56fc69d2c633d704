//! The policy plans the same bits on every CPU and at every thread count (issue 23).
//!
//! Golden outputs of the shipped model, committed in `tests/fixtures/reproducible_policy.json`:
//! - a denoiser call: three rows at three diffusion steps on a shelf's cloud;
//! - a short planned path: three chunks of a cuboid at K = 10 (the oracle's length, so that the
//!   stopping rule stays out of it);
//! - `covsim plan` on the shelves scene at K = 4, through the CLI: the path file's bytes.
//!
//! The first two are checked on every fixed-order kernel this CPU runs, at one, two and three
//! threads; the third with each kernel named in `COVSIM_MATMUL_KERNEL`. A CPU with AVX-512 thus
//! checks the AVX2 and the portable kernels too, and the committed bits tie every machine to the
//! one that wrote them.
//!
//! The kernel of a process is global (`MatmulKernel::select`): only one test here selects it.
//! After an intended change of the model or the network, rewrite the fixture with
//! `COVSIM_BLESS=1 cargo test --test reproducible_policy` and say why in the commit.

use std::path::{Path, PathBuf};
use std::process::Command;

use covsim::dataset::Category;
use covsim::dataset::generate::{GenerateOptions, generate_part};
use covsim::geometry::{Normalization, ScaleSource};
use covsim::policy::denoiser::{KERNEL_ENV, MatmulKernel};
use covsim::policy::surface_features::PartSurface;
use covsim::policy::tokens::TOKEN_DIM;
use covsim::policy::{Oracle, PlanOptions, Policy, normalised_cloud, plan_tokens};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

const FIXTURE: &str = "tests/fixtures/reproducible_policy.json";
const PLAN_SCENE: &str = "scenes/shelves.toml";
const PLAN_DDIM_STEPS: usize = 4;

fn repo(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(file)
}

fn blessing() -> bool {
    std::env::var_os("COVSIM_BLESS").is_some_and(|v| v == "1")
}

/// What the fixture holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Golden {
    /// sha256 of the model's weights: the outputs below are this model's.
    model_sha256: String,
    /// The denoiser call's output (3, 28, H).
    denoiser_output: Vec<f32>,
    /// sha256 of its little-endian bytes.
    denoiser_sha256: String,
    /// The short path's tokens, 28 values each.
    short_path: Vec<f32>,
    /// sha256 of their little-endian bytes.
    short_path_sha256: String,
    /// Bytes of the `covsim plan` path file.
    plan_bytes: usize,
    /// Their sha256.
    plan_sha256: String,
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn sha256_f32(values: &[f32]) -> String {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    sha256_hex(&bytes)
}

/// Inputs from integer arithmetic alone (no library function that could differ between
/// machines): a 64-bit LCG's top 24 bits, exactly in [−1, 1).
fn inputs(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (s >> 40) as f32 / (1u32 << 23) as f32 - 1.0
        })
        .collect()
}

fn cloud(policy: &Policy, category: Category, index: usize) -> Vec<[f32; 3]> {
    let part = generate_part(category, index, &GenerateOptions::default());
    let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(category));
    normalised_cloud(&part.mesh, &normalization, policy.config.points, 0)
}

fn denoiser_call(policy: &Policy) -> Vec<f32> {
    let (h, rows) = (policy.config.chunk_tokens, 3);
    let flat: Vec<f32> = cloud(policy, Category::Shelves, 4).into_iter().flatten().collect();
    let geometry = policy.denoiser.encode_geometry(&flat, 1).repeat(rows);
    let local = inputs(rows * 3 * policy.denoiser.network().local_points(), 3);
    let (history, x) = (inputs(rows * TOKEN_DIM, 1), inputs(rows * TOKEN_DIM * h, 2));
    let surface = inputs(rows * policy.denoiser.network().surface_dim() * h, 4);
    policy.denoiser.forward(&x, &[99.0, 37.0, 0.0], &geometry, &history, &local, &surface)
}

fn short_path(policy: &Policy) -> Vec<f32> {
    let oracle = Oracle {
        first_token: policy.normalizer.denormalize(&[0.0; TOKEN_DIM]),
        tokens: 3 * policy.config.chunk_tokens,
    };
    let options = PlanOptions {
        ddim_steps: 10,
        ..Default::default()
    };
    // A model that reads surface features plans from the part's mesh too.
    let surfaces: Vec<PartSurface> = if policy.config.surface_features {
        let part = generate_part(Category::Cuboids, 0, &GenerateOptions::default());
        let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Cuboids));
        vec![PartSurface::new(&normalization.normalize_mesh(&part.mesh))]
    } else {
        Vec::new()
    };
    let tokens = plan_tokens(policy, &[cloud(policy, Category::Cuboids, 0)], &surfaces, Some(&[oracle]), &options).unwrap();
    tokens.into_iter().flatten().flatten().collect()
}

/// Where two outputs differ: how many values, and the largest difference in units of the
/// last place.
fn difference(got: &[f32], want: &[f32]) -> String {
    if got.len() != want.len() {
        return format!("{} values against {}", got.len(), want.len());
    }
    let differing = got.iter().zip(want).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    let ulps = got
        .iter()
        .zip(want)
        .map(|(a, b)| (i64::from(a.to_bits() as i32) - i64::from(b.to_bits() as i32)).unsigned_abs())
        .max()
        .unwrap_or(0);
    format!("{differing} of {} values differ, by up to {ulps} units in the last place", got.len())
}

fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

/// `covsim plan` on the shelves scene with `kernel`; the path file's bytes.
fn plan_cli(kernel: MatmulKernel, dir: &Path) -> Vec<u8> {
    let out = dir.join(format!("{}.csv", kernel.name()));
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["plan", "--scene", repo(PLAN_SCENE).to_str().unwrap()])
        .args(["--ddim-steps", &PLAN_DDIM_STEPS.to_string(), "--out", out.to_str().unwrap()])
        .env(KERNEL_ENV, kernel.name())
        .output()
        .expect("covsim runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read(&out).unwrap()
}

fn reproducible_kernels() -> Vec<MatmulKernel> {
    MatmulKernel::ALL.into_iter().filter(|k| k.is_supported() && k.is_reproducible()).collect()
}

fn read_golden() -> Golden {
    let text = std::fs::read_to_string(repo(FIXTURE)).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"))
}

fn model_sha256() -> String {
    sha256_hex(&std::fs::read(repo("models/covdiff/model.safetensors")).unwrap())
}

#[test]
fn the_denoiser_and_a_short_path_give_the_golden_bits_on_every_kernel_and_thread_count() {
    let policy = Policy::load(&repo("models/covdiff")).unwrap();
    let kernels = reproducible_kernels();
    eprintln!("kernels on this CPU: {:?}", kernels.iter().map(|k| k.name()).collect::<Vec<_>>());
    if blessing() {
        MatmulKernel::Portable.select();
        let (denoiser_output, short_path) = with_threads(1, || (denoiser_call(&policy), short_path(&policy)));
        let dir = tempfile::tempdir().unwrap();
        let plan = plan_cli(MatmulKernel::Portable, dir.path());
        let golden = Golden {
            model_sha256: model_sha256(),
            denoiser_sha256: sha256_f32(&denoiser_output),
            denoiser_output,
            short_path_sha256: sha256_f32(&short_path),
            short_path,
            plan_bytes: plan.len(),
            plan_sha256: sha256_hex(&plan),
        };
        std::fs::write(repo(FIXTURE), serde_json::to_string_pretty(&golden).unwrap() + "\n").unwrap();
        eprintln!("wrote {FIXTURE}");
    }
    let golden = read_golden();
    assert_eq!(
        golden.model_sha256,
        model_sha256(),
        "{FIXTURE} was written for other weights than models/covdiff's: after an intended change, \
         rewrite it with COVSIM_BLESS=1 cargo test --test reproducible_policy"
    );
    // The fixture's hashes are of its own values: a hand edit of either is caught.
    assert_eq!(sha256_f32(&golden.denoiser_output), golden.denoiser_sha256);
    assert_eq!(sha256_f32(&golden.short_path), golden.short_path_sha256);
    for &kernel in &kernels {
        kernel.select();
        for threads in [1, 2, 3] {
            let (call, path) = with_threads(threads, || (denoiser_call(&policy), short_path(&policy)));
            let what = format!("{} kernel, {threads} threads", kernel.name());
            assert!(sha256_f32(&call) == golden.denoiser_sha256, "denoiser call, {what}: {}", difference(&call, &golden.denoiser_output));
            assert!(sha256_f32(&path) == golden.short_path_sha256, "short path, {what}: {}", difference(&path, &golden.short_path));
        }
    }
}

#[test]
fn covsim_plan_writes_the_golden_bytes_with_every_kernel() {
    if blessing() {
        return; // the other test writes the fixture, this file's plan included
    }
    let golden = read_golden();
    let dir = tempfile::tempdir().unwrap();
    for kernel in reproducible_kernels() {
        let bytes = plan_cli(kernel, dir.path());
        assert!(
            bytes.len() == golden.plan_bytes && sha256_hex(&bytes) == golden.plan_sha256,
            "covsim plan --scene {PLAN_SCENE} --ddim-steps {PLAN_DDIM_STEPS} with {KERNEL_ENV}={}: {} bytes, sha256 {}, \
             the fixture's {} bytes, {}",
            kernel.name(),
            bytes.len(),
            sha256_hex(&bytes),
            golden.plan_bytes,
            golden.plan_sha256
        );
    }
}

#[test]
fn an_unknown_kernel_is_refused_before_any_work() {
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["plan", "--scene", repo(PLAN_SCENE).to_str().unwrap(), "--out", "/nonexistent/x.csv"])
        .env(KERNEL_ENV, "avx9")
        .output()
        .expect("covsim runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("COVSIM_MATMUL_KERNEL=avx9: not a kernel"), "{err}");
}
