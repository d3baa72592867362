//! What a `--record` file survives, with the `mcap` Python readers (the ones `ros2 bag`'s and
//! Foxglove's tools build on) as the judge:
//!
//! - SIGKILL, at 200 Hz and at 1 kHz (one rate after the other): ten twins per rate record
//!   side by side and each is killed at its own seeded random time between 2 s and 30 s. The file each leaves must
//!   yield, to the stream reader, messages up to at most `record.chunk_s` + 0.2 s before the
//!   kill; `sff_twin recover` must make of it a complete file with exactly the messages the
//!   stream reader saw, whose summary the indexed reader accepts.
//! - A full disk: a 300 kB tmpfs in a mount namespace of the test's own. The twin keeps its
//!   200 Hz at an rclpy subscriber (within 2 % over 10 s after the disk filled), `/diagnostics`
//!   warns under the `recording` key with the OS error, and the file ends at its last
//!   complete chunk.
//! - A reused name: refused with exit status 2 and the file untouched; `--record-overwrite`
//!   replaces it.
//!
//! The kill instant is placed on the twin's simulation clock with its `/diagnostics`
//! messages (1 Hz, each carrying `sim_time_s`), received by a peer that notes each one's
//! arrival on the monotonic clock the test also reads: at 1× real time the simulation time
//! at the kill is the wall time of the kill less the offset between the two clocks, and the
//! kill times count from the wall time at which the twin's simulation time was 0.

mod common;
mod node_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Bench, Proc, Rclpy, ensure_rclpy, is_root, secs};
use node_support::*;
use serde_json::Value;

/// `record.chunk_s` (the default).
const CHUNK_S: f64 = 1.0;
/// What the bound allows beyond one chunk: the queue, the scheduling of the writer thread,
/// the placing of the kill on the simulation clock.
const SLACK_S: f64 = 0.2;
/// Twins, and kills, per rate.
const TRIALS: usize = 10;

