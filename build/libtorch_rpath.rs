// Included by crates/experiment/build.rs too, hence plain comments.
// Embed rpaths to LibTorch (and the CUDA runtime stub it needs) and MuJoCo so binaries
// and tests run without LD_LIBRARY_PATH. `LIBTORCH` comes from .cargo/config.toml.
//
// With a CUDA LibTorch (`make cuda`), also link `libtorch_cuda` explicitly:
// nothing in tch references its symbols, so the linker's default
// `--as-needed` would drop it and LibTorch would report no GPU.
pub fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(mujoco) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        let dir = std::fs::canonicalize(&mujoco).unwrap_or_else(|_| mujoco.into());
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
    }
    if let Ok(libtorch) = std::env::var("LIBTORCH") {
        let root = std::fs::canonicalize(&libtorch).unwrap_or_else(|_| libtorch.into());
        let lib = root.join("lib");
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
        if let Some(site) = root.parent() {
            println!(
                "cargo:rustc-link-arg=-Wl,-rpath,{}",
                site.join("nvidia/cu13/lib").display()
            );
        }
        // Link libtorch_cuda only with the whole CUDA stack present (the full
        // wheel's nvidia-* packages, `make cuda`); the lean CPU install ships
        // libtorch_cuda.so without its dependencies.
        let site = root.parent().map(|s| s.join("nvidia"));
        let cuda = lib.join("libtorch_cuda.so");
        let stack = site
            .as_ref()
            .map(|n| n.join("cu13/lib/libcublas.so.13"))
            .filter(|p| p.exists());
        println!("cargo:rerun-if-changed={}", cuda.display());
        if let (true, Some(_), Some(nvidia)) = (cuda.exists(), stack, site) {
            // The wheel's CUDA libraries carry no RUNPATH (Python preloads
            // them), so every nvidia/*/lib goes into ours.
            if let Ok(dirs) = std::fs::read_dir(&nvidia) {
                for d in dirs.flatten() {
                    let l = d.path().join("lib");
                    if l.is_dir() {
                        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", l.display());
                    }
                }
            }
            println!("cargo:rustc-link-search=native={}", lib.display());
            println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
            println!("cargo:rustc-link-arg=-ltorch_cuda");
            println!("cargo:rustc-link-arg=-Wl,--as-needed");
        }
    }
}
