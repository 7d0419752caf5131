//! The farm's passes on real files and processes: pass 1 (a partial from a
//! loaded shot), pass 2 (partials merged into the annotation a single run
//! makes), the chunk plan of `usdstereo farm`, and the Dask driver
//! (`python_bridge/farm.py`, spoken to in JSON on its stdin and stdout).
//!
//! The partial format and the merge rules are in the parent module, which
//! touches neither files nor processes.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{chunk_file_name, merge, Expected, FarmError, Fingerprint, Parameters, Partial, RigValues, EXTENSION};
use crate::annotate::{AnnotateOptions, Annotation};
use crate::bridge::Environment;
use crate::detect::FrameResult;
use crate::scene::fmt_frame;
use crate::shot::{Shot, ShotOptions};

/// What can go wrong around the partials: files, the driver.
#[derive(Debug, thiserror::Error)]
pub enum FarmRunError {
    #[error(transparent)]
    Farm(#[from] FarmError),
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{0}")]
    Driver(String),
}

fn file_error(path: &Path, message: impl std::fmt::Display) -> FarmRunError {
    FarmRunError::File { path: path.display().to_string(), message: message.to_string() }
}

/// The options of a shot that change detection, as a partial records them.
pub fn parameters(options: &ShotOptions) -> Parameters {
    Parameters {
        screen_width: options.screen.screen_width,
        max_parallax: options.screen.max_positive_parallax,
        variants: options.resolve.variants.iter().map(ToString::to_string).collect(),
        asset_paths: options.resolve.asset_paths.iter().map(|p| absolute(p).to_string_lossy().into_owned()).collect(),
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// The shot's fingerprint: every layer the composed stage uses, hashed
/// ([`Fingerprint::of`]), the rig anchor and every asset that did not
/// compose.
pub fn shot_fingerprint(shot: &Shot) -> Result<Fingerprint, FarmRunError> {
    let fingerprint = Fingerprint::of(shot.stage(), shot.camera(), &shot.bridge.used_layers)?;
    Ok(Fingerprint { unresolved_assets: shot.scene.stage.composition.unresolved_assets(), ..fingerprint })
}

/// Pass 1: the partial result of `shot`'s detection.
pub fn partial(shot: &Shot, results: &[FrameResult]) -> Result<Partial, FarmRunError> {
    let fingerprint = shot_fingerprint(shot)?;
    Ok(Partial::new(fingerprint, parameters(&shot.options), results, &shot.rigs, |i| shot.scene.placements[i as usize].label.clone()))
}

/// Pass 2: the partials checked against `shot` (read rig-only) and merged
/// into the annotation a single run over the whole range makes.
pub fn finalize(shot: &Shot, partials: &[(String, Partial)], options: &AnnotateOptions) -> Result<Annotation, FarmRunError> {
    let expected = Expected {
        shot: shot_fingerprint(shot)?,
        parameters: parameters(&shot.options),
        frames: &shot.scene.frames,
        rigs: shot.rigs.iter().map(RigValues::of).collect(),
    };
    let results = merge(partials, &expected)?;
    Ok(Annotation::from_results(results, &shot.rigs, options))
}

/// The files named, and the `*.usdstereo` files of the folders named.
pub fn partial_files(parts: &[PathBuf]) -> Result<Vec<PathBuf>, FarmRunError> {
    let mut files = Vec::new();
    for p in parts {
        if p.is_dir() {
            let entries = std::fs::read_dir(p).map_err(|e| file_error(p, format!("cannot be read: {e}")))?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && f.extension().and_then(|e| e.to_str()) == Some(EXTENSION))
                .collect();
            found.sort();
            files.extend(found);
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            return Err(file_error(p, "no such partial result or folder"));
        }
    }
    if files.is_empty() {
        let names: Vec<String> = parts.iter().map(|p| p.display().to_string()).collect();
        return Err(FarmError::Empty(names.join(", ")).into());
    }
    Ok(files)
}

/// Reads and parses partials, each named by its path.
pub fn read_partials(files: &[PathBuf]) -> Result<Vec<(String, Partial)>, FarmRunError> {
    files
        .iter()
        .map(|f| {
            let name = f.display().to_string();
            let text = std::fs::read_to_string(f).map_err(|e| file_error(f, format!("cannot be read: {e}")))?;
            Ok((name.clone(), Partial::parse(&name, &text)?))
        })
        .collect()
}

/// One chunk of a farm run: its frames, its partial and the command that
/// makes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    pub first: f64,
    pub last: f64,
    pub partial: PathBuf,
    pub argv: Vec<String>,
}

/// A number as text that parses back to the same `f64`.
pub fn exact(v: f64) -> String {
    format!("{v}")
}

/// The shot options a chunk needs to reproduce this run's detection, as
/// `usdstereo` arguments.
pub fn shot_argv(options: &ShotOptions) -> Vec<String> {
    let mut v = Vec::new();
    if let Some(c) = &options.camera {
        v.extend(["--camera".into(), c.clone()]);
    }
    if let Some(w) = options.screen.screen_width {
        v.push(format!("--screen-width={}", exact(w)));
    }
    if let Some(m) = options.screen.max_positive_parallax {
        v.push(format!("--max-parallax={}", exact(m)));
    }
    // Workers run elsewhere: search paths are made absolute.
    for d in &options.resolve.asset_paths {
        v.push(format!("--asset-path={}", absolute(d).display()));
    }
    for s in &options.resolve.variants {
        v.push(format!("--variant={s}"));
    }
    if options.resolve.strict {
        v.push("--strict".into());
    }
    if options.bridge_timeout != crate::bridge::process::DEFAULT_REPLY_TIMEOUT {
        v.push(format!("--bridge-timeout={}", exact(options.bridge_timeout.as_secs_f64())));
    }
    v
}

/// Splits `frames` into chunks of at most `size` frames, each run as
/// `tool annotate STAGE --frames A:B --partial PARTS/A_B.usdstereo ... --quiet`.
pub fn plan_chunks(frames: &[f64], size: usize, parts: &Path, tool: &Path, options: &ShotOptions) -> Vec<Chunk> {
    let stage = std::path::absolute(&options.stage).unwrap_or_else(|_| options.stage.clone());
    frames
        .chunks(size.max(1))
        .map(|c| {
            let (first, last) = (c[0], c[c.len() - 1]);
            let partial = parts.join(chunk_file_name(first, last));
            let mut argv = vec![
                tool.to_string_lossy().into_owned(),
                "annotate".into(),
                stage.to_string_lossy().into_owned(),
                format!("--frames={}:{}", exact(first), exact(last)),
                "--partial".into(),
                partial.to_string_lossy().into_owned(),
            ];
            argv.extend(shot_argv(options));
            argv.push("--quiet".into());
            Chunk { first, last, partial, argv }
        })
        .collect()
}

/// `s` quoted for a POSIX shell (for `farm --print-tasks`).
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:=@%+,".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// One task of the driver request.
#[derive(Clone, Debug, Serialize)]
pub struct DriverTask {
    pub name: String,
    pub argv: Vec<String>,
    pub partial: String,
}

/// What `python_bridge/farm.py` reads on its stdin (one JSON object).
#[derive(Clone, Debug, Serialize)]
pub struct DriverRequest {
    pub tasks: Vec<DriverTask>,
    /// `None`: a local cluster.
    pub scheduler: Option<String>,
    pub workers: usize,
    pub retries: u32,
    pub timeout: Option<f64>,
    pub wait_workers: usize,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

impl DriverRequest {
    pub fn tasks_of(chunks: &[Chunk]) -> Vec<DriverTask> {
        chunks
            .iter()
            .map(|c| DriverTask {
                name: format!("{}:{}", fmt_frame(c.first), fmt_frame(c.last)),
                argv: c.argv.clone(),
                partial: c.partial.to_string_lossy().into_owned(),
            })
            .collect()
    }
}

/// The driver's answer: the last JSON object line on its stdout.
#[derive(Clone, Debug, Default, Deserialize)]
pub struct DriverReply {
    pub ok: bool,
    #[serde(default)]
    pub error: Option<String>,
    /// Wall time of the chunks.
    #[serde(default)]
    pub seconds: f64,
    /// Workers that ran them.
    #[serde(default)]
    pub workers: u64,
}

/// Runs the Dask driver on `request`; its stderr (progress, messages) goes
/// to ours.
pub fn run_driver(env: &Environment, request: &DriverRequest) -> Result<DriverReply, FarmRunError> {
    let script = env.home.join("python_bridge/farm.py");
    let mut child = env
        .python_command(&script)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .map_err(|e| FarmRunError::Driver(format!("cannot start the farm driver ({} {}): {e}", env.python.display(), script.display())))?;
    {
        let mut stdin = child.stdin.take().expect("piped stdin");
        let body = serde_json::to_vec(request).expect("the driver request serialises");
        stdin.write_all(&body).map_err(|e| FarmRunError::Driver(format!("the farm driver stopped before it got its tasks: {e}")))?;
    }
    let out = child.wait_with_output().map_err(|e| FarmRunError::Driver(format!("the farm driver failed: {e}")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let answer = text.lines().rev().find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok().filter(|v| v.is_object()));
    match answer.map(serde_json::from_value::<DriverReply>) {
        Some(Ok(r)) if r.ok => Ok(r),
        Some(Ok(r)) => Err(FarmRunError::Driver(r.error.unwrap_or_else(|| "the farm run failed".into()))),
        Some(Err(e)) => Err(FarmRunError::Driver(format!("the farm driver answered something unexpected: {e}"))),
        None => Err(FarmRunError::Driver(format!(
            "the farm driver stopped unexpectedly ({}); see its messages above",
            out.status.code().map(|c| format!("exit code {c}")).unwrap_or_else(|| "killed by a signal".into())
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("/a/b.usda"), "/a/b.usda");
        assert_eq!(shell_quote("--frames=1001:1024"), "--frames=1001:1024");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn numbers_round_trip_on_the_command_line() {
        for v in [0.1 + 0.2, 1.0 / 3.0, 1001.0, -5.5, 1e-12] {
            assert_eq!(exact(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
    }

    #[test]
    fn chunks_cover_the_frames_in_order() {
        let frames: Vec<f64> = (1001..=1010).map(f64::from).collect();
        let opts = ShotOptions { stage: "/s/shot.usda".into(), camera: Some("/World/Cam".into()), ..Default::default() };
        let chunks = plan_chunks(&frames, 4, Path::new("/p"), Path::new("/bin/usdstereo"), &opts);
        let spans: Vec<(f64, f64)> = chunks.iter().map(|c| (c.first, c.last)).collect();
        assert_eq!(spans, vec![(1001.0, 1004.0), (1005.0, 1008.0), (1009.0, 1010.0)]);
        assert_eq!(chunks[0].partial, PathBuf::from("/p/1001_1004.usdstereo"));
        assert_eq!(
            chunks[2].argv,
            ["/bin/usdstereo", "annotate", "/s/shot.usda", "--frames=1009:1010", "--partial", "/p/1009_1010.usdstereo", "--camera", "/World/Cam", "--quiet"]
        );
    }
}
