//! `hil bench`: latency of the closed loop beside the limits this host imposes, all measured in
//! the same run because absolute times on a shared VM drift.
//!
//! Parts, each a histogram in nanoseconds reported as p50/p99/p99.9/p99.99/max in microseconds:
//! - host: kernel, preemption model, RT throttling, timer slack, and the timer-only 1 kHz
//!   baseline L_k = t_wake,k - (t_0 + k * T), T = 1 ms ([`host`]).
//! - ipc_limit: iceoryx2 round trip PlantState -> ControlCommand between two processes with no
//!   work on either side ([`ipc`]).
//! - step_cost: one plant step plus one controller update in process, no IPC.
//! - lockstep: a full FTP-72 over shared memory with the real binaries; its steps/s against the
//!   limit 1 / (RTT_p50 + step_p50), reported as ratio_to_limit = (1 / steps_per_s) /
//!   (RTT_p50 + step_p50), so 1.0 means the loop costs exactly the sum of its parts.
//! - realtime: a 1 kHz run: tick lateness against the nominal release, turnaround, plant
//!   execution time, late commands, overruns.
//!
//! The benchmark asserts no timing; it measures and reports.

mod hist;
mod host;
mod ipc;
mod plot;

pub use host::preemption_from;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result};
use serde_json::{json, Map, Value};

use shm_transport::WaitStrategy;

use crate::BadInput;
use hist::{Percentiles, Tagged};

/// Options of `hil bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (default runs/bench-<UTC time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Shorten every part so that the whole bench finishes within 60 s.
    #[arg(long)]
    pub quick: bool,
    /// Print the results as JSON on stdout (the table goes to stderr).
    #[arg(long)]
    pub json: bool,
    /// Length of the real-time run, s (default 60, 5 with --quick).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Wait strategy of the ping-pong: auto, spin, yield or event.
    #[arg(long, default_value = "auto")]
    pub wait: String,
    /// Parts to run, comma-separated: host, ipc, step, lockstep, realtime (default all).
    #[arg(long, value_delimiter = ',')]
    pub parts: Vec<String>,
    /// Final busy-wait before each timer release, us (the real-time loop's technique).
    #[arg(long, default_value_t = 150)]
    pub spin_us: u64,
    /// Echo side of the ping-pong (internal: the bench re-executes itself with it).
    #[arg(long, hide = true)]
    pub ipc_echo: Option<String>,
    /// Core index of the echo side (internal).
    #[arg(long, hide = true)]
    pub echo_core: Option<usize>,
}

const PARTS: [&str; 5] = ["host", "ipc", "step", "lockstep", "realtime"];

/// How long each part runs.
#[derive(Debug, Clone, Copy)]
struct Budget {
    timer_cycles: u64,
    ipc_warmup: u64,
    ipc_rounds: u64,
    realtime_s: f64,
}

impl Budget {
    fn new(quick: bool, duration: Option<f64>) -> Self {
        if quick {
            Self {
                timer_cycles: 3_000,
                ipc_warmup: 10_000,
                ipc_rounds: 100_000,
                realtime_s: duration.unwrap_or(5.0),
            }
        } else {
            Self {
                timer_cycles: 30_000,
                ipc_warmup: 50_000,
                ipc_rounds: 1_000_000,
                realtime_s: duration.unwrap_or(60.0),
            }
        }
    }
}

/// A histogram kept for the log files and the plot.
struct Kept {
    part: &'static str,
    tag: &'static str,
    label: String,
    hist: hdrhistogram::Histogram<u64>,
    start: Duration,
    duration: Duration,
}

