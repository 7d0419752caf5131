//! Beyond one machine: `annotate --partial` (pass 1, per frame range, on any
//! node), `usdstereo finalize` (pass 2, once, cheap) and `usdstereo farm`
//! (both, with the chunks run on a Dask cluster by `python_bridge/farm.py`).
//!
//! The partial format and the merge rules are in [`crate::farm`]; this file
//! is the glue: files, the bridge, the Python driver.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use clap::Args;
use serde_json::{json, Value as Json};

use super::progress::{self, Timings};
use super::{annotate, load_rig, load_shot, mask_series, write_json, CliError, LoadedShot, ShotArgs, EXIT_OK, LayerArgs};
use crate::bridge::Environment;
use crate::clip::Tolerances;
use crate::detect::{self, Culling, FrameResult};
use crate::farm::{self, Expected, Fingerprint, Parameters, Partial, RigValues};
use crate::layer::annotate as annotate_layer;

#[derive(Args, Debug)]
pub struct FinalizeArgs {
    #[command(flatten)]
    shot: ShotArgs,
    /// The partial results: files, or folders whose *.usdstereo files are all
    /// read. Together they must cover every frame exactly once.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    #[command(flatten)]
    layer: LayerArgs,
}

#[derive(Args, Debug)]
pub struct FarmArgs {
    #[command(flatten)]
    shot: ShotArgs,
    #[command(flatten)]
    layer: LayerArgs,
    /// The Dask scheduler, e.g. tcp://farm-head:8786 (default: start a local
    /// cluster on this machine).
    #[arg(long)]
    scheduler: Option<String>,
    /// Local cluster only: how many workers it runs (each chunk uses all the
    /// cores its worker has; the local cluster shares them out).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Frames per chunk (one task each).
    #[arg(long, default_value_t = 24)]
    chunk: usize,
    /// How many times a chunk that fails is tried again (a chunk whose worker
    /// dies is rescheduled by Dask on another worker besides).
    #[arg(long, default_value_t = 2)]
    retries: u32,
    /// The folder for the partial results, one every worker can reach
    /// (default: <output stem>.parts next to the output).
    #[arg(long)]
    parts: Option<PathBuf>,
    /// The usdstereo executable as the workers see it (default: this one).
    #[arg(long)]
    tool: Option<PathBuf>,
    /// Wait until this many workers have joined before submitting.
    #[arg(long, default_value_t = 0)]
    wait_workers: usize,
    /// Give up (exit 2) if the chunks have not all run after this many seconds.
    #[arg(long)]
    timeout: Option<f64>,
    /// Print the chunks' command lines, one per line, for farms that are not
    /// Dask (OpenCue, Deadline, Tractor), and the finalize command on stderr;
    /// run nothing.
    #[arg(long)]
    print_tasks: bool,
}

// ------------------------------------------------------------------ pass 1

/// `annotate --partial FILE`: detection on the shot's `--frames`, written
/// as a partial result (atomically) instead of a layer.
pub fn annotate_partial(shot: &ShotArgs, partial: &Path) -> Result<u8, CliError> {
    if partial.is_dir() {
        return Err(CliError::Usage(format!("{}: --partial names a folder; give a file such as {}", partial.display(), farm::chunk_file_name(1001.0, 1024.0))));
    }
    if same_file(&shot.stage, partial) {
        return Err(CliError::Usage(format!("{}: the partial would overwrite the input stage", partial.display())));
    }
    if let Some(dir) = partial.parent().filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
        std::fs::create_dir_all(dir).map_err(|e| CliError::Usage(format!("{}: cannot create the folder: {e}", dir.display())))?;
    }
    super::check_writable(partial, "--partial")?;
    let t0 = Instant::now();
    let LoadedShot { bridge, scene, rigs, read_seconds } = load_shot(shot)?;
    let t_detect = Instant::now();
    let results = detect::detect(&scene, &rigs, Culling::On, &Tolerances::default());
    let detect_s = t_detect.elapsed().as_secs_f64();
    let fingerprint = fingerprint(&shot.stage, scene.rig.anchor_path(), &bridge)?;
    let p = Partial::new(fingerprint, parameters(shot), &results, &rigs, |i| scene.placements[i as usize].label.clone());
    write_json(partial, &p.to_json())?;
    if !shot.quiet {
        let violating = results.iter().filter(|r| r.left.d_min.is_some() || r.right.d_min.is_some()).count();
        println!(
            "usdstereo: wrote partial {} ({} frames {}..{}, {violating} violating, {:.2} s)",
            partial.display(),
            results.len(),
            super::fmt_frame(scene.frames.first().copied().unwrap_or(0.0)),
            super::fmt_frame(scene.frames.last().copied().unwrap_or(0.0)),
            t0.elapsed().as_secs_f64()
        );
    }
    progress::report(shot, Some(&bridge), t0, &Timings { read_s: read_seconds, detect_s, write_s: 0.0, extra: vec![] })?;
    Ok(EXIT_OK)
}

