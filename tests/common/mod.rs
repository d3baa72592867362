//! The bench every ROS interop test runs on: a real rclpy peer (ROS 2 Kilted, Fast DDS) and
//! the twin, each DDS process inside one loopback-only network namespace per test.
//!
//! - [`ensure_rclpy`] provisions the Python side with `scripts/provision_rclpy.sh` (once per
//!   test binary; the script itself is locked and a cheap no-op when ready). When that fails
//!   the test fails with the script's reason: `cargo test` is the whole suite, with `CI=true`
//!   or without. Only `SFF_TWIN_SKIP_PEERS=1`, set on purpose, skips such tests (loudly).
//! - [`Bench::new`] starts a holder process in a fresh network namespace whose only interface
//!   is `lo` (`unshare -n`, else `unshare -rn` in a user namespace), picks a ROS domain id
//!   unique to this process and test, and starts every process of the test in that namespace
//!   with `nsenter`. The test process itself never opens a DDS participant.
//! - Where no namespace can be made, it falls back to the unique domain id plus
//!   localhost-only discovery (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, which rclpy honours
//!   and which is passed to the twin as well) and says so on stderr.
//! - [`Proc`] owns one child: line-delimited JSON from its stdout through bounded waits, its
//!   stderr kept for failure messages. Dropping it interrupts, then kills, the child's whole
//!   process group and reaps it; every child also runs under `timeout`, so nothing outlives a
//!   test binary killed from outside.

#![allow(
    dead_code,
    reason = "each test binary uses a different part of the shared bench"
)]

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread;
use std::time::{Duration, Instant};

use serde_json::Value;

/// Longest life of any spawned process [s]: `timeout` ends it even if the test binary is
/// killed before its guards run. 10 min; 11 h with `SFF_TWIN_LONG=1`, whose long runs last
/// up to 10 h.
fn process_lifetime_s() -> u32 {
    if std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1") {
        11 * 3600
    } else {
        600
    }
}
/// How long an interrupted child gets to shut down (and remove its shared memory) before it is
/// killed.
const GRACE: Duration = Duration::from_secs(3);
/// How much of a child's stderr is kept for failure messages [bytes].
const STDERR_KEEP: usize = 64 * 1024;

/// The provisioned rclpy: the interpreter and the environment every peer runs with.
#[derive(Debug, Clone)]
pub(crate) struct Rclpy {
    /// The venv's Python interpreter.
    pub(crate) python: PathBuf,
    /// `KEY=VALUE` pairs from the provisioning env file.
    pub(crate) env: Vec<(String, String)>,
}

/// The directory the provisioning script fills: `<target>/rclpy`.
fn rclpy_dir() -> PathBuf {
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent().unwrap_or(tmp).join("rclpy")
}

fn repo_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

