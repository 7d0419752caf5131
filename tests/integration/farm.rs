//! Splitting a shot across a farm: `annotate --partial`, `finalize` and
//! `farm` on a real Dask scheduler with two worker processes on loopback
//! (started here, with free ports, and always cleaned up), against single
//! `annotate` runs: byte for byte, and value for value through pxr.

use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

/// No farm test may run longer than this per command.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(120);
/// Passed to `usdstereo farm --timeout`.
const FARM_TIMEOUT: &str = "90";

/// Runs the tool like `util::usdstereo`, but killed (and the test failed)
/// after `COMMAND_TIMEOUT`.
fn usdstereo_bounded(args: &[String]) -> Run {
    let dir = std::env::temp_dir();
    let out = tempfile::NamedTempFile::new().unwrap();
    let err = tempfile::NamedTempFile::new().unwrap();
    let mut child = Command::new(bin())
        .args(args)
        .current_dir(&dir)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("HOME", &dir)
        .stdin(Stdio::null())
        .stdout(out.reopen().unwrap())
        .stderr(err.reopen().unwrap())
        .spawn()
        .expect("run usdstereo");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > COMMAND_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("usdstereo {args:?} ran longer than {COMMAND_TIMEOUT:?}: {}", std::fs::read_to_string(err.path()).unwrap_or_default());
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Run {
        code: status.code().unwrap_or(-1),
        stdout: std::fs::read_to_string(out.path()).unwrap_or_default(),
        stderr: std::fs::read_to_string(err.path()).unwrap_or_default(),
    }
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// A single `annotate` run: the answer the farm must reproduce.
fn single(stage: &Path, out: &Path, extra: &[&str]) -> Vec<u8> {
    let mut args = strings(&["annotate", &s(stage), "-o", &s(out), "--quiet"]);
    args.extend(strings(extra));
    usdstereo_bounded(&args).ok();
    std::fs::read(out).unwrap()
}

/// Byte equality, then value-for-value equality read back through pxr.
#[track_caller]
fn assert_same_layer(expected: &Path, got: &Path, what: &str) {
    let (a, b) = (std::fs::read(expected).unwrap(), std::fs::read(got).unwrap());
    let cmp = py_json("tests/support/compare_layers.py", [expected, got]);
    assert_eq!(cmp["equal"], true, "{what}: layers differ: {}", cmp["differences"]);
    assert!(cmp["time_samples"].as_u64().unwrap() > 100, "{what}: suspiciously few time samples: {cmp}");
    assert!(a == b, "{what}: the layers are equal in value but not byte for byte ({} vs {} bytes)", a.len(), b.len());
}

fn frame_range(stage: &Path) -> (i64, i64) {
    let text = std::fs::read_to_string(stage).unwrap();
    let get = |key: &str| -> i64 {
        let line = text.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("{key} in {}", stage.display()));
        line.split('=').nth(1).unwrap().trim().parse::<f64>().unwrap() as i64
    };
    (get("startTimeCode"), get("endTimeCode"))
}

/// Partials over uneven chunks (5, 7, 5, 7, ...) of the whole range.
fn make_partials(stage: &Path, dir: &Path, extra: &[&str]) -> Vec<PathBuf> {
    let (a, b) = frame_range(stage);
    let mut files = Vec::new();
    let mut f = a;
    let mut k = 0;
    while f <= b {
        let last = (f + if k % 2 == 0 { 4 } else { 6 }).min(b);
        let file = dir.join(format!("{f}_{last}.usdstereo"));
        let mut args = strings(&["annotate", &s(stage), "--frames", &format!("{f}:{last}"), "--partial", &s(&file), "--quiet"]);
        args.extend(strings(extra));
        usdstereo_bounded(&args).ok();
        files.push(file);
        f = last + 1;
        k += 1;
    }
    files
}

#[test]
fn finalize_equals_a_single_run_on_every_sample() {
    for shot in ["street_offaxis.usda", "pair_zup.usda", "toein_rig.usda", "instancing.usda"] {
        let stage = sample(shot);
        let dir = tempdir();
        let parts = dir.path().join("parts");
        std::fs::create_dir(&parts).unwrap();
        let files = make_partials(&stage, &parts, &[]);
        assert!(files.len() >= 2, "{shot}: needs several chunks");
        for mode in ["exact", "smooth"] {
            let want = dir.path().join(format!("single.{mode}.usda"));
            single(&stage, &want, &["--mask-mode", mode]);
            let got = dir.path().join(format!("final.{mode}.usda"));
            usdstereo_bounded(&strings(&["finalize", &s(&stage), &s(&parts), "-o", &s(&got), "--mask-mode", mode, "--quiet"])).ok();
            assert_same_layer(&want, &got, &format!("{shot} {mode}"));
        }
    }
}

