//! Supervision of the bridge process: whatever the Python side does (hangs,
//! prints to its protocol output, dies half-way through a message), the
//! tool gets a [`Failure`] within a deadline and the child is stopped.
//!
//! Requests are written by a writer thread and replies read by a reader
//! thread, so the tool itself never blocks on a pipe: a reply is awaited
//! with [`Supervised::reply_timeout`], a full pipe in either direction
//! cannot deadlock, and dropping closes stdin, waits [`EXIT_GRACE`] for
//! the bridge to end and then kills it. stderr is collected all along (the
//! last [`STDERR_KEPT`] bytes) so every failure can show its tail.

use std::io::{BufReader, BufWriter, Read};
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use super::protocol::{read_message_shared, write_message, Message, ProtocolError, SharedBlobs};

/// How long a bridge may take for one reply by default: the longest single
/// step is opening and composing the stage before its first reply. A 102 MB
/// `.usdc` set reads completely in about 2 s here (README), so a 10 GB stage
/// needs about 200 s; ten minutes leaves a threefold margin for slower disks
/// and busier machines. `--bridge-timeout` changes it.
pub const DEFAULT_REPLY_TIMEOUT: Duration = Duration::from_secs(600);

/// How long a bridge told to quit (or whose input was closed) may take to
/// exit before it is killed. A healthy one exits in milliseconds.
pub const EXIT_GRACE: Duration = Duration::from_secs(5);

/// After a broken frame, how long the child may take to exit by itself (it
/// died mid-message) before the tool kills it (it is alive and confused).
const BROKEN_FRAME_GRACE: Duration = Duration::from_millis(500);

/// How long to wait for the last of stderr once the child has exited (the
/// wait ends as soon as the pipe closes; a loaded machine needs the margin).
const STDERR_SETTLE: Duration = Duration::from_secs(2);

/// The bytes of stderr kept: enough to explain a crash.
pub const STDERR_KEPT: usize = 64 * 1024;

/// How much of non-protocol output is shown in the error.
const GARBAGE_SHOWN: u64 = 120;

/// How the bridge failed to answer, before the stderr tail is added.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    /// No reply within the deadline; the child was killed.
    Timeout { seconds: f64 },
    /// The output ended between messages; the child exited (`status`).
    Closed { status: String },
    /// The output ended inside a message; the child exited (`status`).
    MidMessage { status: String },
    /// The output is not the protocol (someone printed on it); the child
    /// was killed. `text` is the start of what arrived.
    Garbage { text: String },
    /// A malformed frame from a child still running; it was killed.
    Frame { what: String },
}

enum Reply {
    Frame(Result<Message, ProtocolError>),
    /// What followed a bad magic number (for the error message).
    Garbage(Vec<u8>),
}

/// stderr as collected by its reader thread.
#[derive(Default)]
struct StderrLog {
    text: Mutex<String>,
    closed: AtomicBool,
}

