//! A bridge that misbehaves (issue 12): the real binary run with
//! `USDSTEREO_HOME` pointing at a folder whose `python_bridge/start_bridge.py`
//! (the script the tool runs) is a fake that hangs, prints on its protocol output, dies half-way
//! through a message, or floods a malformed answer; and the real bridge
//! with C code writing to file descriptor 1 before every message.
//!
//! Each failure must end the run within a bound, with exit code 2, one line
//! saying what happened and the bridge's last stderr line, and the fake's
//! process gone (killed and reaped, not left running).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

/// The protocol helpers every fake imports (the real framing code).
fn preamble() -> String {
    format!(
        "import os, sys, time\nsys.path.insert(0, {:?})\nimport protocol\n\
         open(os.environ['FAKE_PID_FILE'], 'w').write(str(os.getpid()))\n\
         def hello(out):\n    protocol.send(out, {{'type': 'hello', 'protocol': 1, 'usd_version': [0, 26, 11], 'schema_registered': True}})\n",
        root().join("python_bridge").to_string_lossy()
    )
}

/// A project folder for `USDSTEREO_HOME` whose bridge is `script`.
fn fake_home(dir: &Path, script: &str) -> PathBuf {
    let home = dir.join("home");
    std::fs::create_dir_all(home.join("python_bridge")).unwrap();
    std::fs::write(home.join("python_bridge/start_bridge.py"), format!("{}{script}", preamble())).unwrap();
    std::os::unix::fs::symlink(root().join("schemas"), home.join("schemas")).unwrap();
    home
}

struct Outcome {
    code: i32,
    stderr: String,
    seconds: f64,
    fake_pid: Option<u32>,
}

