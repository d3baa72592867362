//! The node watching its own process, so that a fault in the middleware costs the twin, never
//! the machine: resident memory, the middleware's liveliness, and real-time threads that stop
//! resting.
//!
//! A thread of its own (`sff_twin-guard`) checks every [`PERIOD`]:
//!
//! - **Memory.** Resident memory over `sim.max_rss_mb`: `/diagnostics` ERROR, then the process
//!   exits with [`EXIT_STATUS`] and a message naming the figures, so that a supervisor
//!   (launch's `respawn`, systemd's `Restart=`) starts a fresh twin instead of the machine
//!   running out of memory.
//! - **Middleware liveliness.** A probe thread sends a sample every period, from a small DDS
//!   participant of the guard's own, on a topic of this process's own
//!   (`sff_twin_liveliness_<token>`, not a ROS topic: no `rt/` prefix, so ROS tools do not list
//!   it); the twin's participant receives it and echoes it back. (RustDDS does not deliver between a writer and a reader of the same
//!   participant, hence the second one.) Each round trip needs the twin's event loop, which
//!   receives and sends every sample of the twin; when none completes for longer than
//!   `sim.middleware_stall_s`, `/diagnostics` goes to ERROR, and with
//!   `sim.middleware_stall_exit` the process exits as for memory. The probe runs on a thread
//!   of its own, so a middleware call that blocks stops the round trips, not the guard.
//! - **Real-time budget.** A `SCHED_FIFO` thread (the loop, the middleware's threads) that
//!   keeps more than [`RT_BUDGET_SHARE`] of a CPU over [`RT_BUDGET_WINDOW_S`] is moved to
//!   normal scheduling, so that it can no longer starve the machine, and `/diagnostics` warns.
//!   Behind that, the kernel's own limit: `RLIMIT_RTTIME` ([`RTTIME_SOFT_US`]) sends `SIGXCPU`
//!   when a real-time thread runs that long without blocking; the twin then says so and exits
//!   with [`EXIT_STATUS`]. The kernel limit also holds when the guard itself cannot run.
//!
//! Test-only knobs (environment, documented in the README): `SFF_TWIN_TEST_BALLAST_MB=N`
//! makes the guard allocate and touch N MiB two seconds after start (memory that the guard
//! then sees, as it would see a leak), and `SFF_TWIN_TEST_DROP_PROBES=1` makes the twin's side
//! of the probe discard what it receives (as if the middleware delivered nothing).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::Context;
use ros2_client::dds::rustdds;
use rustdds::{QosPolicyBuilder, TopicKind, policy};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::ros::msgs::DiagnosticStatus;

/// How often the guard checks.
pub const PERIOD: Duration = Duration::from_millis(100);
/// Exit status of a twin that the guard stopped.
pub const EXIT_STATUS: i32 = 3;
/// Share of one CPU above which a real-time thread is demoted.
pub const RT_BUDGET_SHARE: f64 = 0.95;
/// The window over which that share is measured \[s\].
pub const RT_BUDGET_WINDOW_S: f64 = 5.0;
/// `RLIMIT_RTTIME` soft limit: CPU time a real-time thread may use without blocking \[µs\].
pub const RTTIME_SOFT_US: u64 = 10_000_000;
/// `RLIMIT_RTTIME` hard limit (the kernel's `SIGKILL`) \[µs\].
pub const RTTIME_HARD_US: u64 = 12_000_000;
/// How long a tripped guard waits for its ERROR to go out on `/diagnostics` before exiting.
const ERROR_GRACE: Duration = Duration::from_millis(1500);
/// How long `/diagnostics` keeps warning after a real-time thread was demoted.
const DEMOTION_REPORT: Duration = Duration::from_secs(10);

/// The guard's limits (from `sim.*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Resident memory limit \[MiB\]; 0 disables.
    pub max_rss_mb: f64,
    /// Longest middleware silence \[s\]; 0 disables.
    pub stall_s: f64,
    /// Exit on a middleware stall (else report only).
    pub stall_exit: bool,
}

