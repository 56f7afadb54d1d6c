//! The signal flags (a process of its own: the signals raised here reach every thread of it).

use trifocal_runtime::signals::{
    TerminalStop, install, take_pause_request, take_resumed, termination_signal,
};

#[test]
fn a_continue_erases_no_termination_request_and_each_request_is_seen_once() {
    install(TerminalStop::Pause);
    assert_eq!(termination_signal(), None);
    // SAFETY: signals to ourselves, all handled by `install`.
    unsafe {
        libc::raise(libc::SIGTSTP);
        libc::raise(libc::SIGCONT);
    }
    assert!(take_pause_request());
    assert!(!take_pause_request(), "one pause per request");
    assert!(take_resumed());
    assert!(!take_resumed(), "one resume per continue");
    unsafe {
        libc::raise(libc::SIGHUP);
        libc::raise(libc::SIGCONT);
        libc::raise(libc::SIGTERM);
    }
    // The first termination signal stays, however often it is looked at, whatever came after
    // (iceoryx2's own handler kept only the last signal: SIGCONT erased it).
    assert_eq!(termination_signal(), Some(libc::SIGHUP));
    assert_eq!(termination_signal(), Some(libc::SIGHUP));
    assert!(take_resumed());
}