/// Runs the tool with the fake bridge under `home`, killed after `limit`.
fn run_with_home(home: &Path, dir: &Path, args: &[&str], limit: f64) -> Outcome {
    use std::os::unix::process::CommandExt;
    let pid_file = dir.join("fake.pid");
    let t0 = Instant::now();
    let mut child = Command::new(bin())
        .args(args)
        .current_dir(dir)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("HOME", dir)
        .env("USDSTEREO_HOME", home)
        .env("USDSTEREO_PYTHON", python())
        .env("FAKE_PID_FILE", &pid_file)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed().as_secs_f64() > limit {
            let _ = Command::new("kill").args(["-KILL", "--", &format!("-{}", child.id())]).status();
            let _ = child.wait();
            panic!("usdstereo {args:?} with a fake bridge did not finish within {limit} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Outcome {
        code: status.code().unwrap_or(-1),
        stderr: reader.join().unwrap(),
        seconds: t0.elapsed().as_secs_f64(),
        fake_pid: std::fs::read_to_string(&pid_file).ok().and_then(|s| s.trim().parse().ok()),
    }
}

/// True while a process exists (a zombie counts: it was not reaped).
fn exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Runs `annotate good_rig.usda` with the fake; checks the refusal and
/// returns its line.
#[track_caller]
fn refused_with_fake(script: &str, extra: &[&str], limit: f64, expect: &[&str]) -> String {
    let dir = tempdir();
    let home = fake_home(dir.path(), script);
    let out = dir.path().join("out.usda");
    let stage = bad_stage("good_rig.usda");
    let mut args = vec!["annotate", stage.to_str().unwrap(), "-o", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = run_with_home(&home, dir.path(), &args, limit);
    assert_eq!(o.code, 2, "expected exit 2: {}", o.stderr);
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {}", o.stderr);
    assert!(lines[0].starts_with("usdstereo: error: the USD bridge "), "{}", lines[0]);
    for e in expect {
        assert!(lines[0].contains(e), "'{}' lacks '{e}'", lines[0]);
    }
    let pid = o.fake_pid.expect("the fake bridge ran");
    assert!(!exists(pid), "the fake bridge {pid} is still there after the tool exited");
    assert!(!out.exists(), "no layer is written");
    eprintln!("faults: {:.2} s: {}", o.seconds, lines[0]);
    lines[0].to_string()
}

#[test]
fn a_bridge_that_stops_answering_is_stopped_at_the_deadline() {
    let hang = "out = os.fdopen(1, 'wb')\nhello(out)\nsys.stdin.buffer.read(4)\nprint('fake bridge: opening a very slow stage', file=sys.stderr, flush=True)\ntime.sleep(3600)\n";
    let t0 = Instant::now();
    refused_with_fake(hang, &["--bridge-timeout", "2"], 60.0, &["did not answer within 2 s", "--bridge-timeout", "opening a very slow stage"]);
    assert!(t0.elapsed().as_secs_f64() < 30.0);
}

#[test]
fn text_on_the_protocol_output_is_named_with_the_stderr_tail() {
    let garbage = "print('fake bridge: about to warn', file=sys.stderr, flush=True)\nos.write(1, b'Warning: a library printed this\\nand more\\n')\ntime.sleep(3600)\n";
    // The default deadline (ten minutes) must not be what ends this run.
    let line = refused_with_fake(garbage, &[], 60.0, &["Warning: a library printed this", "about to warn"]);
    assert!(!line.contains("and more"), "{line}");
}

#[test]
fn a_bridge_dying_inside_a_message_is_named() {
    let dies = "out = os.fdopen(1, 'wb')\nhello(out)\nsys.stdin.buffer.read(4)\nout.write(b'USTB\\x01\\x00\\x00\\x00\\x40\\x00\\x00\\x00'); out.flush()\nprint('fake bridge: out of memory', file=sys.stderr, flush=True)\nos._exit(3)\n";
    refused_with_fake(dies, &[], 60.0, &["in the middle of a message", "exit code 3", "out of memory"]);
}

#[test]
fn a_bridge_dying_between_messages_is_named() {
    let dies = "out = os.fdopen(1, 'wb')\nhello(out)\nsys.stdin.buffer.read(4)\nprint('fake bridge: segfault in pxr', file=sys.stderr, flush=True)\nos.kill(os.getpid(), 9)\n";
    refused_with_fake(dies, &[], 60.0, &["stopped unexpectedly", "killed by signal 9", "segfault in pxr"]);
}

/// A malformed answer followed by a flood: the tool must not wait for the
/// bridge (blocked on a full pipe) to finish before it can exit.
#[test]
fn a_malformed_answer_while_the_bridge_keeps_writing_does_not_deadlock() {
    let flood = "import numpy as np\nout = os.fdopen(1, 'wb')\nhello(out)\nprotocol.receive(sys.stdin.buffer)\n\
                 print('fake bridge: flooding', file=sys.stderr, flush=True)\n\
                 protocol.send(out, {'type': 'stage_info', 'frames': [1.0]})\n\
                 protocol.send(out, {'type': 'rig', 'kind': 'bogus'})\n\
                 w = protocol.Writer()\n\
                 while True:\n    ref = w.blob(np.zeros(1 << 20, dtype=np.uint8), 'u8')\n    w.send(out, {'type': 'meshes', 'x': ref})\n";
    refused_with_fake(flood, &[], 60.0, &["sent something unexpected", "unknown rig kind", "flooding"]);
}

/// A bridge whose frame names a shared slot it never offered (PROTOCOL.md,
/// "Shared blobs": it offers 4) is stopped with one line naming the slot.
#[test]
fn a_shared_blob_in_a_slot_never_offered_is_refused() {
    let bad_slot = "import struct\nout = os.fdopen(1, 'wb')\nshared = protocol.SharedBlobs.offer()\n\
        protocol.send(out, {'type': 'hello', 'protocol': 1, 'usd_version': [0, 26, 11], 'schema_registered': True, 'shared_blobs': shared.hello()})\n\
        assert protocol.receive(sys.stdin.buffer)[0]['type'] == 'shared_blobs'\n\
        shared.accept()\nprotocol.send(out, {'type': 'done'})\nprotocol.receive(sys.stdin.buffer)\n\
        print('fake bridge: naming slot 9', file=sys.stderr, flush=True)\n\
        head = b'{\"type\":\"meshes\"}'\n\
        frame = protocol.MAGIC + struct.pack('<III', 1, len(head), 1) + head\n\
        frame += bytes(protocol._pad(len(frame))) + struct.pack('<QQ', 16 | protocol.SHARED_BIT, 9)\n\
        out.write(frame); out.flush()\ntime.sleep(3600)\n";
    refused_with_fake(bad_slot, &[], 60.0, &["a shared blob of 16 bytes in slot 9", "there are 4", "naming slot 9"]);
}

/// The real bridge, with C's printf and a raw write to file descriptor 1
/// before every message it sends: the protocol is on its own descriptor,
/// so the run succeeds, writes the same layer as a normal run, and the
/// noise shows up among the diagnostics.
#[test]
fn c_code_writing_to_fd_1_cannot_corrupt_the_protocol() {
    let noisy = format!(
        "import ctypes, runpy\nlibc = ctypes.CDLL(None)\n_send = protocol.Writer.send\n\
         def noisy_send(self, stream, header):\n    libc.printf(b'noise from C printf\\n'); libc.fflush(None)\n    os.write(1, b'raw noise on fd 1\\n')\n    _send(self, stream, header)\n\
         protocol.Writer.send = noisy_send\nrunpy.run_path({:?}, run_name='__main__')\n",
        root().join("python_bridge/start_bridge.py").to_string_lossy()
    );
    let dir = tempdir();
    let home = fake_home(dir.path(), &noisy);
    let stage = sample("street_offaxis.usda");
    let noisy_out = dir.path().join("noisy.usda");
    let o = run_with_home(&home, dir.path(), &["annotate", stage.to_str().unwrap(), "-o", noisy_out.to_str().unwrap(), "--verbose"], 120.0);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stderr.contains("noise from C printf"), "the C output reached the diagnostics: {}", o.stderr);
    assert!(o.stderr.contains("raw noise on fd 1"));
    let plain = dir.path().join("plain.usda");
    usdstereo(["annotate", stage.to_str().unwrap(), "-q", "-o", plain.to_str().unwrap()]).ok();
    let strip = |p: &Path| std::fs::read_to_string(p).unwrap().lines().filter(|l| !l.contains(".usda\"")).collect::<Vec<_>>().join("\n");
    assert_eq!(strip(&noisy_out), strip(&plain), "the layer written under noise differs");
}

/// A bridge whose answer has no frames at all (every array empty): review
/// and city once indexed the first rig of an empty list. Every command must
/// refuse it in one line.
#[test]
fn an_empty_frame_list_is_refused_by_every_command() {
    let empty = "import numpy as np\nout = os.fdopen(1, 'wb')\nhello(out)\n\
        while True:\n    m = protocol.receive(sys.stdin.buffer)\n    if m is None or m[0]['type'] == 'quit':\n        break\n    h = m[0]\n\
        \x20   if h['type'] == 'read_scene':\n\
        \x20       protocol.send(out, {'type': 'stage_info', 'stage': h['stage'], 'up_axis': 'Y', 'meters_per_unit': 0.01, 'start_time_code': 1, 'end_time_code': 1, 'time_codes_per_second': 24, 'frames_per_second': 24, 'frames': [], 'used_layers': []})\n\
        \x20       w = protocol.Writer()\n\
        \x20       f = lambda: w.blob(np.zeros(0), 'f64')\n\
        \x20       cam = {'path': '/Cam', 'projection': [], 'local_to_world': w.blob(np.zeros((0, 16)), 'f64'), 'focal_length': f(), 'horizontal_aperture': f(), 'vertical_aperture': f(), 'horizontal_aperture_offset': f(), 'vertical_aperture_offset': f(), 'near': f(), 'far': f()}\n\
        \x20       attrs = {'path': '/Cam', 'interaxial': f(), 'convergence_distance': f(), 'screen_width': None, 'max_positive_parallax': None, 'max_negative_parallax': None, 'convergence_mode': None, 'pivot': None}\n\
        \x20       w.send(out, {'type': 'rig', 'kind': 'api', 'camera': cam, 'attributes': attrs})\n\
        \x20       protocol.send(out, {'type': 'done', 'stats': {}})\n\
        \x20   else:\n\
        \x20       protocol.send(out, {'type': 'error', 'kind': 'request', 'message': 'fake bridge: not served'})\n";
    let dir = tempdir();
    let home = fake_home(dir.path(), empty);
    let stage = bad_stage("good_rig.usda");
    let st = stage.to_str().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let layer = dir.path().join("out.usda");
    let l = layer.to_str().unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["annotate", st, "-o", l],
        vec!["city", st, "-o", l],
        vec!["preview", st, "-o", o],
        vec!["report", st, "-o", o],
        vec!["check", st],
    ];
    for args in cases {
        let r = run_with_home(&home, dir.path(), &args, 60.0);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        let lines: Vec<&str> = r.stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: {}", r.stderr);
        assert!(lines[0].starts_with("usdstereo: error: ") && lines[0].contains("no frames"), "{args:?}: {}", lines[0]);
        assert!(!lines[0].contains("panicked"), "{}", lines[0]);
    }
}