impl Limits {
    /// The limits of `cfg`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            max_rss_mb: cfg.sim.max_rss_mb,
            stall_s: cfg.sim.middleware_stall_s,
            stall_exit: cfg.sim.middleware_stall_exit,
        }
    }
}

/// What the guard reports, for `/diagnostics`.
#[derive(Debug, Default)]
pub struct Status {
    /// Resident memory \[KiB\] at the last check.
    pub rss_kib: AtomicU64,
    /// Time since the last probe came back \[ms\].
    pub probe_silence_ms: AtomicU64,
    /// Real-time threads moved to normal scheduling.
    pub rt_demotions: AtomicU64,
    /// The guard's current finding: level and message; `None` while all is well.
    finding: Mutex<Option<(u8, String)>>,
    /// Set once a `/diagnostics` message carrying an ERROR finding has been published.
    error_published: AtomicBool,
}

impl Status {
    /// The current finding (level, message), if any.
    pub fn finding(&self) -> Option<(u8, String)> {
        self.finding.lock().map(|f| f.clone()).unwrap_or_default()
    }

    /// Called after each `/diagnostics` publish that carried `level`.
    pub fn published(&self, level: u8) {
        if level == DiagnosticStatus::ERROR {
            self.error_published.store(true, Ordering::Release);
        }
    }

    pub(crate) fn set(&self, finding: Option<(u8, String)>) {
        if let Ok(mut f) = self.finding.lock() {
            *f = finding;
        }
    }
}

/// The probe sample: a token that tells this process's probes from another twin's, a
/// counter, and whether it is the twin's echo.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Probe {
    token: u64,
    seq: u64,
    echo: bool,
}

type ProbeWriter = rustdds::no_key::DataWriter<Probe, rustdds::CDRSerializerAdapter<Probe>>;
type ProbeReader = rustdds::no_key::DataReader<Probe, rustdds::CDRDeserializerAdapter<Probe>>;

/// The liveliness probe: a writer and a reader on the twin's participant, and a writer and a
/// reader on the probe's own participant.
struct ProbeLink {
    token: u64,
    seq: u64,
    /// The twin's side: receives the probe and echoes it.
    twin: (ProbeWriter, ProbeReader),
    /// The probe's side: sends the probe and receives the echo.
    own: (ProbeWriter, ProbeReader),
    /// Kept alive for the probe's side.
    _participant: rustdds::DomainParticipant,
}

impl ProbeLink {
    fn new(context: &Context) -> Result<Self, String> {
        let qos = QosPolicyBuilder::new()
            .reliability(policy::Reliability::BestEffort)
            .durability(policy::Durability::Volatile)
            .history(policy::History::KeepLast { depth: 8 })
            .build();
        let token = std::process::id() as u64 ^ ((super::rt::os::monotonic_ns() as u64) << 20);
        // A topic of this process's own: the probes of other twins in the domain are never
        // matched, so their traffic grows with the number of twins, not with its square.
        let name = format!("sff_twin_liveliness_{token:016x}");
        let endpoints =
            |dp: &rustdds::DomainParticipant| -> Result<(ProbeWriter, ProbeReader), String> {
                let topic = dp
                    .create_topic(
                        name.clone(),
                        "sff_twin::Probe".into(),
                        &qos,
                        TopicKind::NoKey,
                    )
                    .map_err(|e| format!("probe topic: {e:?}"))?;
                let writer = dp
                    .create_publisher(&qos)
                    .and_then(|p| p.create_datawriter_no_key_cdr::<Probe>(&topic, None))
                    .map_err(|e| format!("probe writer: {e:?}"))?;
                let reader = dp
                    .create_subscriber(&qos)
                    .and_then(|s| s.create_datareader_no_key_cdr::<Probe>(&topic, None))
                    .map_err(|e| format!("probe reader: {e:?}"))?;
                Ok((writer, reader))
            };
        let participant = rustdds::DomainParticipant::new(context.domain_id())
            .map_err(|e| format!("probe participant: {e:?}"))?;
        Ok(Self {
            token,
            seq: 0,
            twin: endpoints(&context.domain_participant())?,
            own: endpoints(&participant)?,
            _participant: participant,
        })
    }

