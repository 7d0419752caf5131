//! The fuzz binaries link the usdstereo library, which links libpython
//! through pyo3 without an rpath (the top-level build.rs adds one for the
//! tool's own binaries only): add the same rpath here.
fn main() {
    if let Ok(py) = std::env::var("PYO3_PYTHON") {
        if let Ok(out) = std::process::Command::new(&py)
            .args(["-c", "import sysconfig; print(sysconfig.get_config_var('LIBDIR') or '')"])
            .output()
        {
            let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if !dir.is_empty() {
                println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
            }
        }
    }
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
}
