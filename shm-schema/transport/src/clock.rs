//! CLOCK_MONOTONIC helpers for the servers and tools (never for model code).
//!
//! Time is nanoseconds on the kernel's monotonic clock, t_ns = tv_sec * 1e9 + tv_nsec, the clock
//! that `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ...)` sleeps against, so an absolute
//! deadline k * 1 ms after a start time does not drift (POSIX clock_nanosleep(3)).

/// Now on CLOCK_MONOTONIC, in nanoseconds. A vDSO call on Linux: no system call, no allocation.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (TIMER_ABSTIME), resuming
/// after signal interruptions unless `stop` says to give up. Returns at once if the deadline
/// has passed.
pub fn sleep_until_ns(deadline_ns: u64, stop: impl Fn() -> bool) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR || stop() {
            return;
        }
    }
}

/// Sleeps until `deadline_ns - spin_ns` with clock_nanosleep, then busy-waits the rest: the
/// kernel's wake-up lateness is absorbed by the final spin.
pub fn sleep_then_spin_until_ns(deadline_ns: u64, spin_ns: u64, stop: impl Fn() -> bool) {
    if let Some(sleep_to) = deadline_ns.checked_sub(spin_ns) {
        if sleep_to > now_ns() {
            sleep_until_ns(sleep_to, &stop);
        }
    }
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// Sets this thread's timer slack (PR_SET_TIMERSLACK), so that the kernel does not coalesce
/// its wake-ups by the default 50 us. Returns false when the kernel refused.
pub fn set_timer_slack_ns(slack_ns: u64) -> bool {
    // SAFETY: prctl with PR_SET_TIMERSLACK takes one unsigned long argument and touches no memory.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack_ns as libc::c_ulong, 0, 0, 0) };
    rc == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a);
    }

    #[test]
    fn absolute_sleep_does_not_return_before_its_deadline() {
        let deadline = now_ns() + 2_000_000;
        sleep_until_ns(deadline, || false);
        assert!(now_ns() >= deadline);
        let deadline = now_ns() + 1_000_000;
        sleep_then_spin_until_ns(deadline, 200_000, || false);
        assert!(now_ns() >= deadline);
    }
}