    /// Sends the next probe, echoes what the twin's side received, and returns whether an
    /// echo of this process came back since the last call.
    fn round(&mut self, drop_probes: bool) -> bool {
        self.seq += 1;
        let probe = Probe {
            token: self.token,
            seq: self.seq,
            echo: false,
        };
        let _ = self.own.0.write(probe, None);
        while let Ok(Some(sample)) = self.twin.1.take_next_sample() {
            let p = *sample.value();
            if p.token == self.token && !p.echo && !drop_probes {
                let _ = self.twin.0.write(Probe { echo: true, ..p }, None);
            }
        }
        let mut back = false;
        while let Ok(Some(sample)) = self.own.1.take_next_sample() {
            let p = sample.value();
            back |= p.token == self.token && p.echo;
        }
        back
    }

    /// Runs rounds for ever, storing the time of each completed round trip.
    fn run(mut self, last_ok_ns: Arc<std::sync::atomic::AtomicI64>, drop_probes: bool) {
        loop {
            std::thread::sleep(PERIOD);
            if self.round(drop_probes) {
                last_ok_ns.store(super::rt::os::monotonic_ns(), Ordering::Relaxed);
            }
        }
    }
}

/// Starts the guard thread for the node on `context`.
pub fn spawn(context: &Context, limits: Limits, status: Arc<Status>) -> std::io::Result<()> {
    set_rttime_limit();
    let drop_probes = std::env::var("SFF_TWIN_TEST_DROP_PROBES").is_ok_and(|v| v == "1");
    let last_ok_ns = Arc::new(std::sync::atomic::AtomicI64::new(
        super::rt::os::monotonic_ns(),
    ));
    let probe = if limits.stall_s > 0.0 {
        match ProbeLink::new(context) {
            Ok(p) => {
                let last = last_ok_ns.clone();
                std::thread::Builder::new()
                    .name("sff_twin-probe".into())
                    .spawn(move || p.run(last, drop_probes))?;
                Some(last_ok_ns)
            }
            Err(e) => {
                log::warn!(
                    "middleware liveliness probe not started ({e}); sim.middleware_stall_s is \
                     not watched"
                );
                None
            }
        }
    } else {
        None
    };
    std::thread::Builder::new()
        .name("sff_twin-guard".into())
        .spawn(move || Guard::new(limits, status, probe).run())
        .map(|_| ())
}

struct Guard {
    limits: Limits,
    status: Arc<Status>,
    /// When the last probe round trip completed \[monotonic ns\], if the probe runs.
    probe: Option<Arc<std::sync::atomic::AtomicI64>>,
    budgets: Budgets,
    /// The last demotion: when, and its message.
    demotion: Option<(Instant, String)>,
    ballast: Option<(Instant, usize)>,
    held: Vec<u8>,
}

impl Guard {
    fn new(
        limits: Limits,
        status: Arc<Status>,
        probe: Option<Arc<std::sync::atomic::AtomicI64>>,
    ) -> Self {
        let ballast = std::env::var("SFF_TWIN_TEST_BALLAST_MB")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .map(|mb| (Instant::now() + Duration::from_secs(2), mb));
        Self {
            limits,
            status,
            probe,
            budgets: Budgets::default(),
            demotion: None,
            ballast,
            held: Vec::new(),
        }
    }