#[test]
fn finalize_keeps_the_run_parameters() {
    // Screen overrides, no guides, a sub-range, a .usdc output, partials
    // named one by one.
    let stage = sample("street_offaxis.usda");
    let dir = tempdir();
    let extra = ["--screen-width", "12.5", "--max-parallax", "0.05"];
    let mut files = Vec::new();
    for (a, b) in [(1010, 1024), (1025, 1040)] {
        let file = dir.path().join(format!("{a}.usdstereo"));
        let mut args = strings(&["annotate", &s(&stage), "--frames", &format!("{a}:{b}"), "--partial", &s(&file), "-q"]);
        args.extend(strings(&extra));
        usdstereo_bounded(&args).ok();
        files.push(s(&file));
    }
    let want = dir.path().join("single.usdc");
    let mut args = strings(&["--frames", "1010:1040", "--mask-mode", "smooth", "--no-guides"]);
    args.extend(strings(&extra));
    single(&stage, &want, &args.iter().map(String::as_str).collect::<Vec<_>>());
    let got = dir.path().join("final.usdc");
    let mut fin = strings(&["finalize", &s(&stage)]);
    fin.extend(files);
    fin.extend(strings(&["-o", &s(&got), "-q"]));
    fin.extend(args);
    usdstereo_bounded(&fin).ok();
    assert_same_layer(&want, &got, "street with overrides");
}

