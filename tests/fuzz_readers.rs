//! Mutation fuzzing of every reader on stable Rust: valid seed files are mutated (bytes flipped,
//! cut, repeated, numbers replaced by hostile tokens such as `nan`, `1e308`, `-1`) and fed to the
//! reader; any panic, or a case that runs longer than [`CASE_LIMIT`], fails the test and leaves
//! the case in `target/fuzz-failures/` to reproduce. Errors are the expected outcome.
//!
//! Cases per reader: `COVSIM_FUZZ_CASES` (default 300); the seed of the mutations:
//! `COVSIM_FUZZ_SEED` (default 0). Each reader prints its case count and time (`--nocapture`).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use covsim::geometry::{MeshReadOptions, TriMesh, read_mesh};
use covsim::policy::Policy;
use covsim::robot::RobotModel;
use covsim::scene::Scene;
use covsim::suite::SuiteConfig;
use covsim::trajectory::{PathWriteOptions, read_path, write_path};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The longest one case may take: every reader answers small files in milliseconds.
const CASE_LIMIT: Duration = Duration::from_secs(20);

/// Tokens that have broken readers: non-finite and extreme numbers, signs, separators.
const TOKENS: &[&str] = &[
    "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-320", "-1", "0", "-0", "1e15",
    "99999999999999999999999", "18446744073709551616", "4294967296", "\"", "[", "]", "{", "}",
    "=", ",", "\n", "\0", " ", "<", ">", "/", "e", ".", "\u{feff}",
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cases() -> usize {
    std::env::var("COVSIM_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300)
}

/// One mutation of `seed`: one to three edits.
fn mutate(rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=3) {
        let n = b.len();
        let at = if n == 0 { 0 } else { rng.random_range(0..n) };
        match rng.random_range(0..7) {
            0 if n > 0 => b[at] ^= 1 << rng.random_range(0..8),
            1 if n > 0 => b[at] = *[0u8, 0xff, b'-', b'9', b'e', b'\n', b' ', b'.'].get(rng.random_range(0..8)).unwrap(),
            2 => b.truncate(at),
            3 if n > 0 => {
                let end = (at + rng.random_range(1..64)).min(n);
                b.drain(at..end);
            }
            4 if n > 0 => {
                let end = (at + rng.random_range(1..256)).min(n);
                let piece = b[at..end].to_vec();
                b.splice(at..at, piece);
            }
            5 => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())].as_bytes();
                b.splice(at..at, t.iter().copied());
            }
            _ => {
                // Replace the number (digits, sign, point, exponent) at or after `at` by a token.
                let Some(start) = (at..n).find(|&i| b[i].is_ascii_digit()) else { continue };
                let end = (start..n).find(|&i| !(b[i].is_ascii_digit() || b"+-.eE".contains(&b[i]))).unwrap_or(n);
                let t = TOKENS[rng.random_range(0..15)].as_bytes();
                b.splice(start..end, t.iter().copied());
            }
        }
    }
    b
}

/// Runs `read` on `cases()` mutations of the seeds (files named `name.ext` in a fresh folder that
/// `prepare` may fill with companions), each in a thread with a time limit.
/// `read` says whether the reader accepted the case; the share accepted is printed, to show
/// that the mutations reach past the first check.
fn fuzz(reader: &str, ext: &str, seeds: &[Vec<u8>], prepare: impl Fn(&Path), read: impl Fn(&Path) -> bool + Send + Sync + Clone + 'static) {
    let seed: u64 = std::env::var("COVSIM_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ reader.bytes().fold(0u64, |h, c| h.wrapping_mul(31).wrapping_add(u64::from(c))));
    let started = Instant::now();
    let mut failures = Vec::new();
    let mut accepted = 0;
    let n = cases();
    for case in 0..n {
        let dir = tempfile::tempdir().unwrap();
        prepare(dir.path());
        let bytes = mutate(&mut rng, &seeds[case % seeds.len()]);
        let file = dir.path().join(format!("case.{ext}"));
        std::fs::write(&file, &bytes).unwrap();
        let (tx, rx) = mpsc::channel();
        let (read, path) = (read.clone(), file.clone());
        std::thread::spawn(move || {
            let outcome = catch_unwind(AssertUnwindSafe(|| read(&path)));
            let _ = tx.send(outcome);
        });
        let failure = match rx.recv_timeout(CASE_LIMIT) {
            Ok(Ok(ok)) => {
                accepted += usize::from(ok);
                None
            }
            Ok(Err(_)) => Some("panicked"),
            Err(_) => Some("ran past the time limit"),
        };
        if let Some(what) = failure {
            let keep = root().join("target/fuzz-failures");
            std::fs::create_dir_all(&keep).unwrap();
            let kept = keep.join(format!("{reader}-{seed}-{case}.{ext}"));
            std::fs::write(&kept, &bytes).unwrap();
            failures.push(format!("case {case} {what}: {}", kept.display()));
        }
    }
    eprintln!("fuzz {reader}: {n} cases in {:.2} s, {accepted} accepted", started.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "{reader}:\n{}", failures.join("\n"));
}

/// A small closed mesh (tetrahedron, metres).
fn tetrahedron() -> TriMesh {
    TriMesh::new(
        vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.5, 0.0, 0.0), Point3::new(0.0, 0.5, 0.0), Point3::new(0.0, 0.0, 0.5)],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
    .unwrap()
}