    fn run(mut self) {
        // At normal priority: its reads of /proc must never delay the loop or the
        // middleware. A real-time thread spinning on one CPU leaves it the other (and the
        // kernel's RLIMIT_RTTIME holds where it cannot run at all).
        loop {
            std::thread::sleep(PERIOD);
            self.test_ballast();
            let memory = self.check_memory();
            let stall = self.check_middleware();
            for (name, tid, share) in self.budgets.check() {
                let message = format!(
                    "real-time thread {name} ({tid}) used {:.0} % of a CPU for \
                     {RT_BUDGET_WINDOW_S} s without rest: moved to normal scheduling so that it \
                     cannot starve the machine",
                    share * 100.0
                );
                log::warn!("{message}");
                self.status.rt_demotions.fetch_add(1, Ordering::Relaxed);
                self.demotion = Some((Instant::now(), message));
            }
            let demotion = self
                .demotion
                .as_ref()
                .filter(|(at, _)| at.elapsed() < DEMOTION_REPORT)
                .map(|(_, m)| (DiagnosticStatus::WARN, m.clone()));
            self.status
                .set(memory.clone().or_else(|| stall.clone()).or(demotion));
            if let Some((_, message)) = memory {
                self.exit(&message);
            }
            if let (Some((_, message)), true) = (stall, self.limits.stall_exit) {
                self.exit(&message);
            }
        }
    }

    /// An ERROR finding when resident memory is over the limit.
    fn check_memory(&self) -> Option<(u8, String)> {
        let kib = rss_kib()?;
        self.status.rss_kib.store(kib, Ordering::Relaxed);
        let mb = kib as f64 / 1024.0;
        (self.limits.max_rss_mb > 0.0 && mb > self.limits.max_rss_mb).then(|| {
            (
                DiagnosticStatus::ERROR,
                format!(
                    "resident memory {mb:.1} MiB is over sim.max_rss_mb = {} MiB: the twin exits \
                     (status {EXIT_STATUS}) so that its supervisor can restart it",
                    self.limits.max_rss_mb
                ),
            )
        })
    }

    /// An ERROR finding when no probe came back for longer than the limit.
    fn check_middleware(&mut self) -> Option<(u8, String)> {
        let last_ok = self.probe.as_ref()?.load(Ordering::Relaxed);
        let silent = (super::rt::os::monotonic_ns() - last_ok).max(0) as f64 * 1e-9;
        self.status
            .probe_silence_ms
            .store((silent * 1e3) as u64, Ordering::Relaxed);
        (silent > self.limits.stall_s).then(|| {
            (
                DiagnosticStatus::ERROR,
                format!(
                    "the middleware delivered none of the twin's own liveliness probes for \
                     {silent:.1} s (sim.middleware_stall_s = {} s): its event loop is stalled{}",
                    self.limits.stall_s,
                    if self.limits.stall_exit {
                        format!("; the twin exits (status {EXIT_STATUS})")
                    } else {
                        String::new()
                    }
                ),
            )
        })
    }

    /// Waits (bounded) for the ERROR to be published, then ends the process.
    fn exit(&self, message: &str) -> ! {
        log::error!("{message}");
        let deadline = Instant::now() + ERROR_GRACE;
        while !self.status.error_published.load(Ordering::Acquire) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        eprintln!("sff_twin: {message}");
        std::process::exit(EXIT_STATUS);
    }

    fn test_ballast(&mut self) {
        if let Some((at, mb)) = self.ballast
            && Instant::now() >= at
        {
            self.ballast = None;
            log::warn!("SFF_TWIN_TEST_BALLAST_MB: holding {mb} MiB (test-only knob)");
            // Touched page by page, so that it is resident.
            self.held = vec![1_u8; mb << 20];
            std::hint::black_box(&self.held);
        }
    }
}

/// Resident memory of this process \[KiB\].
fn rss_kib() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * page.max(1) as u64 / 1024)
}

/// CPU use of this process's real-time threads over the budget window.
#[derive(Debug, Default)]
struct Budgets {
    /// Per thread: (when, CPU ticks) samples over the window.
    seen: std::collections::HashMap<i32, VecDeque<(Instant, u64)>>,
}