fn provision() -> Result<Rclpy, String> {
    let dir = rclpy_dir();
    let script = repo_dir().join("scripts/provision_rclpy.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(&dir)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {}: {e}", script.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{} {} failed ({}):\n{}",
            script.display(),
            dir.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let env_file = dir.join("env");
    let text = std::fs::read_to_string(&env_file)
        .map_err(|e| format!("cannot read {}: {e}", env_file.display()))?;
    let env: Vec<(String, String)> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect();
    let python = env
        .iter()
        .find(|(k, _)| k == "SFF_RCLPY_PYTHON")
        .map(|(_, v)| PathBuf::from(v))
        .ok_or_else(|| format!("{} names no SFF_RCLPY_PYTHON", env_file.display()))?;
    Ok(Rclpy { python, env })
}

/// Whether the tests that need the provisioned Python were asked to skip themselves
/// (`SFF_TWIN_SKIP_PEERS=1`; never under `CI=true`).
fn peers_skipped_on_purpose() -> bool {
    std::env::var("SFF_TWIN_SKIP_PEERS").is_ok_and(|v| v == "1") && !under_ci()
}

/// Provisions rclpy if needed and returns it.
///
/// With `SFF_TWIN_SKIP_PEERS=1` (and not under `CI=true`) it provisions nothing, prints a
/// loud message and returns `None`, and the caller returns early (the test is skipped).
/// Otherwise a failure to provision panics with the script's reason: a suite that could not
/// bring up its peer has not passed.
pub(crate) fn ensure_rclpy() -> Option<Rclpy> {
    static RCLPY: OnceLock<Result<Rclpy, String>> = OnceLock::new();
    if peers_skipped_on_purpose() {
        eprintln!(
            "\n########## SKIPPED: SFF_TWIN_SKIP_PEERS=1 ##########\n\
             this test needs the provisioned Python peer (scripts/provision_rclpy.sh)\n\
             ###################################################\n"
        );
        return None;
    }
    match RCLPY.get_or_init(provision) {
        Ok(r) => Some(r.clone()),
        Err(e) => panic!(
            "the Python peer could not be provisioned:\n{e}\n\
             (fix the cause above, or set SFF_TWIN_SKIP_PEERS=1 to run the suite without the \
             tests that need it)"
        ),
    }
}

/// A ROS domain id unique to this process and call: within 1..=101 or 215..=232, the ids
/// whose Fast DDS and RustDDS ports stay clear of the ephemeral range.
pub(crate) fn unique_domain_id() -> u32 {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    const SLOTS: u32 = 101 + 18;
    let k = (std::process::id()
        .wrapping_mul(37)
        .wrapping_add(COUNTER.fetch_add(1, Ordering::Relaxed)))
        % SLOTS;
    if k < 101 { k + 1 } else { 215 + (k - 101) }
}

/// How the processes of one test are kept off the network.
#[derive(Debug)]
enum Isolation {
    /// A loopback-only network namespace held open by `holder`; `user` when it lives in an
    /// unprivileged user namespace (`unshare -rn`).
    Namespace { holder: Child, user: bool },
    /// No namespace could be made: unique domain id and localhost-only discovery.
    LocalhostOnly,
}

/// The isolated environment of one test: a network namespace (or the fallback) and a domain id.
#[derive(Debug)]
pub(crate) struct Bench {
    rclpy: Rclpy,
    domain_id: u32,
    isolation: Isolation,
    /// Held for the bench's lifetime: the interop tests of one test binary run one at a time,
    /// so timing tests (rates, latencies) never share the two cores with another node.
    _serial: std::sync::MutexGuard<'static, ()>,
}

/// Serialises the benches of one test binary (see [`Bench::_serial`]).
static BENCH_SERIAL: Mutex<()> = Mutex::new(());

fn start_holder(user: bool) -> Result<(Child, bool), String> {
    let mut cmd = Command::new("unshare");
    if user {
        cmd.arg("-r");
    }
    cmd.args(["-n", "--", "sh", "-c"])
        .arg(format!(
            "ip link set lo up && echo up && exec sleep {}",
            process_lifetime_s()
        ))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot run unshare: {e}"))?;
    let mut line = String::new();
    let read = child
        .stdout
        .take()
        .map(|s| BufReader::new(s).read_line(&mut line));
    if matches!(read, Some(Ok(_))) && line.trim() == "up" {
        return Ok((child, user));
    }
    let _ = child.kill();
    let _ = child.wait();
    let mut err = String::new();
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    Err(format!(
        "unshare{} -n: {}",
        if user { " -r" } else { "" },
        err.trim()
    ))
}

impl Bench {
    /// Makes the isolated environment for one test (see the module docs).
    ///
    /// `SFF_TWIN_BENCH_ISOLATION=userns` or `=localhost` forces the second or the last way
    /// (to exercise them where root could do better; run the localhost fallback only inside
    /// a namespace of your own).
    pub(crate) fn new(rclpy: Rclpy) -> Bench {
        // A test that panicked while holding the lock has already been reported; go on.
        let serial = BENCH_SERIAL
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let domain_id = unique_domain_id();
        let forced = std::env::var("SFF_TWIN_BENCH_ISOLATION").unwrap_or_default();
        let root_attempt = match forced.as_str() {
            "userns" | "localhost" => Err(format!("unshare -n: not tried ({forced} forced)")),
            _ => start_holder(false),
        };
        let isolation = match root_attempt.or_else(|root_err| {
            if forced == "localhost" {
                Err((
                    root_err,
                    "unshare -r -n: not tried (localhost forced)".to_owned(),
                ))
            } else {
                start_holder(true).map_err(|user_err| (root_err, user_err))
            }
        }) {
            Ok((holder, user)) => Isolation::Namespace { holder, user },
            Err((root_err, user_err)) => {
                eprintln!(
                    "\n########## NO NETWORK NAMESPACE ##########\n\
                         {root_err}\n{user_err}\n\
                         falling back to ROS_DOMAIN_ID={domain_id} with \
                         ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST\n\
                         ##########################################\n"
                );
                Isolation::LocalhostOnly
            }
        };
        Bench {
            rclpy,
            domain_id,
            isolation,
            _serial: serial,
        }
    }

    /// The ROS domain id every process of this test uses.
    pub(crate) fn domain_id(&self) -> u32 {
        self.domain_id
    }

    /// Whether the processes run in a loopback-only network namespace (else: the fallback).
    pub(crate) fn in_namespace(&self) -> bool {
        matches!(self.isolation, Isolation::Namespace { .. })
    }

    /// Starts `program args` inside the test's namespace with the rclpy environment, this
    /// test's `ROS_DOMAIN_ID`, and `extra_env`.
    pub(crate) fn spawn(
        &self,
        label: &str,
        program: &Path,
        args: &[&str],
        extra_env: &[(&str, &str)],
    ) -> Proc {
        Proc::start(label, self.command(program, args, extra_env), false)
    }

    /// The command that runs `program args` as [`Bench::spawn`] does.
    fn command(&self, program: &Path, args: &[&str], extra_env: &[(&str, &str)]) -> Command {
        let mut cmd;
        match &self.isolation {
            Isolation::Namespace { holder, user } => {
                cmd = Command::new("nsenter");
                let pid = holder.id();
                if *user {
                    // Joining a user namespace needs the target form with the caller's own
                    // credentials kept (setgroups is refused there).
                    cmd.args(["-t", &pid.to_string(), "-U", "-n", "--preserve-credentials"]);
                } else {
                    cmd.arg(format!("--net=/proc/{pid}/ns/net"));
                }
                cmd.arg("--");
                cmd.arg("timeout");
            }
            Isolation::LocalhostOnly => cmd = Command::new("timeout"),
        }
        cmd.args(["-s", "TERM", "-k", "5"])
            .arg(process_lifetime_s().to_string())
            .arg(program)
            .args(args);
        cmd.env_clear();
        for key in [
            "PATH",
            "HOME",
            "LANG",
            "RUST_LOG",
            "RUST_BACKTRACE",
            "TMPDIR",
        ] {
            if let Ok(v) = std::env::var(key) {
                cmd.env(key, v);
            }
        }
        for (k, v) in &self.rclpy.env {
            cmd.env(k, v);
        }
        cmd.env("ROS_DOMAIN_ID", self.domain_id.to_string());
        if !self.in_namespace() {
            cmd.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
        }
        for (k, v) in extra_env {
            cmd.env(k, v);
        }
        cmd
    }

    /// Starts the Python peer `tests/peers/<script>` with `args`.
    pub(crate) fn peer(&self, script: &str, args: &[&str]) -> Proc {
        self.peer_env(script, args, &[])
    }

    /// Starts the Python peer `tests/peers/<script>` with `args` and `extra_env`.
    pub(crate) fn peer_env(&self, script: &str, args: &[&str], extra_env: &[(&str, &str)]) -> Proc {
        Proc::start(script, self.peer_command(script, args, extra_env), false)
    }

    /// As [`Bench::peer`], with its stdin a pipe that [`Proc::send_line`] writes to.
    pub(crate) fn peer_with_input(&self, script: &str, args: &[&str]) -> Proc {
        Proc::start(script, self.peer_command(script, args, &[]), true)
    }

    fn peer_command(&self, script: &str, args: &[&str], extra_env: &[(&str, &str)]) -> Command {
        let path = repo_dir().join("tests/peers").join(script);
        let path = path.to_string_lossy().into_owned();
        let mut all = vec!["-u", path.as_str()];
        all.extend_from_slice(args);
        self.command(&self.rclpy.python.clone(), &all, extra_env)
    }

    /// Starts the Python peer `tests/peers/<script>` under `SCHED_FIFO` priority 40 when
    /// this process may grant it (root), so that its own scheduling noise stays out of what it
    /// measures; as a plain [`Bench::peer`] otherwise.
    pub(crate) fn peer_realtime(&self, script: &str, args: &[&str]) -> Proc {
        if !is_root() {
            eprintln!("{script}: not root, measuring at normal priority");
            return self.peer(script, args);
        }
        let path = repo_dir().join("tests/peers").join(script);
        let path = path.to_string_lossy().into_owned();
        let python = self.rclpy.python.to_string_lossy().into_owned();
        let mut all = vec!["-f", "40", python.as_str(), "-u", path.as_str()];
        all.extend_from_slice(args);
        self.spawn(script, Path::new("chrt"), &all, &[])
    }

    /// Starts the twin (`bin` is `env!("CARGO_BIN_EXE_sff_twin")` of the calling test) as
    /// `sff_twin run <args> --domain-id <this test's id>` (`args` may start with `run`).
    pub(crate) fn node(&self, bin: &str, args: &[&str]) -> Proc {
        let args = args.strip_prefix(&["run"]).unwrap_or(args);
        self.twin_command(bin, "run", args)
    }

    /// Starts `sff_twin <command> <args> --domain-id <this test's id>` (`bin` as for
    /// [`Bench::node`]), e.g. the `hz` and `drive` tools; labelled `sff_twin <command>`.
    pub(crate) fn twin_command(&self, bin: &str, command: &str, args: &[&str]) -> Proc {
        let domain = self.domain_id.to_string();
        let mut all: Vec<&str> = vec![command];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--domain-id", &domain]);
        let label = if command == "run" {
            "sff_twin".to_string()
        } else {
            format!("sff_twin {command}")
        };
        self.spawn(&label, Path::new(bin), &all, &[])
    }

    /// Runs `program base case` in this bench for each `(case, words)`: it must exit with
    /// status 2 and write one line to stderr that contains every word (the field, the allowed
    /// range, the value).
    pub(crate) fn assert_refusals(
        &self,
        label: &str,
        program: &Path,
        base: &[&str],
        cases: &[(&[&str], &[&str])],
    ) {
        for (args, words) in cases {
            let mut all = base.to_vec();
            all.extend_from_slice(args);
            let mut p = self.spawn(label, program, &all, &[]);
            let status = p.wait_exit(secs(10.0));
            let err = p.stderr_text();
            let line = err.trim_end();
            assert_eq!(status.code(), Some(2), "{args:?}: {err}");
            assert_eq!(
                line.lines().count(),
                1,
                "{args:?}: one line expected: {err:?}"
            );
            for w in *words {
                assert!(line.contains(w), "{args:?}: `{w}` missing in {line:?}");
            }
        }
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        if let Isolation::Namespace { holder, .. } = &mut self.isolation {
            let _ = holder.kill();
            let _ = holder.wait();
        }
    }
}

/// One spawned process: its stdout as lines, its stderr kept for failure messages.
#[derive(Debug)]
pub(crate) struct Proc {
    label: String,
    child: Child,
    lines: Receiver<String>,
    stderr: Arc<Mutex<VecDeque<u8>>>,
    status: Option<ExitStatus>,
    /// The write end of its stdin, when started with one.
    input: Option<ChildStdin>,
}

fn pump_stdout(out: ChildStdout, tx: mpsc::Sender<String>) {
    for line in BufReader::new(out).lines() {
        match line {
            Ok(l) => {
                if tx.send(l).is_err() {
                    return;
                }
            }
            Err(_) => return,
        }
    }
}

impl Proc {
    fn start(label: &str, mut cmd: Command, input: bool) -> Proc {
        cmd.stdin(if input { Stdio::piped() } else { Stdio::null() })
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {label} ({cmd:?}): {e}"));
        let (tx, lines) = mpsc::channel();
        let out = child.stdout.take().expect("stdout is piped");
        thread::spawn(move || pump_stdout(out, tx));
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let mut err = child.stderr.take().expect("stderr is piped");
        let keep = Arc::clone(&stderr);
        thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                let mut k = keep.lock().unwrap_or_else(|p| p.into_inner());
                k.extend(&buf[..n]);
                let excess = k.len().saturating_sub(STDERR_KEEP);
                k.drain(..excess);
            }
        });
        let input = child.stdin.take();
        Proc {
            label: label.to_owned(),
            child,
            lines,
            stderr,
            status: None,
            input,
        }
    }

    /// Writes `line` and a newline to the process's stdin (started with one, e.g. by
    /// [`Bench::peer_with_input`]).
    pub(crate) fn send_line(&mut self, line: &str) {
        let Some(input) = self.input.as_mut() else {
            self.fail("was started without stdin");
        };
        if let Err(e) = writeln!(input, "{line}").and_then(|()| input.flush()) {
            self.fail(&format!("cannot write {line:?} to its stdin: {e}"));
        }
    }

    /// Closes its stdin (end of input).
    pub(crate) fn close_input(&mut self) {
        self.input = None;
    }

    /// The label given at start (the script or program name).
    pub(crate) fn label(&self) -> &str {
        &self.label
    }

    /// The process id (of its `timeout` wrapper, which leads its process group).
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// What the process wrote on stderr so far (the last 64 KiB).
    pub(crate) fn stderr_text(&self) -> String {
        let k = self.stderr.lock().unwrap_or_else(|p| p.into_inner());
        let (a, b) = k.as_slices();
        let mut v = a.to_vec();
        v.extend_from_slice(b);
        String::from_utf8_lossy(&v).into_owned()
    }

    fn context(&self) -> String {
        format!(
            "--- stderr of {} (pid {}) ---\n{}\n--- end ---",
            self.label,
            self.pid(),
            self.stderr_text()
        )
    }

    /// Panics with `msg` and this process's stderr.
    pub(crate) fn fail(&self, msg: &str) -> ! {
        panic!("{}: {msg}\n{}", self.label, self.context())
    }

    /// The next stdout line, or `None` after `timeout` or at the end of the output.
    pub(crate) fn next_line(&mut self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// The next JSON line; panics (with stderr) on timeout, end of output, a non-JSON line or
    /// an `error` event from a peer.
    pub(crate) fn next_json(&mut self, timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(line) = self.next_line(left) else {
                let state = match self.child.try_wait() {
                    Ok(Some(s)) => format!("exited with {s}"),
                    _ => "still running".to_owned(),
                };
                self.fail(&format!(
                    "no JSON line within {timeout:?} (process {state})"
                ));
            };
            if line.trim().is_empty() {
                continue;
            }
            let v: Value = serde_json::from_str(&line)
                .unwrap_or_else(|e| self.fail(&format!("not a JSON line ({e}): {line}")));
            if v["event"] == "error" {
                self.fail(&format!("peer reported an error: {}", v["reason"]));
            }
            return v;
        }
    }

    /// Reads JSON lines until one has `"event": event` and returns it; panics after `timeout`.
    pub(crate) fn expect_event(&mut self, event: &str, timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.fail(&format!("no \"{event}\" event within {timeout:?}"));
            }
            let v = self.next_json(left);
            if v["event"] == event {
                return v;
            }
        }
    }

    /// Collects every JSON line until an `"event": until` line (included) or the end of the
    /// output; panics after `timeout`.
    pub(crate) fn collect_until(&mut self, until: &str, timeout: Duration) -> Vec<Value> {
        let deadline = Instant::now() + timeout;
        let mut all = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.fail(&format!(
                    "no \"{until}\" event within {timeout:?} ({} lines so far)",
                    all.len()
                ));
            }
            let v = self.next_json(left);
            let last = v["event"] == until;
            all.push(v);
            if last {
                return all;
            }
        }
    }

    /// Whether the process is still running.
    pub(crate) fn is_running(&mut self) -> bool {
        if self.status.is_some() {
            return false;
        }
        match self.child.try_wait() {
            Ok(Some(s)) => {
                self.status = Some(s);
                false
            }
            Ok(None) => true,
            Err(_) => false,
        }
    }

    /// Waits for the process to exit by itself; panics after `timeout`.
    pub(crate) fn wait_exit(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        while self.is_running() {
            if Instant::now() > deadline {
                self.fail(&format!("did not exit within {timeout:?}"));
            }
            thread::sleep(Duration::from_millis(10));
        }
        self.status.expect("is_running recorded the status")
    }

    /// Waits for a clean exit (status 0); panics otherwise.
    pub(crate) fn expect_success(&mut self, timeout: Duration) {
        let status = self.wait_exit(timeout);
        if !status.success() {
            self.fail(&format!("exited with {status}"));
        }
    }

    /// Sends `signal` to the child (`group`: to its whole process group, which `timeout`
    /// leads).
    fn signal(&self, signal: i32, group: bool) {
        let Ok(pid) = libc::pid_t::try_from(self.pid()) else {
            return;
        };
        let target = if group { -pid } else { pid };
        // SAFETY: kill(2) only sends a signal; the pid is our own unreaped child (or the
        // process group it leads), so it cannot name an unrelated process.
        unsafe {
            libc::kill(target, signal);
        }
    }

    /// Interrupts the process (SIGINT, so ROS shuts down cleanly), kills its process group
    /// after a grace period, and reaps it. Returns its exit status.
    pub(crate) fn stop(&mut self) -> Option<ExitStatus> {
        if self.is_running() {
            self.signal(libc::SIGINT, false);
            let deadline = Instant::now() + GRACE;
            while self.is_running() && Instant::now() < deadline {
                thread::sleep(Duration::from_millis(10));
            }
        }
        // The wrapper may be gone while what it ran is not: clear the whole group.
        self.signal(libc::SIGKILL, true);
        if self.status.is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
        self.status
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop();
        if thread::panicking() {
            eprintln!("{}", self.context());
        }
    }
}

