//! Termination requests (SIGINT, SIGTERM, SIGHUP) as a flag the run loops poll.
//!
//! The handler only stores into an atomic, which is async-signal-safe; the loops check the flag
//! between steps and finish the run in order (summary, trace flush) instead of dying mid-write.
//! SIGHUP (a closed terminal or session) is a termination request like the other two.

use std::sync::atomic::{AtomicI32, Ordering};

static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the SIGINT, SIGTERM and SIGHUP handlers. Call once at start-up.
pub fn install_termination_handler() {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: the sigaction struct is zero-initialised then filled; the handler only does an
        // atomic store, which is async-signal-safe.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// The signal number received (SIGINT, SIGTERM or SIGHUP), or None.
#[inline]
pub fn termination_signal() -> Option<i32> {
    match SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// Name of a signal number for messages.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        libc::SIGKILL => "SIGKILL",
        _ => "signal",
    }
}
