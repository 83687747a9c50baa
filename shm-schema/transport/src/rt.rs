//! Core pinning and real-time scheduling, each used when permitted and reported when not.
//!
//! SCHED_FIFO busy loops are throttled by the kernel (sched_rt_runtime_us, 950 ms of every
//! 1000 ms by default) and starve a SCHED_OTHER peer on the same core, so a process that gets
//! SCHED_FIFO must block (event waits) rather than spin: see [`crate::WaitStrategy::under_fifo`].

/// Number of cores this process may run on.
pub fn core_count() -> usize {
    core_affinity::get_core_ids()
        .map(|c| c.len())
        .unwrap_or(1)
        .max(1)
}

/// Pins the calling thread to the `index`-th core this process may run on.
pub fn pin_to_core(index: usize) -> Result<usize, String> {
    let cores = core_affinity::get_core_ids()
        .ok_or_else(|| "cannot read the CPU affinity mask".to_string())?;
    let core = cores.get(index).ok_or_else(|| {
        format!(
            "core index {index} does not exist; allowed: 0 to {}",
            cores.len().saturating_sub(1)
        )
    })?;
    if core_affinity::set_for_current(*core) {
        Ok(core.id)
    } else {
        Err(format!("sched_setaffinity to core {} was refused", core.id))
    }
}

/// Outcome of a real-time request, for a one-line report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RtOutcome {
    /// Granted.
    Granted,
    /// Refused by the kernel, with the reason to show the user.
    Refused(String),
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=99).
pub fn try_sched_fifo(priority: i32) -> RtOutcome {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        RtOutcome::Granted
    } else {
        let err = std::io::Error::last_os_error();
        RtOutcome::Refused(format!(
            "SCHED_FIFO priority {priority} not permitted ({err}); needs CAP_SYS_NICE or an \
             RLIMIT_RTPRIO >= {priority} (ulimit -r); continuing under SCHED_OTHER"
        ))
    }
}

/// Locks current and future pages in RAM (mlockall), so that no page fault stalls a step.
pub fn try_mlockall() -> RtOutcome {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        RtOutcome::Granted
    } else {
        let err = std::io::Error::last_os_error();
        RtOutcome::Refused(format!(
            "mlockall not permitted ({err}); needs CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK \
             (ulimit -l); pages may fault during the run"
        ))
    }
}

/// Real-time set-up of one process from its flags: pin to `pin_core`, lock memory when `mlock`,
/// request SCHED_FIFO at `rt_priority`. What the host refuses is reported on stderr under
/// `who` and the process goes on without it; a flag out of range is an error (bad input).
/// Returns whether SCHED_FIFO was granted.
pub fn apply_process_setup(
    who: &str,
    pin_core: Option<usize>,
    mlock: bool,
    rt_priority: Option<i32>,
) -> Result<bool, String> {
    if let Some(core) = pin_core {
        let id = pin_to_core(core).map_err(|e| format!("--pin-core: {e}"))?;
        crate::say!("{who}: pinned to core {id}");
    }
    if mlock {
        if let RtOutcome::Refused(m) = try_mlockall() {
            crate::say!("{who}: {m}");
        }
    }
    let Some(p) = rt_priority else {
        return Ok(false);
    };
    if !(1..=99).contains(&p) {
        return Err(format!("--rt-priority {p}: allowed 1 to 99"));
    }
    match try_sched_fifo(p) {
        RtOutcome::Granted => Ok(true),
        RtOutcome::Refused(m) => {
            crate::say!("{who}: {m}");
            Ok(false)
        }
    }
}

/// A process's real-time placement as both binaries take it on their command lines.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct ProcessPlacement {
    /// Pin to this core index.
    #[cfg_attr(feature = "clap", arg(long))]
    pub pin_core: Option<usize>,
    /// True when the peer process is pinned to another core (lets `--wait auto` choose spin).
    #[cfg_attr(feature = "clap", arg(long))]
    pub peer_on_other_core: bool,
    /// Request SCHED_FIFO at this priority (1-99); polling waits then become event waits.
    #[cfg_attr(feature = "clap", arg(long))]
    pub rt_priority: Option<i32>,
    /// Lock all pages in RAM (mlockall).
    #[cfg_attr(feature = "clap", arg(long))]
    pub mlock: bool,
}

impl ProcessPlacement {
    /// True when this process and its peer are pinned to distinct cores.
    pub fn pinned_apart(&self) -> bool {
        self.pin_core.is_some() && self.peer_on_other_core
    }

    /// Applies it ([`apply_process_setup`]); returns whether SCHED_FIFO was granted.
    pub fn apply(&self, who: &str) -> Result<bool, String> {
        apply_process_setup(who, self.pin_core, self.mlock, self.rt_priority)
    }
}