/// Runs the twin's command line as a plain subprocess (no DDS, no namespace needed) and
/// returns its stdout; panics with its stderr when it fails.
pub(crate) fn run_cli(bin: &str, args: &[&str]) -> String {
    let out = Command::new(bin)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {bin}: {e}"));
    assert!(
        out.status.success(),
        "{bin} {} failed ({}):\n{}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("the CLI prints UTF-8")
}

/// Whether this process runs as root and no weaker isolation is forced (then `unshare -n`
/// must work and no fallback may be used).
pub(crate) fn namespace_required() -> bool {
    std::env::var_os("SFF_TWIN_BENCH_ISOLATION").is_none() && is_root()
}

/// Whether this process runs as root (effective uid 0).
pub(crate) fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status").is_ok_and(|s| {
        s.lines()
            .find(|l| l.starts_with("Uid:"))
            .and_then(|l| l.split_whitespace().nth(2))
            == Some("0")
    })
}

/// A `Duration` from seconds.
pub(crate) fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

/// The JSON list `v` as numbers; panics naming `what` on anything else.
pub(crate) fn floats(v: &Value, what: &str) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what} is not a list: {v}"))
        .iter()
        .map(|x| {
            x.as_f64()
                .unwrap_or_else(|| panic!("{what}: {x} is not a number"))
        })
        .collect()
}
