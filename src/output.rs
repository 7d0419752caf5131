//! The one writer of every file the Rust side of the tool writes (JSON
//! reports, timings, partials, PNGs, SVG, HTML, CSV), and the check every
//! output path gets before any work starts.
//!
//! A file is written to a temporary file beside its destination, flushed to
//! disk (`fsync`) and renamed over the destination, so a reader (or a
//! crash) sees the old file or the complete new one, never a torn one. The
//! temporary file is created with mode `0666` and the kernel applies the
//! process umask, so outputs get the same mode as any file the user makes
//! (0644 by default): on shared farm storage others can read them, just as
//! they read the layers (the bridge gives those the same umask-derived
//! mode). The temporary name is `.NAME.tmp-PID-N`, the pattern the bridge
//! uses, so the hardening tests' "nothing left behind" checks see both.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a file could not be written (or will not be writable), one line
/// naming the file.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: cannot write: {reason}")]
    Write { path: String, reason: String },
    #[error("{path}: {reason}")]
    Unusable { path: String, reason: String },
}

impl OutputError {
    /// What is wrong, without the file name (for messages that name it).
    pub fn reason(&self) -> &str {
        match self {
            OutputError::Write { reason, .. } | OutputError::Unusable { reason, .. } => reason,
        }
    }
}

/// Makes each temporary name of this process distinct (several files of
/// one report are written from parallel threads).
static SEQUENCE: AtomicU64 = AtomicU64::new(0);

/// The folder a path's file lives in (`.` for a bare name).
fn folder_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Removes the temporary file unless it was renamed into place.
struct Pending {
    path: PathBuf,
    done: bool,
}

impl Drop for Pending {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Writes `bytes` to `path` atomically with the umask's mode (module docs).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let fail = |e: std::io::Error| OutputError::Write { path: path.display().to_string(), reason: e.to_string() };
    if path.is_dir() {
        return Err(OutputError::Unusable { path: path.display().to_string(), reason: "is a folder".into() });
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "output".into());
    remove_stale_temporaries(folder_of(path), &name);
    let (file, pending) = loop {
        let n = SEQUENCE.fetch_add(1, Ordering::Relaxed);
        let tmp = folder_of(path).join(format!(".{name}.tmp-{}-{n}", std::process::id()));
        match create_with_umask_mode(&tmp) {
            Ok(f) => break (f, Pending { path: tmp, done: false }),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(fail(e)),
        }
    };
    let mut pending = pending;
    let mut file = file;
    file.write_all(bytes).map_err(fail)?;
    file.sync_all().map_err(fail)?;
    drop(file);
    std::fs::rename(&pending.path, path).map_err(fail)?;
    pending.done = true;
    // The rename itself is durable once the folder is synced; a folder that
    // cannot be opened for that (some network filesystems) is no error.
    if let Ok(dir) = File::open(folder_of(path)) {
        let _ = dir.sync_all();
    }
    Ok(())
}

/// A run killed with SIGKILL while writing leaves `.NAME.tmp-PID-N`; the
/// next write of NAME removes those whose process is gone (another live
/// writer's file is left alone).
fn remove_stale_temporaries(folder: &Path, name: &str) {
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = std::fs::read_dir(folder) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = file.strip_prefix(&prefix) else { continue };
        let Some((pid, n)) = rest.split_once('-') else { continue };
        let (Ok(pid), true) = (pid.parse::<u32>(), !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())) else { continue };
        if pid != std::process::id() && !process_running(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// True while `pid` is a live process; a zombie (killed, not yet reaped) is
/// not.
fn process_running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.rsplit_once(')').and_then(|(_, s)| s.split_whitespace().next()).is_some_and(|state| state != "Z"),
        Err(_) => false,
    }
}

/// A new file with mode 0666 masked by the process umask (the kernel does
/// the masking at creation, so no umask is read or changed here).
fn create_with_umask_mode(path: &Path) -> std::io::Result<File> {
    let mut options = OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o666);
    }
    options.open(path)
}