fn parameters(shot: &ShotArgs) -> Parameters {
    Parameters { screen_width: shot.screen_width, max_parallax: shot.max_parallax }
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

/// The shot's fingerprint: every layer the stage just read uses ([`Fingerprint::of`]).
fn fingerprint(stage: &Path, anchor: &str, bridge: &crate::bridge::Bridge) -> Result<Fingerprint, CliError> {
    Fingerprint::of(stage, anchor, &bridge.used_layers).map_err(|e| CliError::Usage(e.to_string()))
}

// ------------------------------------------------------------------ pass 2

pub fn run_finalize(a: FinalizeArgs) -> Result<u8, CliError> {
    let output = a.layer.output(&a.shot.stage)?;
    let files = partial_files(&a.parts)?;
    let partials = read_partials(&files)?;
    let t0 = Instant::now();
    let shot = load_rig(&a.shot)?;
    let read_s = shot.read_seconds;
    let t_write = Instant::now();
    finalize(&a.shot, &a.layer, &output, &partials, shot)?;
    progress::report(&a.shot, None, t0, &Timings { read_s, detect_s: 0.0, write_s: t_write.elapsed().as_secs_f64(), extra: vec![] })?;
    Ok(EXIT_OK)
}

/// The files named, and the `*.usdstereo` files of the folders named.
fn partial_files(parts: &[PathBuf]) -> Result<Vec<PathBuf>, CliError> {
    let mut files = Vec::new();
    for p in parts {
        if p.is_dir() {
            let entries = std::fs::read_dir(p).map_err(|e| CliError::Usage(format!("{}: cannot be read: {e}", p.display())))?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && f.extension().and_then(|e| e.to_str()) == Some(farm::EXTENSION))
                .collect();
            found.sort();
            files.extend(found);
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            return Err(CliError::Usage(format!("{}: no such partial result or folder", p.display())));
        }
    }
    if files.is_empty() {
        let names: Vec<String> = parts.iter().map(|p| p.display().to_string()).collect();
        return Err(CliError::Usage(farm::FarmError::Empty(names.join(", ")).to_string()));
    }
    Ok(files)
}

fn read_partials(files: &[PathBuf]) -> Result<Vec<(String, Partial)>, CliError> {
    files
        .iter()
        .map(|f| {
            let name = f.display().to_string();
            let text = std::fs::read_to_string(f).map_err(|e| CliError::Usage(format!("{name}: cannot be read: {e}")))?;
            let p = Partial::parse(&name, &text).map_err(|e| CliError::Usage(e.to_string()))?;
            Ok((name, p))
        })
        .collect()
}

/// Merges the partials over the shot's rig and writes the layer: the same
/// bytes a single `annotate` run with the same options writes.
fn finalize(shot: &ShotArgs, layer: &LayerArgs, output: &Path, partials: &[(String, Partial)], rig_only: LoadedShot) -> Result<Vec<FrameResult>, CliError> {
    let LoadedShot { mut bridge, scene, rigs, .. } = rig_only;
    let expected = Expected {
        shot: fingerprint(&shot.stage, scene.rig.anchor_path(), &bridge)?,
        parameters: parameters(shot),
        frames: &scene.frames,
        rigs: rigs.iter().map(RigValues::of).collect(),
    };
    let results = farm::merge(partials, &expected).map_err(|e| CliError::Usage(e.to_string()))?;
    let (left, right) = mask_series(&results, &rigs, layer.mask_mode, layer.ease_rate);
    let built = annotate_layer::build(&annotate_layer::AnnotateInput {
        scene: &scene,
        rigs: &rigs,
        left_depths: &left,
        right_depths: &right,
        guides: !layer.no_guides,
        parameters: annotate::layer_parameters(shot, &scene, layer.mask_mode, layer.ease_rate, !layer.no_guides),
    });
    bridge.write_layer(output, &built)?;
    if shot.verbose {
        eprint!("{}", bridge.diagnostics());
    }
    if !shot.quiet {
        annotate::print_summary(output, &scene, &results, &left, &right);
    }
    Ok(results)
}