/// Every refusal is one line, `usdstereo: error: ...`, exit code 2.
#[track_caller]
fn refused(args: &[String], needle: &str) {
    let r = usdstereo_bounded(args);
    assert_eq!(r.code, 2, "should be refused: {args:?}\nstdout {}\nstderr {}", r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line on stderr: {}", r.stderr);
    assert!(lines[0].starts_with("usdstereo: error: "), "{}", lines[0]);
    assert!(lines[0].contains(needle), "expected '{needle}' in: {}", lines[0]);
}

#[test]
fn finalize_refuses_partials_that_do_not_fit() {
    let dir = tempdir();
    // A copy of a shot, so it can be edited after its partials are made.
    let stage = dir.path().join("toein.usda");
    std::fs::copy(sample("toein_rig.usda"), &stage).unwrap();
    let part = |name: &str, frames: &str, extra: &[&str]| -> String {
        let file = dir.path().join(name);
        let mut args = strings(&["annotate", &s(&stage), "--frames", frames, "--partial", &s(&file), "-q"]);
        args.extend(strings(extra));
        usdstereo_bounded(&args).ok();
        s(&file)
    };
    let a = part("a.usdstereo", "1:12", &[]);
    let b = part("b.usdstereo", "13:24", &[]);
    let overlap = part("overlap.usdstereo", "10:16", &[]);
    let other_params = part("params.usdstereo", "13:24", &["--max-parallax", "0.05"]);
    let out = s(&dir.path().join("out.usda"));
    let fin = |parts: &[&str]| -> Vec<String> {
        let mut v = strings(&["finalize", &s(&stage)]);
        v.extend(strings(parts));
        v.extend(strings(&["-o", &out]));
        v
    };
    // The good case first, so the refusals below are about what they say.
    usdstereo_bounded(&fin(&[&a, &b])).ok();

    refused(&fin(&[&a]), "no partial covers frames 13:24 of 1:24");
    refused(&fin(&[&a, &b, &overlap]), "overlapping partials");
    refused(&fin(&[&a, &other_params]), "made with other parameters: --max-parallax 0.05");
    // Another shot's partials.
    let street = dir.path().join("street.usdstereo");
    usdstereo_bounded(&strings(&["annotate", &s(&sample("street_offaxis.usda")), "--frames", "1001:1002", "--partial", &s(&street), "-q"])).ok();
    refused(&fin(&[&a, &b, &s(&street)]), "made from another shot");
    // Another tool version, another format version, not a partial at all.
    let text = std::fs::read_to_string(&b).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["tool_version"] = "0.0.9".into();
    let old = dir.path().join("old.usdstereo");
    std::fs::write(&old, v.to_string()).unwrap();
    refused(&fin(&[&a, &s(&old)]), "made by usdstereo 0.0.9");
    v["format_version"] = 7.into();
    std::fs::write(&old, v.to_string()).unwrap();
    refused(&fin(&[&a, &s(&old)]), "partial format version 7");
    let junk = dir.path().join("junk.usdstereo");
    std::fs::write(&junk, "not json").unwrap();
    refused(&fin(&[&a, &s(&junk)]), "not a usdstereo partial result");
    // An empty folder.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    refused(&fin(&[&s(&empty)]), "no partial results to finalize");
    // The shot edited after the partials were made.
    let mut shot = std::fs::read_to_string(&stage).unwrap();
    shot.push_str("\n# edited\n");
    std::fs::write(&stage, shot).unwrap();
    refused(&fin(&[&a, &b]), "toein.usda changed (SHA-256");
}

// ------------------------------------------------------------------ Dask

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A Dask scheduler and workers on loopback, killed (process groups and
/// all) when dropped.
struct Cluster {
    address: String,
    scheduler: Child,
    workers: Vec<Child>,
    dir: tempfile::TempDir,
}

impl Cluster {
    fn start(workers: usize, worker_env: &[(&str, String)]) -> Cluster {
        use std::os::unix::process::CommandExt;
        let dir = tempdir();
        let dask = root().join(".venv/bin/dask");
        let port = free_port();
        let logs = dir.path().to_path_buf();
        let log = |name: &str| std::fs::File::create(logs.join(name)).unwrap();
        let scheduler = Command::new(&dask)
            .args(["scheduler", "--host", "127.0.0.1", "--port", &port.to_string(), "--no-dashboard", "--idle-timeout", "300"])
            .current_dir(dir.path())
            .env_clear()
            .env("PATH", "/usr/bin:/bin")
            .env("HOME", dir.path())
            .stdin(Stdio::null())
            .stdout(log("scheduler.log"))
            .stderr(log("scheduler.err"))
            .process_group(0)
            .spawn()
            .expect("start dask scheduler");
        let address = format!("tcp://127.0.0.1:{port}");
        let mut cluster = Cluster { address, scheduler, workers: vec![], dir };
        let t0 = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(t0.elapsed() < Duration::from_secs(60), "the dask scheduler did not start");
            assert!(cluster.scheduler.try_wait().unwrap().is_none(), "the dask scheduler exited");
            std::thread::sleep(Duration::from_millis(100));
        }
        for i in 0..workers {
            let mut cmd = Command::new(&dask);
            cmd.args(["worker", &cluster.address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"])
                .args(["--name", &format!("w{i}"), "--death-timeout", "60", "--local-directory"])
                .arg(cluster.dir.path())
                .current_dir(cluster.dir.path())
                .env_clear()
                .env("PATH", "/usr/bin:/bin")
                .env("HOME", cluster.dir.path())
                .stdin(Stdio::null())
                .stdout(log(&format!("w{i}.log")))
                .stderr(log(&format!("w{i}.err")))
                .process_group(0);
            for (k, v) in worker_env {
                cmd.env(k, v);
            }
            cluster.workers.push(cmd.spawn().expect("start dask worker"));
        }
        cluster
    }

    fn farm(&self, stage: &Path, out: &Path, extra: &[&str]) -> Run {
        let mut args = strings(&["farm", &s(stage), "--scheduler", &self.address, "--wait-workers", &self.workers.len().to_string()]);
        args.extend(strings(&["--timeout", FARM_TIMEOUT, "-o", &s(out)]));
        args.extend(strings(extra));
        usdstereo_bounded(&args)
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for e in std::fs::read_dir(self.dir.path()).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "err") {
                let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(15).collect();
                s.push_str(&format!("--- {}\n{}\n", e.path().display(), tail.into_iter().rev().collect::<Vec<_>>().join("\n")));
            }
        }
        s
    }
}

fn kill_group(child: &mut Child) {
    let _ = Command::new("kill").args(["-KILL", "--", &format!("-{}", child.id())]).stderr(Stdio::null()).status();
    let _ = child.kill();
    let _ = child.wait();
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for w in &mut self.workers {
            kill_group(w);
        }
        kill_group(&mut self.scheduler);
    }
}

#[test]
fn farm_on_a_dask_cluster_equals_single_runs() {
    let cluster = Cluster::start(2, &[]);
    let dir = tempdir();
    for (shot, chunk, mode) in [
        ("street_offaxis.usda", "7", "smooth"),
        ("pair_zup.usda", "5", "exact"),
        ("toein_rig.usda", "6", "smooth"),
        ("instancing.usda", "5", "exact"),
    ] {
        let stage = sample(shot);
        let want = dir.path().join(format!("{shot}.single.usda"));
        single(&stage, &want, &["--mask-mode", mode]);
        let got = dir.path().join(format!("{shot}.farm.usda"));
        let r = cluster.farm(&stage, &got, &["--chunk", chunk, "--mask-mode", mode]);
        assert_eq!(r.code, 0, "{shot}: farm failed: {}\n{}", r.stderr, cluster.logs());
        assert!(r.stdout.contains("on 2 workers"), "{shot}: {}", r.stdout);
        assert_same_layer(&want, &got, &format!("{shot} on the farm"));
    }
}

