//! Build script: make the binary load the libpython of the project's
//! virtualenv interpreter (PYO3_PYTHON, set in .cargo/config.toml) at run
//! time. pyo3 links against it but adds no rpath, and without one the
//! loader silently picks the system's libpython (docs/PLATFORM.md §pyo3, trap 2).

fn main() {
    let config = pyo3_build_config::get();
    if let Some(dir) = config.lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
}
