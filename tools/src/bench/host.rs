//! Host description and the timer-only 1 kHz baseline.
//!
//! Baseline (as cyclictest measures it): release times r_k = r_0 + k * T with T = 1 ms on
//! CLOCK_MONOTONIC. Each cycle sleeps with clock_nanosleep(TIMER_ABSTIME) until r_k - s, where s
//! is the final spin, then busy-waits until r_k. Lateness L_k = t_wake - r_k >= 0 is measured
//! against the nominal release r_k, never against the previous wake-up, so one long stall shows
//! up as lateness of every cycle it delays. Timer slack is lowered to 1 ns for the measuring
//! thread (PR_SET_TIMERSLACK), the technique the real-time loop uses. The raw sleep overshoot
//! t_sleep_return - (r_k - s) is recorded as well: it is what cyclictest alone would report.

use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use serde::Serialize;

use shm_transport::clock::{now_ns, set_timer_slack_ns, sleep_until_ns};

use super::hist::{self, Percentiles};

/// Static facts about the host that bound every real-time figure.
#[derive(Debug, Clone, Serialize)]
pub struct HostInfo {
    /// Logical CPUs this process may run on.
    pub cores: usize,
    /// `/sys/devices/system/cpu/online`.
    pub cpus_online: String,
    /// `/sys/devices/system/cpu/isolated` (empty when none).
    pub cpus_isolated: String,
    /// uname release.
    pub kernel: String,
    /// uname version (carries the PREEMPT flags).
    pub kernel_version: String,
    /// PREEMPT_RT, PREEMPT_DYNAMIC (with the active mode when readable), PREEMPT or none.
    pub preemption: String,
    /// /proc/sys/kernel/sched_rt_runtime_us (-1 = no RT throttling).
    pub sched_rt_runtime_us: Option<i64>,
    /// /proc/sys/kernel/sched_rt_period_us.
    pub sched_rt_period_us: Option<i64>,
    /// Timer slack of this process at start, ns (PR_GET_TIMERSLACK).
    pub timer_slack_ns: Option<u64>,
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

fn uname() -> (String, String) {
    // SAFETY: utsname is plain data; uname fills it and returns 0 on success.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return (String::new(), String::new());
    }
    let field = |f: &[libc::c_char]| {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    (field(&u.release), field(&u.version))
}

/// The preemption model of this host, from /sys/kernel/realtime and the uname version string.
pub fn preemption_model(version: &str) -> String {
    preemption_from(
        read_trim("/sys/kernel/realtime").as_deref(),
        read_trim("/sys/kernel/debug/sched/preempt").as_deref(),
        version,
    )
}

/// The preemption model from the contents of /sys/kernel/realtime, of
/// /sys/kernel/debug/sched/preempt (e.g. "none voluntary (full) lazy", readable only with
/// debugfs mounted) and the uname version string.
pub fn preemption_from(
    realtime: Option<&str>,
    dynamic_mode: Option<&str>,
    version: &str,
) -> String {
    if realtime == Some("1") || version.contains("PREEMPT_RT") {
        return "PREEMPT_RT".into();
    }
    if version.contains("PREEMPT_DYNAMIC") {
        let active = dynamic_mode.and_then(|m| {
            m.split_whitespace()
                .find(|w| w.starts_with('(') && w.ends_with(')'))
                .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_string())
        });
        return match active {
            Some(a) => format!("PREEMPT_DYNAMIC ({a})"),
            None => "PREEMPT_DYNAMIC".into(),
        };
    }
    if version.contains("PREEMPT") {
        return "PREEMPT".into();
    }
    "none (voluntary or server)".into()
}

/// The calling thread's timer slack in ns.
pub fn timer_slack_ns() -> Option<u64> {
    // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments and returns the slack.
    let r = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    (r >= 0).then_some(r as u64)
}

/// Reads the host description.
pub fn info() -> HostInfo {
    let (kernel, kernel_version) = uname();
    HostInfo {
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        cpus_online: read_trim("/sys/devices/system/cpu/online").unwrap_or_default(),
        cpus_isolated: read_trim("/sys/devices/system/cpu/isolated").unwrap_or_default(),
        preemption: preemption_model(&kernel_version),
        kernel,
        kernel_version,
        sched_rt_runtime_us: read_trim("/proc/sys/kernel/sched_rt_runtime_us")
            .and_then(|s| s.parse().ok()),
        sched_rt_period_us: read_trim("/proc/sys/kernel/sched_rt_period_us")
            .and_then(|s| s.parse().ok()),
        timer_slack_ns: timer_slack_ns(),
    }
}