impl Budgets {
    /// The real-time threads over budget, demoted now: (name, tid, share of a CPU).
    fn check(&mut self) -> Vec<(String, i32, f64)> {
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
        let now = Instant::now();
        let mut over = Vec::new();
        let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
            return over;
        };
        let mut alive = Vec::new();
        for task in tasks.flatten() {
            let Some(tid) = task
                .file_name()
                .to_str()
                .and_then(|s| s.parse::<i32>().ok())
            else {
                continue;
            };
            let Some((name, ticks, realtime)) = thread_cpu(tid) else {
                continue;
            };
            alive.push(tid);
            let window = self.seen.entry(tid).or_default();
            if !realtime {
                window.clear();
                continue;
            }
            window.push_back((now, ticks));
            while window
                .front()
                .is_some_and(|(t, _)| now.duration_since(*t).as_secs_f64() > RT_BUDGET_WINDOW_S)
            {
                window.pop_front();
            }
            let Some(&(t0, ticks0)) = window.front() else {
                continue;
            };
            let span = now.duration_since(t0).as_secs_f64();
            if span < RT_BUDGET_WINDOW_S - 2.0 * PERIOD.as_secs_f64() {
                continue;
            }
            let share = (ticks - ticks0) as f64 / hz / span;
            if share > RT_BUDGET_SHARE && demote(tid) {
                window.clear();
                over.push((name, tid, share));
            }
        }
        self.seen.retain(|tid, _| alive.contains(tid));
        over
    }
}

/// Name, CPU ticks (user + system) and whether thread `tid` runs under a real-time policy.
fn thread_cpu(tid: i32) -> Option<(String, u64, bool)> {
    let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).ok()?;
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    let name = stat[open + 1..close].to_string();
    // Fields after the name, from field 3 (state) on: utime is field 14, stime 15, policy 41.
    let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
    let field = |n: usize| rest.get(n - 3).and_then(|v| v.parse::<u64>().ok());
    let ticks = field(14)? + field(15)?;
    let policy = field(41)?;
    let realtime = policy == libc::SCHED_FIFO as u64 || policy == libc::SCHED_RR as u64;
    Some((name, ticks, realtime))
}

/// Moves thread `tid` to normal scheduling.
fn demote(tid: i32) -> bool {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a valid sched_param for SCHED_OTHER; tid is one of this process's threads.
    unsafe { libc::sched_setscheduler(tid, libc::SCHED_OTHER, &param) == 0 }
}

/// `RLIMIT_RTTIME` for the process, with a `SIGXCPU` handler that says what happened.
fn set_rttime_limit() {
    extern "C" fn on_sigxcpu(_: libc::c_int) {
        const MSG: &[u8] = b"sff_twin: a real-time thread ran 10 s without blocking \
(RLIMIT_RTTIME): the twin exits (status 3) so that it cannot starve the machine\n";
        // SAFETY: write and _exit are async-signal-safe.
        unsafe {
            libc::write(2, MSG.as_ptr().cast(), MSG.len());
            libc::_exit(EXIT_STATUS);
        }
    }
    let limit = libc::rlimit {
        rlim_cur: RTTIME_SOFT_US,
        rlim_max: RTTIME_HARD_US,
    };
    // SAFETY: plain system calls with valid arguments; the handler only calls
    // async-signal-safe functions.
    unsafe {
        libc::signal(libc::SIGXCPU, on_sigxcpu as *const () as libc::sighandler_t);
        if libc::setrlimit(libc::RLIMIT_RTTIME, &limit) != 0 {
            log::warn!(
                "RLIMIT_RTTIME not set ({}): a runaway real-time thread is limited by the guard only",
                std::io::Error::last_os_error()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_threads_cpu_is_read() {
        // SAFETY: gettid has no preconditions.
        let tid = unsafe { libc::gettid() };
        let (name, _, realtime) = thread_cpu(tid).expect("own stat");
        assert!(!name.is_empty());
        assert!(!realtime, "test threads run under SCHED_OTHER");
    }

    #[test]
    fn resident_memory_is_read() {
        let kib = rss_kib().expect("statm");
        assert!(kib > 100 && kib < 16 << 20, "{kib} KiB");
    }
}
