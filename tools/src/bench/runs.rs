//! lockstep and realtime: the closed loop over shared memory with the real binaries.
//!
//! Both parts run `hil run --transport shm` (this same executable), which spawns hil-plant and
//! hil-controller, and read what the plant server wrote into the run directory: summary.json
//! (steps, wall time, late commands) and latency.hlog (per-step histograms in ns: turnaround =
//! t_command_received - t_state_sent, plant_step = plant execution per step, tick_lateness =
//! t_release - (t_0 + k * 1 ms) in real time, command_delivery). Overruns (steps that finished
//! after their period) come from the summary when the server writes them there, otherwise from
//! the server's own report line on stderr.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hdrhistogram::Histogram;
use serde_json::Value;

use super::hist;

/// What one `hil run` left behind.
pub struct RunResult {
    /// summary.json as written by the plant server.
    pub summary: Value,
    /// latency.hlog histograms by tag, ns.
    pub hists: Vec<(String, Histogram<u64>)>,
    /// What the run printed on stderr.
    pub stderr: String,
    /// Wall time of the whole command (process start-up included).
    pub elapsed: Duration,
    /// Exit code of `hil run` (0 = a clean run).
    pub exit_code: Option<i32>,
}

impl RunResult {
    /// The histogram tagged `tag`, if the server wrote one.
    pub fn hist(&self, tag: &str) -> Option<&Histogram<u64>> {
        self.hists.iter().find(|(t, _)| t == tag).map(|(_, h)| h)
    }

    /// A number from summary.json.
    pub fn num(&self, key: &str) -> Option<f64> {
        self.summary.get(key).and_then(Value::as_f64)
    }

    /// Steps that overran their 1 ms period, and where the figure came from.
    pub fn overruns(&self) -> (Option<u64>, &'static str) {
        if let Some(v) = self.summary.get("overruns").and_then(Value::as_u64) {
            return (Some(v), "summary.json");
        }
        if let Some(v) = self
            .summary
            .get("realtime")
            .and_then(|r| r.get("overruns"))
            .and_then(Value::as_u64)
        {
            return (Some(v), "summary.json");
        }
        match overruns_from_stderr(&self.stderr) {
            Some(v) => (Some(v), "hil-plant stderr"),
            // The server reports overruns only when there are some.
            None if self.summary.get("pacing").and_then(Value::as_str) == Some("realtime") => {
                (Some(0), "hil-plant stderr (no overrun line)")
            }
            None => (None, "not reported"),
        }
    }

    /// Longest run of consecutive overrunning steps, when the server reports it.
    pub fn longest_overrun_run(&self) -> Option<u64> {
        if let Some(v) = longest_run_from_stderr(&self.stderr) {
            return Some(v);
        }
        if self.summary.get("pacing").and_then(Value::as_str) == Some("realtime")
            && overruns_from_stderr(&self.stderr).is_none()
        {
            return Some(0);
        }
        for key in [
            "max_consecutive_overruns",
            "longest_overrun_run",
            "consecutive_overruns_max",
        ] {
            if let Some(v) = self.summary.get(key).and_then(Value::as_u64) {
                return Some(v);
            }
            if let Some(v) = self
                .summary
                .get("realtime")
                .and_then(|r| r.get(key))
                .and_then(Value::as_u64)
            {
                return Some(v);
            }
        }
        None
    }
}

/// Parses hil-plant's "N step(s) overran their 1 ms period" line.
pub fn overruns_from_stderr(stderr: &str) -> Option<u64> {
    stderr.lines().find_map(|l| {
        let rest = l.trim().strip_prefix("hil-plant: ")?;
        let (n, tail) = rest.split_once(' ')?;
        tail.starts_with("step(s) overran")
            .then(|| n.parse().ok())?
    })
}

/// Parses the "(longest run N)" part of hil-plant's overrun line.
pub fn longest_run_from_stderr(stderr: &str) -> Option<u64> {
    stderr.lines().find_map(|l| {
        let l = l.trim();
        if !(l.starts_with("hil-plant: ") && l.contains("step(s) overran")) {
            return None;
        }
        let rest = l.split_once("(longest run ")?.1;
        rest.trim_end_matches(')').trim().parse().ok()
    })
}

/// Options of one closed-loop run.
pub struct RunRequest<'a> {
    /// lockstep or realtime.
    pub pacing: &'a str,
    /// existing or optimal.
    pub strategy: &'a str,
    /// Wait strategy passed to both processes (auto lets the run choose).
    pub wait: &'a str,
    /// Slice start, s (None: 0).
    pub t0_s: Option<f64>,
    /// Slice length, s (None: to the end of the cycle).
    pub duration_s: Option<f64>,
    /// SCHED_FIFO priority for both processes, with mlockall (None: neither).
    pub rt_priority: Option<i32>,
    /// Run directory.
    pub dir: &'a Path,
}

/// Runs `exe run --transport shm ...` and reads its run directory.
pub fn hil_run(exe: &Path, req: &RunRequest) -> Result<RunResult> {
    let run_id = format!("bench-{}-{}", req.pacing, std::process::id());
    let mut cmd = Command::new(exe);
    cmd.args(["run", "--transport", "shm", "--cycle", "ftp72"])
        .args([
            "--pacing",
            req.pacing,
            "--strategy",
            req.strategy,
            "--wait",
            req.wait,
        ])
        .args([
            "--trace-decimation",
            "0",
            "--pin",
            "--json",
            "--run-id",
            &run_id,
        ])
        .arg("--out")
        .arg(req.dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(p) = req.rt_priority {
        cmd.args(["--rt-priority", &p.to_string(), "--mlock"]);
    }
    if let Some(t0) = req.t0_s {
        cmd.args(["--t0", &t0.to_string()]);
    }
    if let Some(d) = req.duration_s {
        cmd.args(["--duration", &d.to_string()]);
    }
    let t0 = Instant::now();
    let out = cmd
        .output()
        .with_context(|| format!("running {} run", exe.display()))?;
    let elapsed = t0.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let summary_path = req.dir.join("summary.json");
    // A run that ended in a fault (e.g. a fail-safe episode on a loaded host) still wrote its
    // summary and histograms: report it with its exit status rather than fail the bench.
    if !out.status.success() && !summary_path.exists() {
        bail!(
            "hil run --pacing {} exited with {} and wrote no summary: {}",
            req.pacing,
            out.status,
            stderr.trim()
        );
    }
    let summary: Value = match std::fs::read_to_string(&summary_path) {
        Ok(s) => serde_json::from_str(&s)
            .with_context(|| format!("{} is not JSON", summary_path.display()))?,
        Err(_) => serde_json::from_slice(&out.stdout)
            .context("hil run --json printed no summary object")?,
    };
    let hlog = req.dir.join("latency.hlog");
    let hists = if hlog.exists() {
        hist::read_hlog(&hlog)?
    } else {
        Vec::new()
    };
    Ok(RunResult {
        summary,
        hists,
        stderr,
        elapsed,
        exit_code: out.status.code(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrun_count_is_read_from_the_server_line() {
        let e = "hil-plant: pinned to core 0\nhil-plant: 17 step(s) overran their 1 ms period\n";
        assert_eq!(overruns_from_stderr(e), Some(17));
        assert_eq!(overruns_from_stderr("hil-plant: pinned to core 0"), None);
        let e = "hil-plant: 17 step(s) overran their 1 ms period (longest run 4)\n";
        assert_eq!(overruns_from_stderr(e), Some(17));
        assert_eq!(longest_run_from_stderr(e), Some(4));
        assert_eq!(longest_run_from_stderr("hil-plant: pinned to core 0"), None);
    }
}
