//! Puts the MuJoCo library folder on the rpath of every binary covsim builds (the CLI, tests,
//! benches), so they run without LD_LIBRARY_PATH. The folder comes from `MUJOCO_DYNAMIC_LINK_DIR`,
//! which `.cargo/config.toml` points at the library that `make setup` fetches.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") else {
        println!(
            "cargo::error=MUJOCO_DYNAMIC_LINK_DIR is not set; run `make setup` from the repository root \
             (see README.md)"
        );
        return;
    };
    if !std::path::Path::new(&dir).join("libmujoco.so").exists() {
        println!("cargo::error=MuJoCo is missing from {dir}; run `make setup` (see README.md)");
        return;
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
}
