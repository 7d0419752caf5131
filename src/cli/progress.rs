//! What a long run tells the person watching it: a progress bar on stderr
//! for reading, detection and writing, and the timing split (`--timings`,
//! `--verbose`).
//!
//! The bar appears only when stderr is a terminal, `--quiet` is off and the
//! phase has run for [`SHOW_AFTER`]: quick runs and farm logs stay clean.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use super::{write_json, CliError, ShotArgs};
use crate::bridge::Bridge;

/// How long a phase runs before its bar appears.
pub const SHOW_AFTER: Duration = Duration::from_secs(2);

/// A phase of work with an optional total; draws nothing until it has run
/// for [`SHOW_AFTER`].
pub struct Progress {
    done: Arc<AtomicU64>,
    finished: Arc<AtomicBool>,
    bar: Arc<Mutex<Option<ProgressBar>>>,
    watcher: Option<std::thread::JoinHandle<()>>,
}

impl Progress {
    pub fn start(shot: &ShotArgs, label: &str, total: Option<u64>) -> Progress {
        let done = Arc::new(AtomicU64::new(0));
        let finished = Arc::new(AtomicBool::new(false));
        let bar: Arc<Mutex<Option<ProgressBar>>> = Arc::new(Mutex::new(None));
        let enabled = !shot.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr());
        let watcher = enabled.then(|| {
            let (done, finished, bar, label) = (done.clone(), finished.clone(), bar.clone(), label.to_string());
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while !finished.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(100));
                    if t0.elapsed() < SHOW_AFTER {
                        continue;
                    }
                    let mut slot = bar.lock().unwrap();
                    let b = slot.get_or_insert_with(|| {
                        let b = match total {
                            Some(n) => ProgressBar::new(n).with_style(
                                ProgressStyle::with_template("usdstereo: {msg} [{bar:30}] {pos}/{len} ({elapsed})").unwrap().progress_chars("=> "),
                            ),
                            None => ProgressBar::new_spinner().with_style(ProgressStyle::with_template("usdstereo: {msg} {spinner} ({elapsed})").unwrap()),
                        };
                        b.set_message(label.clone());
                        // The bar appears late; its clock starts with the phase.
                        b.with_elapsed(t0.elapsed())
                    });
                    b.set_position(done.load(Ordering::Relaxed));
                    b.tick();
                }
            })
        });
        Progress { done, finished, bar, watcher }
    }

    /// One more unit of work done (callable from any thread).
    pub fn inc(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
    }

    pub fn finish(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.finished.store(true, Ordering::Relaxed);
        if let Some(w) = self.watcher.take() {
            let _ = w.join();
        }
        if let Some(b) = self.bar.lock().unwrap().take() {
            b.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The timing split of a run.
#[derive(Clone, Debug, Default)]
pub struct Timings {
    pub read_s: f64,
    pub detect_s: f64,
    pub write_s: f64,
    /// Phases particular to a command (`generate_s` for city, `referee_s`
    /// for check), written beside the standard keys.
    pub extra: Vec<(&'static str, f64)>,
}

/// Peak resident memory in MB of a process (`VmHWM` in /proc).
pub fn peak_rss_mb(pid: &str) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Writes `--timings` and prints the split with `--verbose`. The peak is
/// this process's plus the bridge's (they run side by side, so their sum
/// bounds what the run needs).
pub fn report(shot: &ShotArgs, bridge: Option<&Bridge>, started: Instant, t: &Timings) -> Result<(), CliError> {
    let total = started.elapsed().as_secs_f64();
    let own = peak_rss_mb("self").unwrap_or(0.0);
    let child = bridge.and_then(|b| peak_rss_mb(&b.pid().to_string())).unwrap_or(0.0);
    if shot.verbose {
        eprintln!(
            "usdstereo: read {:.3} s, detect {:.3} s, write {:.3} s, total {total:.3} s; peak memory {:.0} MB (tool {own:.0} MB + USD bridge {child:.0} MB)",
            t.read_s,
            t.detect_s,
            t.write_s,
            own + child
        );
        for (k, x) in &t.extra {
            eprintln!("usdstereo: {k} {x:.3}");
        }
        if let Some(b) = bridge {
            eprint!("{}", b.diagnostics());
        }
    }
    if let Some(path) = &shot.timings {
        let mut v = json!({
            "read_s": t.read_s,
            "detect_s": t.detect_s,
            "write_s": t.write_s,
            "total_s": total,
            "peak_rss_mb": own + child,
            "tool_peak_rss_mb": own,
            "bridge_peak_rss_mb": child,
        });
        for (k, x) in &t.extra {
            v[*k] = json!(x);
        }
        write_json(path, &v)?;
    }
    Ok(())
}