// ------------------------------------------------------------------ farm

/// One chunk: its frames, its partial and the command that makes it.
struct Chunk {
    first: f64,
    last: f64,
    partial: PathBuf,
    argv: Vec<String>,
}

pub fn run_farm(a: FarmArgs) -> Result<u8, CliError> {
    let t0 = Instant::now();
    let output = a.layer.output(&a.shot.stage)?;
    if a.chunk == 0 {
        return Err(CliError::Usage("--chunk must be at least 1 frame".into()));
    }
    if a.workers == 0 {
        return Err(CliError::Usage("--workers must be at least 1".into()));
    }
    if let Some(t) = a.timeout {
        if !(t.is_finite() && t > 0.0) {
            return Err(CliError::Usage(format!("--timeout {t} must be a finite number of seconds > 0")));
        }
    }
    if a.scheduler.is_some() && a.workers != 1 {
        return Err(CliError::Usage("--workers is for the local cluster; with --scheduler the cluster has its own workers".into()));
    }
    let parts = match &a.parts {
        Some(p) => p.clone(),
        None => {
            let stem = output.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "shot".into());
            output.with_file_name(format!("{stem}.parts"))
        }
    };
    if parts.exists() && !parts.is_dir() {
        return Err(CliError::Usage(format!("{}: --parts must be a folder", parts.display())));
    }
    // Read the rig first: a bad shot fails here, before anything is submitted.
    let rig_only = load_rig(&a.shot)?;
    std::fs::create_dir_all(&parts).map_err(|e| CliError::Usage(format!("{}: cannot create the partials folder: {e}", parts.display())))?;
    let parts = parts.canonicalize().unwrap_or(parts);
    let tool = match &a.tool {
        // A path is made absolute (workers run elsewhere); a bare name is
        // looked up on each worker's PATH.
        Some(t) if t.components().count() > 1 => std::path::absolute(t).unwrap_or_else(|_| t.clone()),
        Some(t) => t.clone(),
        None => std::env::current_exe().map_err(|e| CliError::Usage(format!("cannot find the usdstereo executable: {e}; give --tool")))?,
    };
    let stage = std::path::absolute(&a.shot.stage).unwrap_or_else(|_| a.shot.stage.clone());
    let chunks: Vec<Chunk> = rig_only
        .scene
        .frames
        .chunks(a.chunk)
        .map(|c| {
            let (first, last) = (c[0], c[c.len() - 1]);
            let partial = parts.join(farm::chunk_file_name(first, last));
            let mut argv = vec![
                tool.to_string_lossy().into_owned(),
                "annotate".into(),
                stage.to_string_lossy().into_owned(),
                format!("--frames={}:{}", exact(first), exact(last)),
                "--partial".into(),
                partial.to_string_lossy().into_owned(),
            ];
            argv.extend(shot_args(&a.shot));
            argv.push("--quiet".into());
            Chunk { first, last, partial, argv }
        })
        .collect();

    if a.print_tasks {
        let mut out = std::io::stdout().lock();
        for c in &chunks {
            let line: Vec<String> = c.argv.iter().map(|s| shell_quote(s)).collect();
            let _ = writeln!(out, "{}", line.join(" "));
        }
        let mut fin = vec![tool.to_string_lossy().into_owned(), "finalize".into(), a.shot.stage.to_string_lossy().into_owned()];
        for c in &chunks {
            fin.push(c.partial.to_string_lossy().into_owned());
        }
        fin.extend(shot_args(&a.shot));
        fin.extend(a.layer.to_args(&output));
        if let Some(f) = a.shot.frames {
            fin.push(format!("--frames={}:{}", exact(f.0), exact(f.1)));
        }
        eprintln!("usdstereo: {} chunks; once all have run: {}", chunks.len(), fin.iter().map(|s| shell_quote(s)).collect::<Vec<_>>().join(" "));
        return Ok(EXIT_OK);
    }

    let env = Environment::locate()?;
    let report = run_driver(&env, &a, &chunks)?;
    let run_seconds = report.get("seconds").and_then(Json::as_f64).unwrap_or(0.0);
    let workers = report.get("workers").and_then(Json::as_u64).unwrap_or(0);
    let files: Vec<PathBuf> = chunks.iter().map(|c| c.partial.clone()).collect();
    let partials = read_partials(&files)?;
    let t_fin = Instant::now();
    finalize(&a.shot, &a.layer, &output, &partials, rig_only)?;
    if !a.shot.quiet {
        println!(
            "  farm: {} chunks of up to {} frames on {} worker{}, chunks {:.1} s, finalize {:.2} s, total {:.1} s; partials in {}",
            chunks.len(),
            a.chunk,
            workers,
            if workers == 1 { "" } else { "s" },
            run_seconds,
            t_fin.elapsed().as_secs_f64(),
            t0.elapsed().as_secs_f64(),
            parts.display()
        );
    }
    // The chunks read and detect on the workers: their wall time is `chunks_s`.
    let timings = Timings { read_s: 0.0, detect_s: 0.0, write_s: t_fin.elapsed().as_secs_f64(), extra: vec![("chunks_s", run_seconds)] };
    progress::report(&a.shot, None, t0, &timings)?;
    Ok(EXIT_OK)
}

