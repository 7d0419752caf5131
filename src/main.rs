//! The `usdstereo` command. Everything happens in [`usdstereo::cli::run`]; this
//! file only turns its answer into the process exit code.

fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(usdstereo::cli::run())
}
