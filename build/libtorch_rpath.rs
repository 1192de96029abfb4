//! Embed an rpath to LibTorch (and the CUDA runtime stub it needs) so binaries
//! and tests run without LD_LIBRARY_PATH. `LIBTORCH` comes from .cargo/config.toml.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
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
    }
}