fn scratch_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("recording_crash")
        .join(format!("{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// The monotonic clock Python's `time.monotonic()` reads \[s\].
fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// `read_mcap.py --mode MODE file` (a plain subprocess: reading a file needs no DDS).
fn read_mcap(rclpy: &Rclpy, file: &Path, mode: &str) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/read_mcap.py");
    let out = Command::new(&rclpy.python)
        .arg(&script)
        .arg(file)
        .args(["--mode", mode])
        .envs(rclpy.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .output()
        .expect("run the MCAP reader");
    assert!(
        out.status.success(),
        "read_mcap.py {mode} {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON line")
}

/// `sff_twin recover input output --json`.
fn recover(input: &Path, output: &Path) -> Value {
    let out = Command::new(TWIN)
        .arg("recover")
        .arg(input)
        .arg(output)
        .arg("--json")
        .output()
        .expect("run sff_twin recover");
    assert!(
        out.status.success(),
        "sff_twin recover {}: {}",
        input.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the recovery report")
}

/// A small seeded generator (xorshift64*), so that the kill times are the same every run.
struct Seeded(u64);

impl Seeded {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        lo + (hi - lo) * (x as f64 / (1_u64 << 53) as f64)
    }
}

/// The `diag` events `watch` has written so far, and the last `graph` event in `graph`.
fn drain_diag(watch: &mut Proc, into: &mut Vec<Value>, graph: &mut Value) {
    while let Some(line) = watch.next_line(Duration::from_millis(1)) {
        if let Ok(v) = serde_json::from_str::<Value>(&line) {
            if v["event"] == "diag" {
                into.push(v);
            } else if v["event"] == "graph" {
                *graph = v;
            }
        }
    }
}

/// The two kill runs take turns: each already puts ten twins with SCHED_FIFO loops on the
/// two cores, and what it measures is the recording, not discovery under twenty.
static KILL_RUNS: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Trial {
    ns: String,
    /// The twin's fully qualified node name, its `/diagnostics` hardware id.
    node: String,
    file: PathBuf,
    kill_after_s: f64,
    twin: Proc,
    pid: u32,
    /// When its simulation time was 0 (monotonic clock) \[s\].
    started: f64,
    killed: Option<f64>,
}

/// Ten twins at `rate_hz` record at once; each is killed at its seeded time; each file is
/// judged and recovered.
fn kill_trials(rate_hz: u32, seed: u64) {
    let Some(rclpy) = ensure_rclpy() else { return };
    let _turn = KILL_RUNS.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir(&format!("kill_{rate_hz}"));
    let bench = Bench::new(rclpy.clone());
    // Under SCHED_FIFO (as root), so that it notes each arrival when it happens.
    let mut watch = bench.peer_realtime("diag_watch.py", &["--max-seconds", "150"]);
    watch.expect_event("ready", secs(30.0));
    let mut rng = Seeded(seed);
    let rate = format!("sim.publish_rate_hz:={rate_hz}");
    let mut trials: Vec<Trial> = (0..TRIALS)
        .map(|k| {
            let ns = format!("/t{k}");
            let file = dir.join(format!("t{k}.mcap"));
            let f = file.to_string_lossy().into_owned();
            let twin = start_twin(&bench, &["--namespace", &ns, "--record", &f, "-p", &rate]);
            let pid = twin_pid(&twin);
            Trial {
                node: format!("{ns}/sff_twin"),
                ns,
                file,
                kill_after_s: rng.uniform(2.0, 30.0),
                twin,
                pid,
                started: f64::INFINITY,
                killed: None,
            }
        })
        .collect();
    // The recording's clock starts with the twin's loop: each kill time counts from the wall
    // time at which that twin's simulation time was 0, known from its first reports.
    let mut diags = Vec::new();
    let mut graph = Value::Null;
    let deadline = monotonic_s() + 90.0;
    while trials.iter().any(|t| t.killed.is_none()) {
        drain_diag(&mut watch, &mut diags, &mut graph);
        for t in trials.iter_mut().filter(|t| t.killed.is_none()) {
            let offset = diags
                .iter()
                .filter(|d| d["hw"] == t.node)
                .map(|d| num(&d["t"]) - num(&d["sim"]))
                .fold(f64::INFINITY, f64::min);
            if offset.is_finite() {
                t.started = t.started.min(offset);
            }
            if monotonic_s() < t.started + t.kill_after_s {
                continue;
            }
            if !t.twin.is_running() {
                t.twin.fail("exited before its kill");
            }
            let pid = libc::pid_t::try_from(t.pid).expect("pid");
            // SAFETY: kill(2) only sends a signal, to the twin this test started.
            unsafe {
                libc::kill(pid, libc::SIGKILL);
            }
            t.killed = Some(monotonic_s());
        }
        if monotonic_s() >= deadline {
            let unheard: Vec<&str> = trials
                .iter()
                .filter(|t| !t.started.is_finite())
                .map(|t| t.ns.as_str())
                .collect();
            panic!(
                "the kills took over 90 s; never heard from {unheard:?}; the watcher's last \
                 view of the /diagnostics publishers: {graph}"
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(secs(0.5));
    drain_diag(&mut watch, &mut diags, &mut graph);
    drop(watch);

    eprintln!(
        "{rate_hz} Hz: trial, killed after [s], sim time at the kill [s], last joint_states \
         in the file [s], lost [s], messages (stream reader), recovered"
    );
    let mut worst = 0.0_f64;
    for t in &mut trials {
        let _ = t.twin.wait_exit(secs(10.0));
        let killed = t.killed.expect("killed");
        // The twin's simulation time at the kill: the wall time of the kill less the offset
        // between the wall clock and its simulation clock. Each report arrives some delay
        // after its `sim_time_s` was read, so the least offset among its last five reports
        // is the best (it can only overstate the simulation time at the kill).
        let reports: Vec<&Value> = diags
            .iter()
            .filter(|d| d["hw"] == t.node && num(&d["t"]) < killed)
            .collect();
        assert!(
            !reports.is_empty(),
            "{}: no /diagnostics before the kill",
            t.ns
        );
        let offset = reports[reports.len().saturating_sub(5)..]
            .iter()
            .map(|d| num(&d["t"]) - num(&d["sim"]))
            .fold(f64::INFINITY, f64::min);
        let sim_at_kill = killed - offset;
        let stream = read_mcap(&rclpy, &t.file, "stream");
        assert_ne!(
            stream["end"], "footer",
            "{}: killed, not finished: {stream}",
            t.ns
        );
        let topic = format!("{}/joint_states", t.ns);
        let js = &stream["channels"][&topic];
        assert!(
            js["count"].as_u64().is_some_and(|n| n > 0),
            "{}: killed after {:.2} s, no joint_states readable: {stream}",
            t.ns,
            t.kill_after_s
        );
        let last_s = num(&js["last_ns"]) * 1e-9;
        let lost = sim_at_kill - last_s;
        worst = worst.max(lost);
        assert!(
            lost <= CHUNK_S + SLACK_S,
            "{}: killed at {sim_at_kill:.3} s of simulation time, the file readable only up to \
             {last_s:.3} s ({lost:.3} s lost; allowed {CHUNK_S} + {SLACK_S})",
            t.ns
        );
        assert!(
            lost > -0.05,
            "{}: a stamp {last_s} s after the kill at {sim_at_kill} s",
            t.ns
        );
        // Every stream's last message is as recent (they share the chunks).
        assert!(
            (num(&stream["channels"][format!("{}/tip_deflection", t.ns)]["last_ns"]) * 1e-9
                - last_s)
                .abs()
                < 1e-9,
            "{stream}"
        );

        let out = t.file.with_extension("recovered.mcap");
        let r = recover(&t.file, &out);
        assert_eq!(r["messages"], stream["messages"], "{}: {r}", t.ns);
        assert_eq!(r["input_was_complete"], false, "{r}");
        let indexed = read_mcap(&rclpy, &out, "indexed");
        assert_eq!(indexed["has_summary"], true, "{indexed}");
        assert_eq!(indexed["messages"], stream["messages"], "{indexed}");
        assert_eq!(indexed["summary_messages"], stream["messages"], "{indexed}");
        assert_eq!(
            indexed["chunk_indexes"], indexed["summary_chunks"],
            "{indexed}"
        );
        for (topic, c) in stream["channels"].as_object().expect("channels") {
            assert_eq!(indexed["channels"][topic]["count"], c["count"], "{topic}");
            assert_eq!(indexed["summary_counts"][topic], c["count"], "{topic}");
            assert_eq!(
                indexed["channels"][topic]["last_ns"], c["last_ns"],
                "{topic}"
            );
        }
        let again = read_mcap(&rclpy, &out, "stream");
        assert_eq!(again["end"], "footer", "{again}");
        assert_eq!(again["messages"], stream["messages"], "{again}");
        eprintln!(
            "{rate_hz} Hz: {}, {:.2}, {sim_at_kill:.3}, {last_s:.3}, {lost:.3}, {}, {}",
            t.ns, t.kill_after_s, stream["messages"], r["messages"]
        );
    }
    eprintln!("{rate_hz} Hz: worst loss {worst:.3} s of simulation time over {TRIALS} kills");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigkill_at_200_hz_loses_at_most_one_chunk() {
    kill_trials(200, 0x5FF7_0200);
}

#[test]
fn sigkill_at_1_khz_loses_at_most_one_chunk() {
    kill_trials(1000, 0x5FF7_1000);
}

/// A 300 kB tmpfs mounted in a mount namespace of its own, held by a sleeping process;
/// unmounted when that process ends.
struct SmallDisk {
    holder: std::process::Child,
    dir: PathBuf,
}

impl SmallDisk {
    fn new(dir: &Path) -> Option<SmallDisk> {
        let mut holder = Command::new("unshare")
            .args(["-m", "--propagation", "private", "--", "sh", "-c"])
            .arg(format!(
                "mount -t tmpfs -o size=300k sff_twin_full '{}' && echo up && exec sleep 300",
                dir.display()
            ))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .ok()?;
        let mut line = String::new();
        let out = holder.stdout.take()?;
        let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(out), &mut line);
        if line.trim() != "up" {
            let _ = holder.kill();
            let _ = holder.wait();
            return None;
        }
        Some(SmallDisk {
            holder,
            dir: dir.to_path_buf(),
        })
    }

    /// `--mount=` for nsenter.
    fn mount_ns(&self) -> String {
        format!("--mount=/proc/{}/ns/mnt", self.holder.id())
    }

    /// `path` inside the tmpfs as this process reaches it.
    fn outside(&self, name: &str) -> PathBuf {
        PathBuf::from(format!(
            "/proc/{}/root{}",
            self.holder.id(),
            self.dir.join(name).display()
        ))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = self.holder.kill();
        let _ = self.holder.wait();
    }
}

#[test]
fn a_full_disk_stops_the_recording_not_the_twin() {
    let Some(rclpy) = ensure_rclpy() else { return };
    if !is_root() {
        eprintln!("SKIPPED: mounting a small tmpfs needs root");
        return;
    }
    let dir = scratch_dir("full");
    let mount = dir.join("disk");
    std::fs::create_dir_all(&mount).expect("mount point");
    let disk = SmallDisk::new(&mount).expect("a 300 kB tmpfs in a mount namespace");
    let file = mount.join("x.mcap");
    let file_s = file.to_string_lossy().into_owned();
    let bench = Bench::new(rclpy.clone());
    let mut watch = bench.peer("diag_watch.py", &["--max-seconds", "120"]);
    watch.expect_event("ready", secs(30.0));
    let domain = bench.domain_id().to_string();
    let mount_ns = disk.mount_ns();
    let mut twin = bench.spawn(
        "sff_twin",
        Path::new("nsenter"),
        &[
            &mount_ns,
            "--",
            TWIN,
            "run",
            "--record",
            &file_s,
            "--domain-id",
            &domain,
        ],
        &[],
    );
    // About 90 kB per second of recording: the 300 kB fill within a few seconds.
    let started = Instant::now();
    let warning = loop {
        assert!(
            started.elapsed() < secs(40.0),
            "no recording warning within 40 s\n{}",
            twin.stderr_text()
        );
        let v = watch.expect_event("diag", secs(40.0));
        if v["level"] == 1
            && v["recording"]
                .as_str()
                .is_some_and(|r| r.contains("stopped"))
        {
            break v;
        }
    };
    let text = warning["recording"].as_str().expect("recording").to_owned();
    for w in [
        "No space left on device",
        file_s.as_str(),
        "bytes",
        "messages",
        "last stamp",
    ] {
        assert!(text.contains(w), "`{w}` in the recording warning: {text}");
    }
    assert!(
        warning["message"]
            .as_str()
            .is_some_and(|m| m.contains("recording")),
        "{warning}"
    );
    // The twin keeps its rate: 10 s at an rclpy subscriber, after the disk filled.
    let mut rate = bench.peer(
        "rate.py",
        &["--duration", "10", "--warmup", "0.5", "--nominal-hz", "200"],
    );
    let stats = rate.expect_event("stats", secs(40.0));
    let hz = num(&stats["rate_hz"]);
    assert!(
        (hz - 200.0).abs() <= 0.02 * 200.0,
        "{hz} Hz after the disk filled: {stats}"
    );
    assert!(twin.is_running(), "{}", twin.stderr_text());
    // The log says the same, once.
    let log = twin.stderr_text();
    assert_eq!(
        log.matches("No space left on device").count(),
        1,
        "one report in the log:\n{log}"
    );
    // The file: readable up to its last complete chunk, which is where it ends.
    let copy = dir.join("x.mcap");
    std::fs::copy(disk.outside("x.mcap"), &copy).expect("copy the file out of the tmpfs");
    let size = std::fs::metadata(&copy).expect("copy").len();
    assert!(
        text.contains(&format!("keeps {size} bytes")),
        "the file is {size} bytes: {text}"
    );
    let stream = read_mcap(&rclpy, &copy, "stream");
    let n = stream["messages"].as_u64().expect("messages");
    assert!(n > 1000, "{stream}");
    assert!(
        text.contains(&format!("{n} messages")),
        "{n} messages readable: {text}"
    );
    let out = dir.join("x.recovered.mcap");
    let r = recover(&copy, &out);
    assert_eq!(r["messages"], stream["messages"], "{r}");
    assert_eq!(
        r["discarded_bytes"], 0,
        "the file ends at a chunk's end: {r}"
    );
    let indexed = read_mcap(&rclpy, &out, "indexed");
    assert_eq!(indexed["summary_messages"], stream["messages"], "{indexed}");
    eprintln!(
        "full disk: {hz:.2} Hz over 10 s after the disk filled ({} received); file {size} \
         bytes, {n} messages readable and recovered",
        stats["count"]
    );
    // Stopping: the recording's failure is the exit status.
    let status = twin.stop().expect("exited");
    assert_eq!(status.code(), Some(1), "{status}\n{}", twin.stderr_text());
    drop(disk);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_reused_name_is_refused_and_overwrite_replaces_it() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let dir = scratch_dir("reuse");
    let file = dir.join("run.mcap");
    let earlier: Vec<u8> = (0..50_000_u32).flat_map(|k| k.to_le_bytes()).collect();
    std::fs::write(&file, &earlier).expect("an earlier experiment");
    let f = file.to_string_lossy().into_owned();
    let bench = Bench::new(rclpy.clone());
    let domain = bench.domain_id().to_string();
    let size = format!("{} bytes", earlier.len());
    let words: &[&str] = &[&f, "exists", &size, "--record-overwrite"];
    bench.assert_refusals(
        "sff_twin",
        Path::new(TWIN),
        &[],
        &[
            (&["run", "--record", &f, "--domain-id", &domain], words),
            (&["--record", &f], words),
        ],
    );
    assert_eq!(
        std::fs::read(&file).expect("the file"),
        earlier,
        "untouched"
    );
    let mut twin = start_twin(&bench, &["--record", &f, "--record-overwrite"]);
    std::thread::sleep(secs(3.0));
    assert!(twin.is_running(), "{}", twin.stderr_text());
    let status = twin.stop().expect("exited");
    assert!(status.success(), "{status}\n{}", twin.stderr_text());
    let indexed = read_mcap(&rclpy, &file, "indexed");
    assert_eq!(
        indexed["has_summary"], true,
        "replaced by a recording: {indexed}"
    );
    assert!(
        indexed["channels"]["/joint_states"]["count"]
            .as_u64()
            .is_some_and(|n| n > 200),
        "{indexed}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
