//! Every file the tool writes gets the umask's mode, and every output path
//! is checked before any work (issue 12): outputs on a shared farm folder
//! are readable by others, and a bad last argument writes nothing.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Command;

use crate::util::*;

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).permissions().mode() & 0o777
}

/// Runs the tool under `umask` (through /bin/sh, as a shell user would).
fn with_umask(umask: &str, dir: &Path, args: &[&str]) -> Run {
    let mut line = format!("umask {umask}; exec '{}'", bin().display());
    for a in args {
        line.push_str(&format!(" '{a}'"));
    }
    let o = Command::new("/bin/sh").arg("-c").arg(&line).current_dir(dir).env_clear().env("PATH", "/usr/bin:/bin").env("HOME", dir).output().unwrap();
    let r = Run { code: o.status.code().unwrap_or(-1), stdout: String::from_utf8_lossy(&o.stdout).into(), stderr: String::from_utf8_lossy(&o.stderr).into() };
    assert_eq!(r.code, 0, "{args:?}: {}", r.stderr);
    r
}

#[test]
fn every_output_gets_the_mode_of_the_umask() {
    let stage = sample("street_offaxis.usda");
    let st = stage.to_str().unwrap();
    for (umask, want) in [("022", 0o644), ("027", 0o640), ("002", 0o664)] {
        let dir = tempdir();
        let d = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
        with_umask(umask, dir.path(), &["annotate", st, "-q", "-o", &d("a.usda"), "--review", &d("review.usda"), "--report", &d("r.json"), "--timings", &d("t.json"), "--export-2d", &d("masks")]);
        with_umask(umask, dir.path(), &["annotate", st, "-q", "--frames", "1001:1003", "--partial", &d("p.usdstereo")]);
        with_umask(umask, dir.path(), &["preview", st, "-q", "--frame", "1012", "--width", "64", "-o", &d("preview")]);
        with_umask(umask, dir.path(), &["city", st, "-q", "-o", &d("city.usda"), "--top-view", &d("top.png")]);
        let mut files = vec![];
        for e in walk(dir.path()) {
            files.push(e);
        }
        assert!(files.len() >= 12, "{files:?}");
        for f in &files {
            assert_eq!(mode(f), want, "umask {umask}: {} has mode {:o}", f.display(), mode(f));
            assert!(!f.file_name().unwrap().to_string_lossy().contains(".tmp-"), "left behind: {}", f.display());
        }
    }
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = vec![];
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// Each bad output path is refused before the shot is read: one line, exit
/// 2, and nothing written (not the layer, not the other outputs).
#[test]
fn a_bad_output_path_is_refused_before_any_work() {
    let stage = sample("street_offaxis.usda");
    let st = stage.to_str().unwrap();
    let dir = tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    std::fs::create_dir(dir.path().join("folder.json")).unwrap();
    let layer = d("a.usda");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--review".into(), d("bad.txt")], "bad.txt: the output must end in .usda"),
        (vec!["--review".into(), d("none/r.usda")], "does not exist"),
        (vec!["--report".into(), d("none/r.json")], "--report: the folder"),
        (vec!["--report".into(), d("folder.json")], "--report: is a folder"),
        (vec!["--timings".into(), "/proc/1/t.json".into()], "--timings: the folder /proc/1 is not writable"),
        (vec!["--export-2d".into(), d("none/m.csv")], "--export-2d"),
    ];
    for (extra, needle) in cases {
        let mut args: Vec<String> = vec!["annotate".into(), st.into(), "-o".into(), layer.clone(), "--report".into(), d("ok.json")];
        if extra[0] == "--report" {
            args.truncate(4);
        }
        args.extend(extra.clone());
        let r = usdstereo(&args);
        assert_eq!(r.code, 2, "{extra:?}: {}", r.stderr);
        let lines: Vec<&str> = r.stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{extra:?}: {}", r.stderr);
        assert!(lines[0].contains(needle), "{extra:?}: '{}' lacks '{needle}'", lines[0]);
        let written: Vec<_> = std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).filter(|n| n != "folder.json").collect();
        assert!(written.is_empty(), "{extra:?}: wrote {written:?}");
    }
    for (cmd, extra) in [("city", vec!["--top-view", "/nonexistent/top.png"]), ("check", vec!["--report", "/nonexistent/c.json"])] {
        let mut args = vec![cmd, st];
        if cmd == "city" {
            args.extend(["-o", &layer]);
        }
        args.extend(extra);
        let r = usdstereo(&args);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("/nonexistent"), "{}", r.stderr);
        assert!(!Path::new(&layer).exists());
    }
}