/// Runs the subcommand.
pub fn main(args: Args) -> Result<ExitCode> {
    if let Some(run_id) = &args.ipc_echo {
        let wait = WaitStrategy::parse(&args.wait).ok_or_else(|| {
            BadInput(format!(
                "--wait '{}': allowed spin, yield, event",
                args.wait
            ))
        })?;
        ipc::echo(run_id, wait, args.echo_core)?;
        return Ok(ExitCode::SUCCESS);
    }
    let parts: Vec<&str> = if args.parts.is_empty() {
        PARTS.to_vec()
    } else {
        let mut v = Vec::new();
        for p in &args.parts {
            let p = PARTS
                .iter()
                .find(|q| **q == p.as_str())
                .ok_or_else(|| BadInput(format!("--parts '{p}': allowed {}", PARTS.join(", "))))?;
            v.push(*p);
        }
        v
    };
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0 && d <= 86_400.0) {
            return Err(BadInput(format!("--duration {d}: allowed 0 < s <= 86400")).into());
        }
    }
    if args.spin_us > 900 {
        return Err(BadInput(format!(
            "--spin-us {}: allowed 0 to 900 (below the 1 ms period)",
            args.spin_us
        ))
        .into());
    }
    let cores = host::info().cores;
    // The lockstep loop's automatic choice: spin only on distinct pinned cores.
    let wait = match args.wait.as_str() {
        "auto" => shm_transport::choose_wait(false, cores >= 2),
        w => WaitStrategy::parse(w)
            .ok_or_else(|| BadInput(format!("--wait '{w}': allowed auto, spin, yield, event")))?,
    };
    let budget = Budget::new(args.quick, args.duration);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/bench-{}", utc_stamp(SystemTime::now()))));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let exe = std::env::current_exe().context("locating the hil binary")?;

    let started = SystemTime::now();
    let t0 = std::time::Instant::now();
    let mut report = Map::new();
    let mut kept: Vec<Kept> = Vec::new();
    report.insert("quick".into(), json!(args.quick));

    if parts.contains(&"host") {
        let info = host::info();
        let core = if cores >= 2 { Some(cores - 1) } else { None };
        let start = t0.elapsed();
        let tb = host::timer_baseline(
            budget.timer_cycles,
            1_000_000,
            args.spin_us * 1_000,
            core.and_then(|c| core_id(c)),
        );
        let s = tb.summary();
        let mut v = serde_json::to_value(&info)?;
        let m = v.as_object_mut().context("host info is an object")?;
        m.insert("timer".into(), serde_json::to_value(&s)?);
        m.insert("timer_late_over_period".into(), json!(s.late_over_period));
        flat(m, "timer_late", &s.late);
        flat(m, "timer_sleep_overshoot", &s.sleep_overshoot);
        report.insert("host".into(), v);
        kept.push(Kept {
            part: "host",
            tag: "timer_late",
            label: "timer lateness (sleep + spin)".into(),
            hist: tb.late,
            start,
            duration: tb.elapsed,
        });
        kept.push(Kept {
            part: "host",
            tag: "timer_sleep_overshoot",
            label: "clock_nanosleep overshoot".into(),
            hist: tb.sleep_overshoot,
            start,
            duration: tb.elapsed,
        });
    }

    if parts.contains(&"ipc") {
        // Yield hands the one core back and forth; spin and event use a core each.
        let distinct = cores >= 2 && wait != WaitStrategy::Yield;
        let placement = ipc::Placement {
            wait,
            ping_core: Some(0),
            echo_core: Some(if distinct { 1 } else { 0 }),
        };
        let start = t0.elapsed();
        let exe2 = exe.clone();
        let (w, r) = (budget.ipc_warmup, budget.ipc_rounds);
        let pp = std::thread::spawn(move || ipc::ping_pong(&exe2, placement, w, r))
            .join()
            .map_err(|_| anyhow::anyhow!("the ping-pong thread panicked"))??;
        let p = Percentiles::of(&pp.rtt);
        let mut m = Map::new();
        m.insert("wait".into(), json!(placement.wait.as_str()));
        m.insert("ping_core_index".into(), json!(placement.ping_core));
        m.insert("echo_core_index".into(), json!(placement.echo_core));
        m.insert(
            "state_bytes".into(),
            json!(std::mem::size_of::<shm_schema::PlantState>()),
        );
        m.insert(
            "command_bytes".into(),
            json!(std::mem::size_of::<shm_schema::ControlCommand>()),
        );
        m.insert("round_trips_per_s".into(), json!(pp.round_trips_per_s));
        m.insert("rtt".into(), serde_json::to_value(p)?);
        flat(&mut m, "rtt", &p);
        report.insert("ipc_limit".into(), Value::Object(m));
        kept.push(Kept {
            part: "ipc_limit",
            tag: "rtt",
            label: format!("iceoryx2 RTT ({})", placement.wait.as_str()),
            hist: pp.rtt,
            start,
            duration: pp.elapsed,
        });
    }

    report.insert("wall_s".into(), json!(t0.elapsed().as_secs_f64()));
    write_outputs(&out, started, &kept, &report)?;
    let table = render_table(&report);
    if args.json {
        eprint!("{table}");
        let mut stdout = std::io::stdout().lock();
        serde_json::to_writer_pretty(&mut stdout, &Value::Object(report))?;
        writeln!(stdout)?;
    } else {
        print!("{table}");
        println!("results in {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn core_id(index: usize) -> Option<usize> {
    core_affinity::get_core_ids()?.get(index).map(|c| c.id)
}

/// Adds `<prefix>_p50_us` .. `<prefix>_max_us` flat keys beside the nested object.
fn flat(m: &mut Map<String, Value>, prefix: &str, p: &Percentiles) {
    m.insert(format!("{prefix}_p50_us"), json!(p.p50_us));
    m.insert(format!("{prefix}_p99_us"), json!(p.p99_us));
    m.insert(format!("{prefix}_p99_9_us"), json!(p.p99_9_us));
    m.insert(format!("{prefix}_p99_99_us"), json!(p.p99_99_us));
    m.insert(format!("{prefix}_max_us"), json!(p.max_us));
}

fn write_outputs(
    out: &Path,
    started: SystemTime,
    kept: &[Kept],
    report: &Map<String, Value>,
) -> Result<()> {
    let mut parts: Vec<&str> = kept.iter().map(|k| k.part).collect();
    parts.dedup();
    let mut files = Map::new();
    for part in parts {
        let tagged: Vec<Tagged> = kept
            .iter()
            .filter(|k| k.part == part)
            .map(|k| Tagged {
                tag: k.tag,
                hist: &k.hist,
                start: k.start,
                duration: k.duration,
            })
            .collect();
        let path = out.join(format!("{part}.hlog"));
        hist::write_hlog(&path, &format!("hil bench part {part}"), started, &tagged)?;
        files.insert(
            part.to_string(),
            json!(path.file_name().map(|f| f.to_string_lossy().into_owned())),
        );
    }
    let curves: Vec<plot::Curve> = kept
        .iter()
        .map(|k| plot::Curve {
            label: k.label.clone(),
            hist: &k.hist,
        })
        .collect();
    let svg = out.join("percentiles.svg");
    plot::write_svg(&svg, "hil bench: latency by percentile", &curves)?;
    let mut full = report.clone();
    full.insert("hlog_files".into(), Value::Object(files));
    full.insert("plot".into(), json!("percentiles.svg"));
    let path = out.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(&Value::Object(full))?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn render_table(report: &Map<String, Value>) -> String {
    let mut s = String::new();
    let rows: [(&str, &str, &str); 2] = [
        ("host", "timer", "timer lateness"),
        ("ipc_limit", "rtt", "ipc RTT"),
    ];
    s.push_str(&format!(
        "{:<28} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        "figure (us)", "count", "p50", "p99", "p99.9", "p99.99", "max"
    ));
    for (part, key, label) in rows {
        let Some(p) = report.get(part) else { continue };
        let v = if key == "timer" {
            p.get("timer").and_then(|t| t.get("late"))
        } else {
            p.get(key)
        };
        if let Some(v) = v {
            let f = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            s.push_str(&format!(
                "{:<28} {:>9} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2}\n",
                label,
                f("count"),
                f("p50_us"),
                f("p99_us"),
                f("p99_9_us"),
                f("p99_99_us"),
                f("max_us")
            ));
        }
    }
    s
}

/// `YYYYmmdd-HHMMSS` in UTC.
fn utc_stamp(t: SystemTime) -> String {
    let secs = t
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamp_formats_the_civil_date() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_781_318_400 + 3_723);
        assert_eq!(utc_stamp(t), "20260613-010203");
    }
}
