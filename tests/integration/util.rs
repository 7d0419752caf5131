//! Helpers: run the binary, run the project's Python, temporary folders.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_usdstereo"))
}

pub fn python() -> PathBuf {
    root().join(".venv/bin/python")
}

pub fn sample(name: &str) -> PathBuf {
    root().join("sample_stages").join(name)
}

pub fn bad_stage(name: &str) -> PathBuf {
    root().join("tests/bad_stages").join(name)
}

/// The result of one run of the tool.
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    fn from(o: Output) -> Run {
        Run {
            code: o.status.code().unwrap_or(-1),
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        }
    }

    #[track_caller]
    pub fn ok(&self) -> &Run {
        assert_eq!(self.code, 0, "usdstereo failed:\nstdout: {}\nstderr: {}", self.stdout, self.stderr);
        self
    }
}

/// Runs the tool from a neutral folder with a minimal environment: no
/// activated virtualenv, a PATH with only the system folders.
pub fn usdstereo<I, S>(args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    usdstereo_env(args, &[])
}

/// [`usdstereo`] with `vars` set in its minimal environment.
pub fn usdstereo_env<I, S>(args: I, vars: &[(&str, &str)]) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut cmd = Command::new(bin());
    cmd.args(args).current_dir(std::env::temp_dir()).env_clear().env("PATH", "/usr/bin:/bin").env("HOME", std::env::temp_dir());
    cmd.envs(vars.iter().copied());
    Run::from(cmd.output().expect("run usdstereo"))
}

/// Runs a script of the project with its virtualenv's Python.
pub fn py<I, S>(script: &str, args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    py_env(script, args, &[])
}

/// [`py`] with `vars` added to its environment.
pub fn py_env<I, S>(script: &str, args: I, vars: &[(&str, &str)]) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut cmd = Command::new(python());
    cmd.arg(root().join(script)).args(args).current_dir(root()).envs(vars.iter().copied());
    Run::from(cmd.output().expect("run python"))
}

pub fn py_json<I, S>(script: &str, args: I) -> Value
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    py_json_env(script, args, &[])
}

/// [`py_json`] with `vars` added to the script's environment.
pub fn py_json_env<I, S>(script: &str, args: I, vars: &[(&str, &str)]) -> Value
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let r = py_env(script, args, vars);
    assert_eq!(r.code, 0, "{script} failed: {}", r.stderr);
    serde_json::from_str(&r.stdout).unwrap_or_else(|e| panic!("{script} printed no JSON ({e}): {}", r.stdout))
}

pub fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

pub fn tempdir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("usdstereo-test-").tempdir().unwrap()
}

/// The exact reference's answer for a shot (run fresh, never cached).
pub fn reference(stage: &Path, extra: &[&str]) -> Value {
    let dir = tempdir();
    let out = dir.path().join("ref.json");
    let mut args: Vec<String> = vec![stage.to_string_lossy().into(), "--json".into(), out.to_string_lossy().into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    let r = py("tests/support/reference.py", &args);
    assert_eq!(r.code, 0, "reference failed: {}", r.stderr);
    read_json(&out)
}

pub fn opt_f64(v: &Value) -> Option<f64> {
    v.as_f64()
}