#[test]
fn farm_survives_a_killed_worker_and_a_failing_chunk() {
    // The workers run a wrapper instead of the tool: the first chunk to
    // start kills its worker (SIGKILL, mid-task), the second fails once
    // (exit 3); everything else runs the real tool.
    let dir = tempdir();
    let markers = dir.path().join("markers");
    std::fs::create_dir(&markers).unwrap();
    let wrapper = dir.path().join("flaky-usdstereo");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\n\
             if mkdir \"$FLAKY_MARKERS/kill\" 2>/dev/null; then kill -KILL $PPID; exit 1; fi\n\
             if mkdir \"$FLAKY_MARKERS/fail\" 2>/dev/null; then echo 'simulated chunk failure' >&2; exit 3; fi\n\
             exec '{}' \"$@\"\n",
            bin().display()
        ),
    )
    .unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let mut cluster = Cluster::start(2, &[("FLAKY_MARKERS", s(&markers))]);
    let stage = sample("street_offaxis.usda");
    let want = dir.path().join("single.usda");
    single(&stage, &want, &["--mask-mode", "smooth"]);
    let got = dir.path().join("farm.usda");
    let parts = dir.path().join("parts");
    let r = cluster.farm(&stage, &got, &["--chunk", "4", "--mask-mode", "smooth", "--retries", "2", "--tool", &s(&wrapper), "--parts", &s(&parts)]);
    assert_eq!(r.code, 0, "farm failed: {}\n{}", r.stderr, cluster.logs());
    assert!(markers.join("kill").is_dir() && markers.join("fail").is_dir(), "both faults should have happened");
    let dead = cluster.workers.iter_mut().filter_map(|w| w.try_wait().unwrap()).count();
    assert_eq!(dead, 1, "exactly one worker should have been killed");
    // Nothing lost, nothing duplicated: one partial per chunk, and the layer.
    let mut names: Vec<String> = std::fs::read_dir(&parts).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names.len(), 12, "{names:?}");
    assert_eq!(names[0], "1001_1004.usdstereo");
    assert_same_layer(&want, &got, "street after a killed worker");
}

#[test]
fn farm_with_a_local_cluster() {
    let dir = tempdir();
    let stage = sample("pair_zup.usda");
    let want = dir.path().join("single.usda");
    single(&stage, &want, &["--mask-mode", "smooth"]);
    let got = dir.path().join("farm.usda");
    let r = usdstereo_bounded(&strings(&["farm", &s(&stage), "--workers", "2", "--chunk", "8", "--mask-mode", "smooth", "--timeout", FARM_TIMEOUT, "-o", &s(&got)]));
    assert_eq!(r.code, 0, "farm failed: {}", r.stderr);
    // Default partials folder: next to the output.
    assert_eq!(std::fs::read_dir(dir.path().join("farm.parts")).unwrap().count(), 3);
    assert_same_layer(&want, &got, "pair on a local cluster");
    // A scheduler nobody runs is one clear line.
    let r = usdstereo_bounded(&strings(&["farm", &s(&stage), "--scheduler", &format!("tcp://127.0.0.1:{}", free_port()), "-o", &s(&got), "--timeout", "30"]));
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.starts_with("usdstereo: error: cannot reach the Dask scheduler at tcp://127.0.0.1:"), "{}", r.stderr);
    assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
}

#[test]
fn print_tasks_gives_one_command_line_per_chunk() {
    // What a studio on OpenCue, Deadline or Tractor does: run the printed
    // lines as jobs, then the finalize line.
    let dir = tempdir();
    let stage = sample("toein_rig.usda");
    let out = dir.path().join("out.usda");
    let r = usdstereo_bounded(&strings(&["farm", &s(&stage), "--chunk", "10", "--print-tasks", "-o", &s(&out), "--mask-mode", "smooth"]));
    r.ok();
    let lines: Vec<&str> = r.stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{}", r.stdout);
    assert!(lines[2].contains("--frames=21:24"), "{}", lines[2]);
    for line in &lines {
        let argv: Vec<String> = line.split(' ').map(String::from).collect();
        assert_eq!(argv[0], s(&bin()));
        usdstereo_bounded(&argv[1..]).ok();
    }
    let fin = r.stderr.split("once all have run: ").nth(1).expect("a finalize hint").trim();
    let argv: Vec<String> = fin.split(' ').map(String::from).collect();
    assert_eq!(argv[1], "finalize");
    usdstereo_bounded(&argv[1..]).ok();
    let want = dir.path().join("single.usda");
    single(&stage, &want, &["--mask-mode", "smooth"]);
    assert_same_layer(&want, &out, "toe-in from printed tasks");
}
