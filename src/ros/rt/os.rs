//! The Linux real-time calls the loop and the client tools share: the monotonic clock and
//! absolute sleeps on it (no drift), `SCHED_FIFO` for the calling thread or for named threads of
//! the process, CPU affinity, and handing free heap pages back to the system.

/// Monotonic clock reading \[ns\].
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// Sleeps until the monotonic clock reads `deadline_ns` (absolute, so no drift).
pub(crate) fn sleep_until(deadline_ns: i64) {
    let ts = libc::timespec {
        tv_sec: deadline_ns.div_euclid(1_000_000_000),
        tv_nsec: deadline_ns.rem_euclid(1_000_000_000),
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
}

/// Asks for `SCHED_FIFO` priority `priority` on the calling thread.
///
/// # Errors
/// The OS error when refused (no privilege, or a container without real-time budget).
pub fn request_fifo(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `pthread_self` is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// Returns the calling thread to normal (`SCHED_OTHER`) scheduling.
///
/// # Errors
/// The OS error when refused.
pub fn request_normal() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `pthread_self` is the calling thread; `param` is a valid sched_param.
    let rc =
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// `SCHED_FIFO` priority of the loop, as ros2_control's controller manager uses.
pub const FIFO_PRIORITY: i32 = 50;

/// `SCHED_FIFO` priority of the middleware threads that put the loop's samples on the wire:
/// just below the loop, so a send never waits behind ordinary work but never delays a step.
pub const TRANSPORT_PRIORITY: i32 = 49;

/// `SCHED_FIFO` priority of the node's I/O workers (command subscriptions, services,
/// parameters): below the transport, so a command or a request is taken off the middleware
/// as soon as it arrives rather than when ordinary work on the machine lets it. Solves that
/// take long leave this priority first (they run on blocking threads at normal priority).
pub const IO_PRIORITY: i32 = 48;

/// The threads of this process whose name starts with `prefix` (Linux names are at most 15
/// bytes).
fn threads_named(prefix: &str) -> std::io::Result<Vec<libc::pid_t>> {
    let mut tids = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        let entry = entry?;
        let Ok(name) = std::fs::read_to_string(entry.path().join("comm")) else {
            continue;
        };
        if let Some(tid) = name
            .trim_end()
            .starts_with(prefix)
            .then(|| entry.file_name().to_str()?.parse::<libc::pid_t>().ok())
            .flatten()
        {
            tids.push(tid);
        }
    }
    Ok(tids)
}

/// Asks for `SCHED_FIFO` `priority` on every thread of this process whose name starts with
/// `prefix`; returns how many threads got it.
///
/// # Errors
/// The first refusal (no privilege); threads already changed keep their new policy.
pub fn request_fifo_for_threads(prefix: &str, priority: i32) -> std::io::Result<usize> {
    let tids = threads_named(prefix)?;
    for &tid in &tids {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `tid` is a thread of this process; `param` is a valid sched_param.
        if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(tids.len())
}

/// The CPUs thread `tid` (0: the calling thread) may run on.
fn affinity(tid: libc::pid_t) -> std::io::Result<libc::cpu_set_t> {
    // SAFETY: a zeroed cpu_set_t is a valid (empty) set, filled by sched_getaffinity with
    // its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(set)
    }
}

fn set_affinity(tid: libc::pid_t, set: &libc::cpu_set_t) -> std::io::Result<()> {
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    if unsafe { libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Restricts thread `tid` (0: the calling thread) to `cpu`.
///
/// With `sim.cpu_affinity` the node pins the real-time loop and the middleware's event-loop
/// thread to one CPU. A tick publishes three samples (`joint_states`, `tip_deflection`,
/// `tip_position`); on one CPU the loop (`SCHED_FIFO` [`FIFO_PRIORITY`]) hands all three
/// over before the event loop ([`TRANSPORT_PRIORITY`]) runs, and one wake-up sends them; on
/// two CPUs the event loop wakes for each sample, each wake-up an inter-processor interrupt,
/// which a virtual machine makes expensive. Measured at 1 kHz with a subscriber: node CPU
/// 19 % of a core unpinned, 13–15 % pinned. Not the default: every twin on a machine would
/// pick the same CPU, and several twins (or a twin and a controller) pinned together share
/// one CPU while the others idle.
///
/// # Errors
/// The refusal of `sched_setaffinity`.
pub fn pin_thread(tid: libc::pid_t, cpu: usize) -> std::io::Result<()> {
    // SAFETY: a zeroed cpu_set_t is an empty set; `cpu` is checked against its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from(std::io::ErrorKind::InvalidInput));
    }
    // SAFETY: `cpu` is below CPU_SETSIZE.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    set_affinity(tid, &set)
}

/// Lets the calling thread run on every CPU the process's main thread may run on again.
///
/// # Errors
/// The refusal of `sched_getaffinity` / `sched_setaffinity`.
pub fn unpin_current_thread() -> std::io::Result<()> {
    // SAFETY: getpid has no preconditions.
    let set = affinity(unsafe { libc::getpid() })?;
    set_affinity(0, &set)
}

/// Restricts every thread of this process whose name starts with `prefix` to `cpu`; returns
/// how many.
///
/// # Errors
/// The first refusal.
pub fn pin_threads(prefix: &str, cpu: usize) -> std::io::Result<usize> {
    let tids = threads_named(prefix)?;
    for &tid in &tids {
        pin_thread(tid, cpu)?;
    }
    Ok(tids.len())
}

/// Returns heap pages the allocator keeps on its free lists to the system (glibc's
/// `malloc_trim`) and says how long that took, in ns.
///
/// The node's heap is flat at steady state (a saw-tooth of a few MB as the DDS caches fill and
/// are cleaned), but glibc's per-thread arenas keep the freed pages, so the resident size
/// creeps by about 1 KB/s at 1 kHz publishing and never shrinks. Called every few seconds from
/// a non-real-time task, this keeps the resident size flat and equal to what is in use. The
/// real-time loop does not allocate per step, so the arena locks taken here do not stall it.
pub fn release_free_heap() -> i64 {
    let t0 = monotonic_ns();
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists under its own locks.
    unsafe {
        libc::malloc_trim(0);
    }
    monotonic_ns() - t0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Resident set size of this process [bytes] (`/proc/self/statm`, second field, pages).
    fn resident_bytes() -> u64 {
        let statm = std::fs::read_to_string("/proc/self/statm").expect("procfs");
        let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
        // SAFETY: sysconf has no preconditions.
        pages * unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as u64
    }

    #[test]
    fn a_pinned_thread_runs_only_on_its_cpu_until_unpinned() {
        let count = |set: &libc::cpu_set_t| {
            // SAFETY: CPU_COUNT reads a valid set.
            unsafe { libc::CPU_COUNT(set) as usize }
        };
        // SAFETY: getpid has no preconditions.
        let set = affinity(unsafe { libc::getpid() }).expect("affinity");
        let process = count(&set);
        // The last CPU the process may run on.
        // SAFETY: `c` is below CPU_SETSIZE.
        let cpu = (0..libc::CPU_SETSIZE as usize)
            .rfind(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .expect("a CPU");
        std::thread::spawn(move || {
            pin_thread(0, cpu).expect("pin");
            let set = affinity(0).expect("affinity");
            // SAFETY: `cpu` is below CPU_SETSIZE.
            assert!(count(&set) == 1 && unsafe { libc::CPU_ISSET(cpu, &set) });
            std::thread::yield_now();
            // SAFETY: sched_getcpu has no preconditions.
            assert_eq!(unsafe { libc::sched_getcpu() }, cpu as i32);
            unpin_current_thread().expect("unpin");
            assert_eq!(count(&affinity(0).expect("affinity")), process);
        })
        .join()
        .expect("the pinned thread");
        assert!(pin_thread(0, libc::CPU_SETSIZE as usize).is_err());
    }

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn releasing_the_free_heap_returns_freed_pages_to_the_system() {
        // 32 MiB in 4 KiB blocks (below glibc's mmap threshold, so they live on the heap, and
        // within one 64 MiB heap of a thread arena), filled so that every page is resident.
        // The last block allocated, above the others, stays: freeing the rest leaves a hole
        // the allocator keeps (it can only give back the top of a heap by itself), so the
        // resident size stays up until the pages are handed back.
        const BLOCKS: usize = 8 * 1024;
        let mut blocks: Vec<Vec<u8>> = (0..BLOCKS)
            .map(|i| vec![1 + (i % 255) as u8; 4096])
            .collect();
        let pin = blocks.pop().expect("blocks");
        let full = resident_bytes();
        blocks.clear();
        blocks.shrink_to_fit();
        let before = resident_bytes();
        release_free_heap();
        let after = resident_bytes();
        assert_eq!(
            std::hint::black_box(&pin)[0],
            1 + ((BLOCKS - 1) % 255) as u8
        );
        let mib = |b: u64| b >> 20;
        assert!(
            before + 8 * 1024 * 1024 > full,
            "precondition: freeing alone gave back the pages ({} MiB resident full, {} MiB \
             after free), so the release cannot be seen",
            mib(full),
            mib(before)
        );
        assert!(
            before > after + 16 * 1024 * 1024,
            "resident {} MiB full, {} MiB after free, {} MiB after release: less than 16 MiB \
             released",
            mib(full),
            mib(before),
            mib(after)
        );
    }
}