/// The shot options a chunk needs to reproduce this run's detection.
fn shot_args(shot: &ShotArgs) -> Vec<String> {
    let mut v = Vec::new();
    if let Some(c) = &shot.camera {
        v.extend(["--camera".into(), c.clone()]);
    }
    if let Some(w) = shot.screen_width {
        v.push(format!("--screen-width={}", exact(w)));
    }
    if let Some(m) = shot.max_parallax {
        v.push(format!("--max-parallax={}", exact(m)));
    }
    if shot.bridge_timeout != crate::bridge::process::DEFAULT_REPLY_TIMEOUT.as_secs_f64() {
        v.push(format!("--bridge-timeout={}", exact(shot.bridge_timeout)));
    }
    v
}

/// A number as text that parses back to the same `f64`.
fn exact(v: f64) -> String {
    format!("{v}")
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:=@%+,".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Runs `python_bridge/farm.py`: it submits the chunks to the cluster,
/// shows progress on stderr and answers one JSON object on stdout.
fn run_driver(env: &Environment, a: &FarmArgs, chunks: &[Chunk]) -> Result<Json, CliError> {
    let script = env.home.join("python_bridge/farm.py");
    let request = json!({
        "tasks": chunks.iter().map(|c| json!({
            "name": format!("{}:{}", super::fmt_frame(c.first), super::fmt_frame(c.last)),
            "argv": c.argv,
            "partial": c.partial.to_string_lossy(),
        })).collect::<Vec<_>>(),
        "scheduler": a.scheduler,
        "workers": a.workers,
        "retries": a.retries,
        "timeout": a.timeout,
        "wait_workers": a.wait_workers,
        "progress": !a.shot.quiet && std::io::stderr().is_terminal(),
    });
    let mut child = Command::new(&env.python)
        .arg("-E")
        .arg("-s")
        .arg(&script)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .env("PYTHONUNBUFFERED", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| CliError::Usage(format!("cannot start the farm driver ({} {}): {e}", env.python.display(), script.display())))?;
    {
        let mut stdin = child.stdin.take().expect("piped stdin");
        stdin
            .write_all(request.to_string().as_bytes())
            .map_err(|e| CliError::Usage(format!("the farm driver stopped before it got its tasks: {e}")))?;
    }
    let out = child.wait_with_output().map_err(|e| CliError::Usage(format!("the farm driver failed: {e}")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let answer: Option<Json> = text.lines().rev().find_map(|l| serde_json::from_str::<Json>(l).ok()).filter(Json::is_object);
    match answer {
        Some(r) if r.get("ok").and_then(Json::as_bool) == Some(true) => Ok(r),
        Some(r) => Err(CliError::Usage(r.get("error").and_then(Json::as_str).unwrap_or("the farm run failed").to_string())),
        None => Err(CliError::Usage(format!(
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
}