/// Writes pretty-printed JSON with a final newline, atomically.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), OutputError> {
    let mut text = serde_json::to_vec_pretty(value).expect("a JSON value serialises");
    text.push(b'\n');
    write_atomic(path, &text)
}

/// Checks, before any work, that `path` can be written: not a folder, in an
/// existing folder that is writable. `flag` names the option in the message
/// (`--report`). The bridge makes the same checks on layers it writes.
pub fn check_writable(path: &Path, flag: &str) -> Result<(), OutputError> {
    let unusable = |reason: String| OutputError::Unusable { path: path.display().to_string(), reason };
    if path.as_os_str().is_empty() {
        return Err(unusable(format!("{flag} needs a file name")));
    }
    if path.is_dir() {
        return Err(unusable(format!("{flag}: is a folder")));
    }
    let folder = folder_of(path);
    if !folder.is_dir() {
        return Err(unusable(format!("{flag}: the folder {} does not exist", folder.display())));
    }
    if !folder_is_writable(folder) {
        return Err(unusable(format!("{flag}: the folder {} is not writable", folder.display())));
    }
    Ok(())
}

/// `access(W_OK)` is not available without libc; creating (and removing) a
/// probe file is the answer the real write would get, even as root on
/// folders such as /proc.
fn folder_is_writable(folder: &Path) -> bool {
    let probe = folder.join(format!(".usdstereo-probe.tmp-{}-{}", std::process::id(), SEQUENCE.fetch_add(1, Ordering::Relaxed)));
    match create_with_umask_mode(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            true
        }
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(path: &Path) -> u32 {
        use std::os::unix::fs::PermissionsExt;
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    }

    /// The umask this test process runs with, read from /proc.
    fn umask() -> u32 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let line = status.lines().find(|l| l.starts_with("Umask:")).unwrap();
        u32::from_str_radix(line.split_whitespace().nth(1).unwrap(), 8).unwrap()
    }

    #[test]
    fn writes_replace_atomically_with_the_umask_mode() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        std::fs::write(&path, b"old").unwrap();
        write_atomic(&path, b"new bytes").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new bytes");
        assert_eq!(mode(&path), 0o666 & !umask());
        let names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert_eq!(names, vec!["a.json".to_string()], "no temporary file left");
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.json");
        // PID 1 is alive; a PID past the kernel's maximum never is.
        let (live, dead) = (dir.path().join(".r.json.tmp-1-0"), dir.path().join(".r.json.tmp-4999999-3"));
        let layer = dir.path().join(".r.json.tmp-4999999.usda");
        for f in [&live, &dead, &layer] {
            std::fs::write(f, b"x").unwrap();
        }
        write_atomic(&path, b"{}").unwrap();
        assert!(live.exists() && layer.exists() && !dead.exists());
    }

    #[test]
    fn json_ends_in_a_newline() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.json");
        write_json(&path, &serde_json::json!({"a": 1})).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\n  \"a\": 1\n}\n");
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("x.json");
        std::fs::create_dir(&folder).unwrap();
        assert!(matches!(write_atomic(&folder, b"x"), Err(OutputError::Unusable { .. })));
        let missing = dir.path().join("no/such/folder/c.json");
        let e = write_atomic(&missing, b"x").unwrap_err().to_string();
        assert!(e.starts_with(&missing.display().to_string()), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn outputs_are_checked_before_work() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_writable(&dir.path().join("ok.json"), "--report").is_ok());
        let e = check_writable(dir.path(), "--report").unwrap_err().to_string();
        assert!(e.contains("--report: is a folder"), "{e}");
        let e = check_writable(&dir.path().join("none/x.json"), "--timings").unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        let e = check_writable(Path::new("/proc/1/x.json"), "--report").unwrap_err().to_string();
        assert!(e.contains("not writable"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "the probe is removed");
    }
}
