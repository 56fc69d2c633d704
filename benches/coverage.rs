//! `cargo bench --bench coverage`: the coverage benchmark of `covsim bench coverage` (point grid
//! against brute force, same run). Under `cargo test --all-targets` it runs at a small size as a
//! smoke test of the benchmark itself.

use covsim::bench::coverage::{CoverageBenchOptions, run};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let options = if full {
        CoverageBenchOptions::default()
    } else {
        CoverageBenchOptions {
            faces: 20_000,
            poses: 500,
            repeats: 1,
            ..Default::default()
        }
    };
    let r = run(&options);
    println!(
        "coverage {} faces x {} poses: grid {:.1} ms, brute force {:.1} ms, speed-up {:.0}x, agree {}",
        r.faces,
        r.poses,
        r.grid_total_s * 1e3,
        r.brute_force_s.unwrap_or(f64::NAN) * 1e3,
        r.speedup.unwrap_or(f64::NAN),
        r.agree.unwrap_or(false)
    );
    assert_eq!(
        r.agree,
        Some(true),
        "grid and brute force must mark the same faces"
    );
}
