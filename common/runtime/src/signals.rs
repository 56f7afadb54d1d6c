//! Signals, as a well-behaved Unix tool takes them: SIGINT, SIGTERM and SIGHUP ask the process
//! to stop cleanly; SIGTSTP (Ctrl-Z) asks the launcher to pause the run; SIGCONT says the process
//! was stopped and has just been continued.
//!
//! iceoryx2 installs a handler of its own for most signals the first time its `SignalHandler`
//! is used (its WaitSets use it), and it keeps only the *last* signal, consumed by whoever looks
//! first: a SIGCONT right after a SIGTERM (how a stopped process is told to stop) erased the
//! SIGTERM, and a SIGCONT or SIGTSTP woke a WaitSet as if it were Ctrl-C. So iceoryx2's handler
//! is set up first and ours replace it for the signals we handle, with flags that stay set: a
//! termination request is never lost nor consumed by one of several readers, and the number of
//! continues tells a reader whether it has seen the latest one.
//!
//! Handlers are installed without `SA_RESTART`: a blocking wait returns `EINTR`, so the flags
//! are looked at promptly.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};

/// The first termination signal received (SIGINT, SIGTERM or SIGHUP), 0 for none.
static TERMINATION: AtomicI32 = AtomicI32::new(0);
/// SIGTSTP received and not yet acted on (launcher only).
static PAUSE_REQUESTED: AtomicU32 = AtomicU32::new(0);
/// SIGCONT received, ever.
static CONTINUES: AtomicU32 = AtomicU32::new(0);
/// The continues [`take_resumed`] has reported.
static CONTINUES_SEEN: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only atomics here: async-signal-safe.
    match sig {
        libc::SIGINT | libc::SIGTERM | libc::SIGHUP => {
            let _ = TERMINATION.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
        }
        libc::SIGTSTP => {
            PAUSE_REQUESTED.store(1, Ordering::SeqCst);
        }
        libc::SIGCONT => {
            CONTINUES.fetch_add(1, Ordering::SeqCst);
        }
        _ => {}
    }
}

/// What SIGTSTP does to the process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TerminalStop {
    /// The default action: the process stops (a service; the launcher pauses it with the run).
    Stop,
    /// Recorded for [`take_pause_request`]: the launcher stops its services, then itself.
    Pause,
}

/// Installs the handlers: SIGINT, SIGTERM, SIGHUP recorded as a termination request, SIGCONT
/// counted, SIGTSTP as `tstp` says. Call first thing in every binary of the run (a signal during
/// start-up is then recorded instead of killing the process half-way); calling it again is
/// harmless.
pub fn install(tstp: TerminalStop) {
    // iceoryx2's handler first, so that its lazy set-up never replaces ours later.
    let _ = iceoryx2_bb_posix::signal::SignalHandler::last_signal();
    let ours = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGCONT];
    for sig in ours {
        set_handler(sig, on_signal as *const () as libc::sighandler_t);
    }
    set_handler(
        libc::SIGTSTP,
        match tstp {
            TerminalStop::Stop => libc::SIG_DFL,
            TerminalStop::Pause => on_signal as *const () as libc::sighandler_t,
        },
    );
}

fn set_handler(sig: libc::c_int, handler: libc::sighandler_t) {
    // SAFETY: a zeroed sigaction is valid (empty mask, no flags); the handler only touches
    // atomics; sigaction has no other preconditions.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = handler;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(sig, &action, std::ptr::null_mut());
    }
}

/// The termination signal received, if any (it stays set: every reader sees it).
pub fn termination_signal() -> Option<i32> {
    match TERMINATION.load(Ordering::SeqCst) {
        0 => None,
        sig => Some(sig),
    }
}

/// Whether SIGINT, SIGTERM or SIGHUP has arrived.
pub fn termination_requested() -> bool {
    termination_signal().is_some()
}

/// A signal's name, `SIGTERM`.
pub fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGHUP => "SIGHUP".into(),
        libc::SIGKILL => "SIGKILL".into(),
        libc::SIGSEGV => "SIGSEGV".into(),
        libc::SIGABRT => "SIGABRT".into(),
        libc::SIGTSTP => "SIGTSTP".into(),
        libc::SIGSTOP => "SIGSTOP".into(),
        libc::SIGCONT => "SIGCONT".into(),
        other => format!("signal {other}"),
    }
}

/// Whether SIGTSTP asked for a pause since the last call (the request is consumed: one pause
/// per request).
pub fn take_pause_request() -> bool {
    PAUSE_REQUESTED.swap(0, Ordering::SeqCst) != 0
}

/// Whether the process was continued (SIGCONT) since the last call: the caller was stopped for
/// an unknown time and its clocks jumped.
pub fn take_resumed() -> bool {
    let now = CONTINUES.load(Ordering::SeqCst);
    CONTINUES_SEEN.swap(now, Ordering::SeqCst) != now
}

/// Stops this process (SIGSTOP, which nothing can catch) until something continues it: the
/// shell's `fg` or `bg`, or `kill -CONT`. Returns once continued.
pub fn stop_self() {
    // SAFETY: raise has no preconditions.
    unsafe {
        libc::raise(libc::SIGSTOP);
    }
}