impl StderrLog {
    fn push(&self, bytes: &[u8]) {
        let mut s = self.text.lock().unwrap();
        s.push_str(&String::from_utf8_lossy(bytes));
        if s.len() > STDERR_KEPT {
            let cut = s.len() - STDERR_KEPT;
            let cut = (cut..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(cut);
            s.drain(..cut);
        }
    }

    /// Waits (at most `limit`) until the pipe is closed.
    fn settle(&self, limit: Duration) {
        let t0 = Instant::now();
        while !self.closed.load(Ordering::Acquire) && t0.elapsed() < limit {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// A running bridge child and the threads around its pipes.
pub struct Supervised {
    child: Child,
    requests: Option<Sender<Message>>,
    replies: Receiver<Reply>,
    stderr: Arc<StderrLog>,
    /// The bridge's shared slots once opened ([`Supervised::share_blobs`]):
    /// the reader thread copies blobs out of them.
    shared: Arc<OnceLock<SharedBlobs>>,
    pub reply_timeout: Duration,
    /// Set once the child has been stopped or has died: later calls fail
    /// at once with the same failure.
    gone: Option<Failure>,
}

/// Replies the reader thread may hold before the tool takes them: when the
/// tool is busy with one (detecting a mesh as it arrives), the bridge waits
/// on the pipe instead of the tool queueing its whole output in memory.
const REPLIES_AHEAD: usize = 2;

impl Supervised {
    /// Starts `command` with piped stdio and the threads that serve it.
    pub fn spawn(mut command: Command, reply_timeout: Duration) -> std::io::Result<Supervised> {
        let mut child = command.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn()?;
        let stderr = Arc::new(StderrLog::default());
        {
            let log = stderr.clone();
            let mut pipe = child.stderr.take().expect("piped stderr");
            std::thread::spawn(move || {
                let mut buf = [0u8; 8192];
                while let Ok(n) = pipe.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    log.push(&buf[..n]);
                }
                log.closed.store(true, Ordering::Release);
            });
        }
        let (requests, queue) = mpsc::channel::<Message>();
        let stdin = child.stdin.take().expect("piped stdin");
        std::thread::spawn(move || write_requests(stdin, queue));
        let (replies_tx, replies) = mpsc::sync_channel::<Reply>(REPLIES_AHEAD);
        let stdout = child.stdout.take().expect("piped stdout");
        let shared = Arc::new(OnceLock::new());
        let slots = shared.clone();
        std::thread::spawn(move || read_replies(stdout, replies_tx, &slots));
        Ok(Supervised { child, requests: Some(requests), replies, stderr, shared, reply_timeout, gone: None })
    }

    /// Gives the reader the bridge's shared slots, before the request that
    /// lets the bridge use them is sent (so no frame naming a slot is read
    /// without them).
    pub fn share_blobs(&self, blobs: SharedBlobs) {
        let _ = self.shared.set(blobs);
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The bridge's stderr so far (its last [`STDERR_KEPT`] bytes).
    pub fn diagnostics(&self) -> String {
        self.stderr.text.lock().unwrap().clone()
    }

    /// Queues a request; never blocks. A bridge that no longer reads shows
    /// up as a failure of the next [`Supervised::receive`].
    pub fn send(&mut self, msg: Message) -> Result<(), Failure> {
        if let Some(f) = &self.gone {
            return Err(f.clone());
        }
        match &self.requests {
            Some(q) if q.send(msg).is_ok() => Ok(()),
            _ => Err(self.closed()),
        }
    }

    /// The next reply, within the deadline.
    pub fn receive(&mut self) -> Result<Message, Failure> {
        if let Some(f) = &self.gone {
            return Err(f.clone());
        }
        let failure = match self.replies.recv_timeout(self.reply_timeout) {
            Ok(Reply::Frame(Ok(m))) => return Ok(m),
            Ok(Reply::Frame(Err(ProtocolError::Closed))) | Err(RecvTimeoutError::Disconnected) => self.closed(),
            Ok(Reply::Frame(Err(ProtocolError::BadMagic(magic)))) => {
                self.kill();
                let mut bytes = magic.to_vec();
                if let Ok(Reply::Garbage(rest)) = self.replies.recv_timeout(STDERR_SETTLE) {
                    bytes.extend(rest);
                }
                Failure::Garbage { text: first_line(&bytes) }
            }
            Ok(Reply::Frame(Err(e))) => match self.wait_for(BROKEN_FRAME_GRACE) {
                Some(status) => Failure::MidMessage { status: describe(status) },
                None => {
                    self.kill();
                    Failure::Frame { what: e.to_string() }
                }
            },
            Ok(Reply::Garbage(_)) => Failure::Frame { what: "unexpected bytes".into() },
            Err(RecvTimeoutError::Timeout) => {
                self.kill();
                Failure::Timeout { seconds: self.reply_timeout.as_secs_f64() }
            }
        };
        self.stderr.settle(STDERR_SETTLE);
        self.gone = Some(failure.clone());
        Err(failure)
    }

    /// Stops a child that is still running but no longer trusted (it sent
    /// a message the tool cannot use).
    pub fn stop(&mut self, what: &str) {
        if self.gone.is_none() {
            self.kill();
            self.stderr.settle(STDERR_SETTLE);
            self.gone = Some(Failure::Frame { what: what.into() });
        }
    }

    /// The output closed: the child is exiting, or is made to.
    fn closed(&mut self) -> Failure {
        let status = match self.wait_for(EXIT_GRACE) {
            Some(s) => s,
            None => self.kill(),
        };
        self.stderr.settle(STDERR_SETTLE);
        let f = Failure::Closed { status: describe(status) };
        self.gone = Some(f.clone());
        f
    }

    /// Waits at most `limit` for the child to exit.
    fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(s)) => return Some(s),
                Ok(None) if t0.elapsed() < limit => std::thread::sleep(Duration::from_millis(5)),
                _ => return None,
            }
        }
    }

    /// Kills the child and reaps it.
    fn kill(&mut self) -> ExitStatus {
        let _ = self.child.kill();
        self.child.wait().unwrap_or_else(|_| exited_unknown())
    }
}

