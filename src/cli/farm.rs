//! Beyond one machine: `annotate --partial` (pass 1, per frame range, on any
//! node), `usdstereo finalize` (pass 2, once, cheap) and `usdstereo farm`
//! (both, with the chunks run on a Dask cluster by `python_bridge/farm.py`).
//!
//! The partial format, the merge rules, the chunk plan and the driver are in
//! [`crate::farm`]; this file parses, calls and prints.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use super::progress::{self, Timings};
use super::{write_json, CliError, LayerArgs, ShotArgs, EXIT_OK};
use crate::annotate;
use crate::bridge::Environment;
use crate::farm::run::{self as passes, Chunk, DriverRequest};
use crate::farm::{self, Partial};
use crate::scene::fmt_frame;
use crate::shot::{Read, Shot};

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
pub fn annotate_partial(args: &ShotArgs, partial: &Path) -> Result<u8, CliError> {
    if partial.is_dir() {
        return Err(CliError::Usage(format!("{}: --partial names a folder; give a file such as {}", partial.display(), farm::chunk_file_name(1001.0, 1024.0))));
    }
    if same_file(&args.stage, partial) {
        return Err(CliError::Usage(format!("{}: the partial would overwrite the input stage", partial.display())));
    }
    if let Some(dir) = partial.parent().filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
        std::fs::create_dir_all(dir).map_err(|e| CliError::Usage(format!("{}: cannot create the folder: {e}", dir.display())))?;
    }
    super::check_writable(partial, "--partial")?;
    let t0 = Instant::now();
    let shot = super::load_shot(args, args.options()?, Read::Detection)?;
    let t_detect = Instant::now();
    let results = shot.detect(&|| {});
    let detect_s = t_detect.elapsed().as_secs_f64();
    let p = passes::partial(&shot, &results)?;
    write_json(partial, &p.to_json())?;
    if !args.quiet {
        let violating = results.iter().filter(|r| r.left.d_min.is_some() || r.right.d_min.is_some()).count();
        let frames = &shot.scene.frames;
        println!(
            "usdstereo: wrote partial {} ({} frames {}..{}, {violating} violating, {:.2} s)",
            partial.display(),
            results.len(),
            fmt_frame(frames[0]),
            fmt_frame(frames[frames.len() - 1]),
            t0.elapsed().as_secs_f64()
        );
    }
    progress::report(args, Some(&shot.bridge), t0, &Timings { read_s: shot.read_seconds, detect_s, write_s: 0.0, extra: vec![] })?;
    Ok(EXIT_OK)
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

// ------------------------------------------------------------------ pass 2

pub fn run_finalize(a: FinalizeArgs) -> Result<u8, CliError> {
    let output = a.layer.output(&a.shot.stage)?;
    let files = passes::partial_files(&a.parts)?;
    let partials = passes::read_partials(&files)?;
    let t0 = Instant::now();
    let shot = super::load_shot(&a.shot, a.shot.options()?, Read::RigOnly)?;
    let read_s = shot.read_seconds;
    let t_write = Instant::now();
    finalize(&a.shot, &a.layer, &output, &partials, shot)?;
    progress::report(&a.shot, None, t0, &Timings { read_s, detect_s: 0.0, write_s: t_write.elapsed().as_secs_f64(), extra: vec![] })?;
    Ok(EXIT_OK)
}

/// Merges the partials over the shot's rig and writes the layer: the same
/// bytes a single `annotate` run with the same options writes.
fn finalize(args: &ShotArgs, layer: &LayerArgs, output: &Path, partials: &[(String, Partial)], mut shot: Shot) -> Result<(), CliError> {
    let options = layer.annotate_options();
    let annotation = passes::finalize(&shot, partials, &options)?;
    let built = annotate::build_layer(&shot.options, &shot.scene, &shot.rigs, &annotation, &options);
    shot.bridge.write_layer(output, &built)?;
    if args.verbose {
        eprint!("{}", shot.bridge.diagnostics());
    }
    if !args.quiet {
        print!("{}", annotate::summary(output, &shot.scene, &annotation));
    }
    Ok(())
}