/// Cumulative CPU time of all CPUs from the first line of /proc/stat, in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    /// user + nice + system + idle + iowait + irq + softirq + steal.
    pub total: u64,
    /// Time the hypervisor ran something else while this guest's vCPU wanted to run.
    pub steal: u64,
}

/// Parses the aggregate `cpu` line of /proc/stat.
pub fn parse_cpu_line(line: &str) -> Option<CpuTimes> {
    let mut it = line.split_whitespace();
    if it.next()? != "cpu" {
        return None;
    }
    let v: Vec<u64> = it.take(8).map(|x| x.parse().ok()).collect::<Option<_>>()?;
    if v.len() < 8 {
        return None;
    }
    Some(CpuTimes {
        total: v.iter().sum(),
        steal: v[7],
    })
}

/// The host's CPU times now, if /proc/stat is readable.
pub fn cpu_times() -> Option<CpuTimes> {
    let s = std::fs::read_to_string("/proc/stat").ok()?;
    parse_cpu_line(s.lines().next()?)
}

/// Share of CPU time stolen by the hypervisor between two readings, percent.
pub fn steal_pct(a: Option<CpuTimes>, b: Option<CpuTimes>) -> Option<f64> {
    let (a, b) = (a?, b?);
    let dt = b.total.checked_sub(a.total)?;
    (dt > 0).then(|| 100.0 * b.steal.saturating_sub(a.steal) as f64 / dt as f64)
}

/// True when this process may switch a thread to SCHED_FIFO at `priority`: tried on a scratch
/// thread that ends right after, so nothing else changes policy.
pub fn fifo_permitted(priority: i32) -> bool {
    std::thread::spawn(move || {
        shm_transport::rt::try_sched_fifo(priority) == shm_transport::rt::RtOutcome::Granted
    })
    .join()
    .unwrap_or(false)
}

/// Result of the timer baseline.
pub struct TimerBaseline {
    /// Lateness after the final spin against the nominal release, ns.
    pub late: Histogram<u64>,
    /// Raw clock_nanosleep overshoot past its own wake-up target, ns.
    pub sleep_overshoot: Histogram<u64>,
    /// Cycles more than one period late.
    pub late_over_period: u64,
    /// Period, ns.
    pub period_ns: u64,
    /// Final spin, ns.
    pub spin_ns: u64,
    /// Timer slack the loop ran with, ns (None if it could not be set).
    pub slack_ns: Option<u64>,
    /// Core id the loop was pinned to, if any.
    pub core: Option<usize>,
    /// SCHED_FIFO priority the loop ran at (None: SCHED_OTHER).
    pub fifo_priority: Option<i32>,
    /// Wall time of the measurement.
    pub elapsed: Duration,
}

/// Summary of [`TimerBaseline`] for the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct TimerSummary {
    /// Nominal period, us.
    pub period_us: f64,
    /// Final spin before each release, us.
    pub spin_us: f64,
    /// Timer slack in force during the loop, ns.
    pub timer_slack_ns: Option<u64>,
    /// Core the measuring thread was pinned to.
    pub core: Option<usize>,
    /// SCHED_FIFO priority of the measuring thread (None: SCHED_OTHER).
    pub fifo_priority: Option<i32>,
    /// Lateness against the nominal release time.
    pub late: Percentiles,
    /// clock_nanosleep overshoot before the final spin (cyclictest's raw figure).
    pub sleep_overshoot: Percentiles,
    /// Wake-ups more than one period late.
    pub late_over_period: u64,
}

impl TimerBaseline {
    /// The JSON summary.
    pub fn summary(&self) -> TimerSummary {
        TimerSummary {
            period_us: self.period_ns as f64 / 1e3,
            spin_us: self.spin_ns as f64 / 1e3,
            timer_slack_ns: self.slack_ns,
            core: self.core,
            fifo_priority: self.fifo_priority,
            late: Percentiles::of(&self.late),
            sleep_overshoot: Percentiles::of(&self.sleep_overshoot),
            late_over_period: self.late_over_period,
        }
    }
}