fn read_any_mesh(path: &Path) -> bool {
    let Ok(mesh) = read_mesh(path, &MeshReadOptions::default()) else { return false };
    // A mesh that reads must give finite sums.
    assert!(mesh.total_area().is_finite() && mesh.vertex_mean().coords.iter().all(|c| c.is_finite()));
    true
}

#[test]
fn obj() {
    let t = tetrahedron();
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("t.obj");
    covsim::geometry::save_obj(&t, &small, covsim::units::LengthUnit::Millimetre).unwrap();
    let panel = std::fs::read(root().join("scenes/demo/panel.obj")).unwrap();
    // The first 20 kB of the panel (its vertices, then a few faces) keeps cases small.
    let seeds = vec![std::fs::read(&small).unwrap(), panel[..20_000.min(panel.len())].to_vec()];
    fuzz("obj", "obj", &seeds, |_| {}, read_any_mesh);
}

#[test]
fn stl() {
    let t = tetrahedron();
    let triangles: Vec<stl_io::Triangle> = t
        .faces()
        .iter()
        .map(|f| stl_io::Triangle {
            normal: stl_io::Normal::new([0.0, 0.0, 1.0]),
            vertices: f.map(|v| {
                let p = t.vertices()[v as usize];
                stl_io::Vertex::new([p.x as f32 * 1000.0, p.y as f32 * 1000.0, p.z as f32 * 1000.0])
            }),
        })
        .collect();
    let mut binary = Vec::new();
    stl_io::write_stl(&mut binary, triangles.iter()).unwrap();
    let mut ascii = String::from("solid t\n");
    for tri in &triangles {
        ascii.push_str("facet normal 0 0 1\nouter loop\n");
        for v in &tri.vertices {
            ascii.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        ascii.push_str("endloop\nendfacet\n");
    }
    ascii.push_str("endsolid t\n");
    fuzz("stl", "stl", &[binary, ascii.into_bytes()], |_| {}, read_any_mesh);
}

#[test]
fn ply() {
    let t = tetrahedron();
    let header = |format: &str| {
        format!(
            "ply\nformat {format} 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n"
        )
    };
    let mut ascii = header("ascii");
    for p in t.vertices() {
        ascii.push_str(&format!("{} {} {}\n", p.x * 1000.0, p.y * 1000.0, p.z * 1000.0));
    }
    for f in t.faces() {
        ascii.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    let mut binary = header("binary_little_endian").into_bytes();
    for p in t.vertices() {
        for c in [p.x, p.y, p.z] {
            binary.extend_from_slice(&((c * 1000.0) as f32).to_le_bytes());
        }
    }
    for f in t.faces() {
        binary.push(3);
        for v in f {
            binary.extend_from_slice(&(*v as i32).to_le_bytes());
        }
    }
    fuzz("ply", "ply", &[ascii.into_bytes(), binary], |_| {}, read_any_mesh);
}

/// An NPY file (version 1.0) of `shape` holding `data`.
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({},), }}", dims.join(", "));
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn npz(arrays: &[(&str, Vec<u8>)]) -> Vec<u8> {
    use std::io::Write;
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (name, bytes) in arrays {
        zip.start_file(*name, options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

#[test]
fn npz_meshes() {
    let t = tetrahedron();
    let vertices: Vec<u8> = t.vertices().iter().flat_map(|p| [p.x, p.y, p.z]).flat_map(|c| ((c * 1000.0) as f32).to_le_bytes()).collect();
    let faces: Vec<u8> = t.faces().iter().flatten().flat_map(|&v| i64::from(v).to_le_bytes()).collect();
    let v = npy("<f4", &[4, 3], &vertices);
    let f = npy("<i8", &[4, 3], &faces);
    // Stored (uncompressed) entries, so that mutations reach the arrays inside, not only the zip.
    let seed = npz(&[("mesh_vertices.npy", v.clone()), ("mesh_faces.npy", f.clone())]);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Also seeds whose arrays are mutated and then zipped properly.
    let mut seeds = vec![seed];
    for _ in 0..8 {
        seeds.push(npz(&[("mesh_vertices.npy", mutate(&mut rng, &v)), ("mesh_faces.npy", mutate(&mut rng, &f))]));
    }
    fuzz("npz", "npz", &seeds, |_| {}, read_any_mesh);
}

/// The demo raster in every path format, as seeds of that format's reader.
fn path_seed(ext: &str) -> Vec<u8> {
    let raster = read_path(&root().join("scenes/demo/panel_raster.txt"), None).unwrap();
    // The first 60 poses keep cases small.
    let short = raster.keeping(|i| i < 60).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join(format!("p.{ext}"));
    write_path(&short, &file, &PathWriteOptions::default()).unwrap();
    std::fs::read(file).unwrap()
}

fn read_any_path(path: &Path) -> bool {
    let Ok(p) = read_path(path, None) else { return false };
    assert!(p.points().iter().all(|q| q.coords.iter().all(|c| c.is_finite())));
    !p.strokes().is_empty()
}

#[test]
fn paintnet_txt() {
    fuzz("paintnet", "txt", &[path_seed("txt")], |_| {}, read_any_path);
}

#[test]
fn csv() {
    fuzz("csv", "csv", &[path_seed("csv")], |_| {}, read_any_path);
}

#[test]
fn npy_paths() {
    fuzz("npy", "npy", &[path_seed("npy")], |_| {}, read_any_path);
}

/// A text seed with the repository's relative paths made absolute, so that mutations, not the
/// temp folder, decide what the reader sees.
fn absolute(file: &str, prefixes: &[&str]) -> Vec<u8> {
    let mut text = std::fs::read_to_string(root().join(file)).unwrap();
    for p in prefixes {
        text = text.replace(&format!("\"{p}"), &format!("\"{}/", root().join(p.trim_start_matches("../").trim_end_matches('/')).display()));
    }
    text.into_bytes()
}

#[test]
fn scene_toml() {
    let seeds = vec![
        absolute("scenes/cuboids.toml", &["../robots/"]),
        absolute("scenes/containers.toml", &["../robots/"]),
        std::fs::read(root().join("scenes/demo/panel.toml")).unwrap(),
    ];
    fuzz("scene", "toml", &seeds, |_| {}, |path| Scene::load(path).is_ok());
}

#[test]
fn suite_toml() {
    let seeds = vec![
        std::fs::read(root().join("suites/ci.toml")).unwrap(),
        std::fs::read(root().join("suites/paper.toml")).unwrap(),
    ];
    fuzz("suite", "toml", &seeds, |_| {}, |path| {
        SuiteConfig::load(path).is_ok_and(|config| config.cases(path.parent().unwrap()).is_ok())
    });
}

#[test]
fn urdf() {
    let seeds = vec![
        std::fs::read(root().join("robots/irb6700_205_280.urdf")).unwrap(),
        std::fs::read(root().join("robots/irb6700_205_280_rail.urdf")).unwrap(),
    ];
    fuzz("urdf", "urdf", &seeds, |_| {}, |path| {
        let Ok(robot) = RobotModel::from_urdf(path, "nozzle") else { return false };
        // Forward kinematics of the mid-range configuration: a robot that loads can be posed.
        let q: Vec<f64> = robot.joints.iter().map(|j| 0.5 * (j.lower + j.upper)).collect();
        let pose = robot.tool_pose(&q);
        let _ = robot.shape_poses(&q);
        assert!(pose.translation.vector.iter().all(|c| c.is_finite()), "a loaded robot poses finitely");
        true
    });
}

/// Model folders with one of their files mutated: the case file is copied over it.
fn fuzz_model_file(reader: &str, name: &str, ext: &str) {
    let model = root().join("models/covdiff");
    let seed = std::fs::read(model.join(name)).unwrap();
    // The weights are large: mutate their header (8-byte length and JSON) and the first kB.
    let seed = if name.ends_with(".safetensors") { seed[..16_384].to_vec() } else { seed };
    let original = model.clone();
    let file = name.to_string();
    fuzz(
        reader,
        ext,
        &[seed],
        move |dir| {
            for f in ["config.json", "normalizer.json", "meta.json", "model.safetensors"] {
                if f != name {
                    std::fs::copy(original.join(f), dir.join(f)).unwrap();
                }
            }
        },
        move |path: &Path| {
            let dir: PathBuf = path.parent().unwrap().to_path_buf();
            let mut bytes = std::fs::read(path).unwrap();
            if file.ends_with(".safetensors") {
                // The mutated head, then the rest of the real weights.
                let real = std::fs::read(root().join("models/covdiff").join(&file)).unwrap();
                bytes.extend_from_slice(&real[16_384.min(real.len())..]);
            }
            std::fs::write(dir.join(&file), bytes).unwrap();
            Policy::load(&dir).is_ok()
        },
    );
}

#[test]
fn model_config() {
    fuzz_model_file("model-config", "config.json", "json");
}

#[test]
fn model_normalizer() {
    fuzz_model_file("model-normalizer", "normalizer.json", "json");
}

#[test]
fn model_meta() {
    fuzz_model_file("model-meta", "meta.json", "json");
}

#[test]
fn model_weights() {
    fuzz_model_file("model-weights", "model.safetensors", "bin");
}

/// The harness itself: a reader that panics on some inputs is caught and reported.
#[test]
fn the_harness_reports_a_panicking_reader() {
    let outcome = catch_unwind(|| {
        fuzz("self-test", "txt", &[b"0123456789".to_vec()], |_| {}, |path| {
            assert!(std::fs::read(path).unwrap().len() >= 10, "a shortened case");
            true
        })
    });
    let message = outcome.expect_err("a reader that panics fails the fuzz test");
    let text = message.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(text.contains("panicked") && text.contains("fuzz-failures"), "{text}");
    let _ = std::fs::remove_dir_all(root().join("target/fuzz-failures"));
}