// ------------------------------------------------------------------ farm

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
        None => output.with_file_name(format!("{}.parts", crate::shot::stage_stem(&output))),
    };
    if parts.exists() && !parts.is_dir() {
        return Err(CliError::Usage(format!("{}: --parts must be a folder", parts.display())));
    }
    // Read the rig first: a bad shot fails here, before anything is submitted.
    let rig_only = super::load_shot(&a.shot, a.shot.options()?, Read::RigOnly)?;
    std::fs::create_dir_all(&parts).map_err(|e| CliError::Usage(format!("{}: cannot create the partials folder: {e}", parts.display())))?;
    let parts = parts.canonicalize().unwrap_or(parts);
    let tool = match &a.tool {
        // A path is made absolute (workers run elsewhere); a bare name is
        // looked up on each worker's PATH.
        Some(t) if t.components().count() > 1 => std::path::absolute(t).unwrap_or_else(|_| t.clone()),
        Some(t) => t.clone(),
        None => std::env::current_exe().map_err(|e| CliError::Usage(format!("cannot find the usdstereo executable: {e}; give --tool")))?,
    };
    let chunks: Vec<Chunk> = passes::plan_chunks(&rig_only.scene.frames, a.chunk, &parts, &tool, &rig_only.options);

    if a.print_tasks {
        let mut out = std::io::stdout().lock();
        for c in &chunks {
            let line: Vec<String> = c.argv.iter().map(|s| passes::shell_quote(s)).collect();
            let _ = writeln!(out, "{}", line.join(" "));
        }
        let mut fin = vec![tool.to_string_lossy().into_owned(), "finalize".into(), a.shot.stage.to_string_lossy().into_owned()];
        for c in &chunks {
            fin.push(c.partial.to_string_lossy().into_owned());
        }
        fin.extend(passes::shot_argv(&rig_only.options));
        fin.extend(a.layer.to_args(&output));
        if let Some(f) = a.shot.frames {
            fin.push(format!("--frames={}:{}", passes::exact(f.0), passes::exact(f.1)));
        }
        eprintln!("usdstereo: {} chunks; once all have run: {}", chunks.len(), fin.iter().map(|s| passes::shell_quote(s)).collect::<Vec<_>>().join(" "));
        return Ok(EXIT_OK);
    }

    let env = Environment::locate()?;
    let request = DriverRequest {
        tasks: DriverRequest::tasks_of(&chunks),
        scheduler: a.scheduler.clone(),
        workers: a.workers,
        retries: a.retries,
        timeout: a.timeout,
        wait_workers: a.wait_workers,
        progress: !a.shot.quiet && std::io::stderr().is_terminal(),
    };
    let reply = passes::run_driver(&env, &request)?;
    let files: Vec<PathBuf> = chunks.iter().map(|c| c.partial.clone()).collect();
    let partials = passes::read_partials(&files)?;
    let t_fin = Instant::now();
    finalize(&a.shot, &a.layer, &output, &partials, rig_only)?;
    if !a.shot.quiet {
        println!(
            "  farm: {} chunks of up to {} frames on {} worker{}, chunks {:.1} s, finalize {:.2} s, total {:.1} s; partials in {}",
            chunks.len(),
            a.chunk,
            reply.workers,
            if reply.workers == 1 { "" } else { "s" },
            reply.seconds,
            t_fin.elapsed().as_secs_f64(),
            t0.elapsed().as_secs_f64(),
            parts.display()
        );
    }
    // The chunks read and detect on the workers: their wall time is `chunks_s`.
    let timings = Timings { read_s: 0.0, detect_s: 0.0, write_s: t_fin.elapsed().as_secs_f64(), extra: vec![("chunks_s", reply.seconds)] };
    progress::report(&a.shot, None, t0, &timings)?;
    Ok(EXIT_OK)
}