impl Drop for Supervised {
    fn drop(&mut self) {
        if let Some(q) = self.requests.take() {
            if self.gone.is_none() {
                let _ = q.send(Message::new(serde_json::json!({"type": "quit"})));
            }
            // Dropping the queue ends the writer thread, which closes stdin.
        }
        if self.wait_for(EXIT_GRACE).is_none() {
            self.kill();
        }
    }
}

/// An exit status for a child whose status could not be read.
fn exited_unknown() -> ExitStatus {
    use std::os::unix::process::ExitStatusExt;
    ExitStatus::from_raw(0)
}

/// "exit code 3", "killed by signal 9".
fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "exit status unknown".into(),
    }
}

/// The first line of stray output, as text, shortened.
fn first_line(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let line = text.lines().next().unwrap_or("").trim();
    let mut out: String = line.chars().take(80).collect();
    if line.chars().count() > 80 {
        out.push('…');
    }
    out
}

fn write_requests(stdin: ChildStdin, queue: Receiver<Message>) {
    let mut w = BufWriter::with_capacity(1 << 20, stdin);
    for msg in queue {
        if write_message(&mut w, &msg).is_err() {
            return;
        }
    }
}

fn read_replies(stdout: ChildStdout, replies: SyncSender<Reply>, shared: &OnceLock<SharedBlobs>) {
    let mut r = BufReader::with_capacity(1 << 20, stdout);
    loop {
        match read_message_shared(&mut r, shared) {
            Ok(m) => {
                if replies.send(Reply::Frame(Ok(m))).is_err() {
                    return;
                }
            }
            Err(ProtocolError::BadMagic(magic)) => {
                let _ = replies.send(Reply::Frame(Err(ProtocolError::BadMagic(magic))));
                let mut rest = Vec::new();
                let _ = (&mut r).take(GARBAGE_SHOWN).read_to_end(&mut rest);
                let _ = replies.send(Reply::Garbage(rest));
                return;
            }
            Err(e) => {
                let _ = replies.send(Reply::Frame(Err(e)));
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, timeout: Duration) -> Supervised {
        let mut c = Command::new("/bin/sh");
        c.arg("-c").arg(script);
        Supervised::spawn(c, timeout).unwrap()
    }

    #[test]
    fn a_silent_child_times_out_and_is_killed() {
        let t0 = Instant::now();
        let mut s = sh("echo starting >&2; exec sleep 30", Duration::from_millis(300));
        assert_eq!(s.receive(), Err(Failure::Timeout { seconds: 0.3 }));
        assert!(t0.elapsed() < Duration::from_secs(5));
        assert!(s.diagnostics().contains("starting"));
        // Later calls fail at once, the same way.
        assert_eq!(s.send(Message::new(serde_json::json!({"type": "x"}))), Err(Failure::Timeout { seconds: 0.3 }));
    }

    #[test]
    fn text_on_the_output_is_garbage_with_its_first_line() {
        // The cause is printed before the garbage: the child is killed as
        // soon as the garbage is read, so anything it prints later may
        // never be printed at all.
        let mut s = sh("echo 'the cause' >&2; echo 'Warning: something printed'; exec sleep 30", Duration::from_secs(20));
        let t0 = Instant::now();
        assert_eq!(s.receive(), Err(Failure::Garbage { text: "Warning: something printed".into() }));
        assert!(t0.elapsed() < Duration::from_secs(5));
        assert!(s.diagnostics().contains("the cause"));
    }

    #[test]
    fn death_inside_a_message_names_the_exit_status() {
        // The magic and version of a frame, then exit 3.
        let mut s = sh("printf 'USTB\\001\\000\\000\\000\\100'; exit 3", Duration::from_secs(20));
        assert_eq!(s.receive(), Err(Failure::MidMessage { status: "exit code 3".into() }));
    }

    #[test]
    fn a_closed_output_between_messages_is_closed() {
        let mut s = sh("kill -9 $$", Duration::from_secs(20));
        assert_eq!(s.receive(), Err(Failure::Closed { status: "killed by signal 9".into() }));
    }

    #[test]
    fn drop_never_waits_for_a_child_that_ignores_its_input() {
        // A child that neither reads stdin nor exits, and fills its stdout.
        let s = sh("trap '' TERM; yes | head -c 10000000; exec sleep 30", Duration::from_secs(20));
        std::thread::sleep(Duration::from_millis(100));
        let t0 = Instant::now();
        drop(s);
        assert!(t0.elapsed() < EXIT_GRACE + Duration::from_secs(3), "{:?}", t0.elapsed());
    }
}