/// Runs `cycles` cycles of the 1 kHz timer loop on a fresh thread (so that the lowered timer
/// slack and the pinning do not leak into the caller), pinned to the `core`-th allowed core
/// when given. The sleep and the spin are shm-transport's clock primitives, as in the plant
/// server's real-time loop; the two halves are timed apart here to record the raw overshoot.
pub fn timer_baseline(
    cycles: u64,
    period_ns: u64,
    spin_ns: u64,
    core: Option<usize>,
    fifo_priority: Option<i32>,
) -> TimerBaseline {
    let run = move || {
        let pinned = core.and_then(|c| shm_transport::rt::pin_to_core(c).ok());
        let slack_ok = set_timer_slack_ns(1);
        // The thread ends with the measurement, so its policy needs no restoring.
        let fifo = fifo_priority.filter(|p| {
            shm_transport::rt::try_sched_fifo(*p) == shm_transport::rt::RtOutcome::Granted
        });
        let mut late = hist::new_ns();
        let mut overshoot = hist::new_ns();
        let mut over = 0u64;
        let t0 = Instant::now();
        // Start on a period boundary two periods ahead so the first cycle is a normal one.
        let start = (now_ns() / period_ns + 2) * period_ns;
        for k in 0..cycles {
            let release = start + k * period_ns;
            let target = release.saturating_sub(spin_ns);
            sleep_until_ns(target, || false);
            let woke = now_ns();
            let mut now = woke;
            while now < release {
                std::hint::spin_loop();
                now = now_ns();
            }
            let l = now - release;
            hist::record(&mut late, l);
            hist::record(&mut overshoot, woke.saturating_sub(target));
            if l > period_ns {
                over += 1;
            }
        }
        TimerBaseline {
            late,
            sleep_overshoot: overshoot,
            late_over_period: over,
            period_ns,
            spin_ns,
            slack_ns: if slack_ok { timer_slack_ns() } else { None },
            core: pinned,
            fifo_priority: fifo,
            elapsed: t0.elapsed(),
        }
    };
    // Invariant: the closure does not panic (no indexing, no unwrap), so join cannot fail
    // unless the thread could not be spawned, which std reports by panicking anyway.
    std::thread::spawn(run)
        .join()
        .expect("timer baseline thread does not panic")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preemption_model_is_read_from_sysfs_and_the_version_string() {
        assert_eq!(
            preemption_from(None, None, "#1 SMP PREEMPT_RT Thu"),
            "PREEMPT_RT"
        );
        assert_eq!(preemption_from(Some("1"), None, "#1 SMP"), "PREEMPT_RT");
        assert_eq!(
            preemption_from(
                None,
                Some("none voluntary (full) lazy"),
                "#1 SMP PREEMPT_DYNAMIC"
            ),
            "PREEMPT_DYNAMIC (full)"
        );
        assert_eq!(
            preemption_from(None, None, "#1 SMP PREEMPT_DYNAMIC @0"),
            "PREEMPT_DYNAMIC"
        );
        assert!(preemption_from(Some("0"), None, "#1 SMP Thu").starts_with("none"));
    }

    #[test]
    fn steal_share_is_read_from_the_eighth_cpu_field() {
        let a = parse_cpu_line("cpu  100 0 50 800 0 0 0 50 0 0").unwrap();
        let b = parse_cpu_line("cpu  200 0 100 1550 0 0 0 150 0 0").unwrap();
        assert_eq!(a.total, 1000);
        assert_eq!(a.steal, 50);
        let pct = steal_pct(Some(a), Some(b)).unwrap();
        assert!((pct - 10.0).abs() < 1e-9, "{pct}");
        assert_eq!(parse_cpu_line("cpu0 1 2 3"), None);
        assert_eq!(steal_pct(Some(a), Some(a)), None);
    }

    #[test]
    fn timer_baseline_records_one_sample_per_cycle() {
        let b = timer_baseline(20, 1_000_000, 100_000, None, None);
        assert_eq!(b.late.len(), 20);
        assert_eq!(b.sleep_overshoot.len(), 20);
        assert!(b.elapsed >= Duration::from_millis(19));
    }
}
