//! Processes and CPUs, for the launcher and the latency harness: reaping a child with its
//! resource usage (wait4: microsecond resolution, where /proc counts 10 ms ticks), the CPU time
//! of this process or thread, and pinning to a CPU.

use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;

fn cpu_s(usage: &libc::rusage) -> f64 {
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

/// Reaps child `pid` once it has exited (`block`: wait for it): its status and CPU time (user +
/// system), s. `None` while it runs (`block` false) or if it is not a child of ours.
pub fn reap(pid: u32, block: bool) -> Option<(ExitStatus, f64)> {
    let mut raw = 0;
    // SAFETY: rusage is plain data; wait4 only reads and writes the given locations.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let flags = if block { 0 } else { libc::WNOHANG };
    let pid = pid as libc::pid_t;
    loop {
        let got = unsafe { libc::wait4(pid, &mut raw, flags, &mut usage) };
        if got == pid {
            return Some((ExitStatus::from_raw(raw), cpu_s(&usage)));
        }
        // iceoryx2's signal handlers (installed by a node of this process) interrupt wait4.
        if got < 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
            continue;
        }
        return None;
    }
}

/// CPU time (user + system) of this process so far, s.
pub fn own_cpu_s() -> f64 {
    rusage_s(libc::RUSAGE_SELF)
}

/// CPU time (user + system) of the calling thread so far, s.
pub fn thread_cpu_s() -> f64 {
    rusage_s(libc::RUSAGE_THREAD)
}

fn rusage_s(who: libc::c_int) -> f64 {
    // SAFETY: rusage is plain data.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut usage) };
    cpu_s(&usage)
}

/// Pins the calling thread (and the process it will exec into) to one CPU. Async-signal-safe:
/// usable between fork and exec.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    // SAFETY: cpu_set_t is plain data; CPU_SET checks nothing beyond the set's size, which
    // `cpu < CPU_SETSIZE` guarantees.
    unsafe {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// CPUs this process may run on.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
