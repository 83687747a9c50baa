//! `hil bench`: latency of the closed loop beside the limits this host imposes, all measured in
//! the same run because absolute times on a shared VM drift.
//!
//! Parts, each a histogram in nanoseconds reported as p50/p99/p99.9/p99.99/max in microseconds:
//! - host: kernel, preemption model, RT throttling, timer slack, and the timer-only 1 kHz
//!   baseline L_k = t_wake,k - (t_0 + k * T), T = 1 ms, with the count of L_k > T
//!   (`host.timer_late_over_period`) ([`host`]).
//! - ipc_limit: iceoryx2 round trip PlantState (280 B) -> ControlCommand (192 B) between two
//!   processes doing no work, through the shm-transport links, with the lockstep wait strategy
//!   and, beside it, the event wait the real-time loop blocks on ([`ipc`]).
//! - step_cost: one plant-runner step plus one controller update in process, no IPC ([`step`]).
//! - lockstep: FTP-72 over shared memory with the real binaries (`hil run`); its per-step time
//!   1 / steps_per_s against the sum of its parts measured above:
//!   ratio_to_limit = (1 / steps_per_s) / (RTT_p50 + step_p50), so 1.0 means the loop costs
//!   exactly its IPC floor plus its computation ([`runs`]).
//! - realtime: a 1 kHz run: tick lateness against the nominal release, turnaround, plant
//!   execution time per step, late commands, overruns and their longest run, loop rate.
//!
//! Output folder: bench.json (the report; `--json` prints it), one HdrHistogram V2 interval
//! log per part (`<part>.hlog`, values in ns, one tagged histogram per figure),
//! percentiles.svg, and the lockstep/ and realtime/ run directories. The benchmark asserts no
//! timing; it measures and reports, with the goals marked met or not under `goals`.

mod hist;
mod host;
mod ipc;
mod plot;
mod report;
mod runs;
mod step;

pub use host::{cpu_times, preemption_from, steal_pct};

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result};
use serde_json::{json, Map, Value};

use closed_loop::Pacing;
use shm_schema::{Strategy, STEP_NS};
use shm_transport::{WaitChoice, WaitStrategy};

use crate::BadInput;
use hist::{Percentiles, Tagged};
pub use report::utc_stamp;
use report::{goals, render_table};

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
    /// Wait strategy of the ping-pong and the lockstep run: auto, spin, yield or event (auto:
    /// spin on distinct pinned cores, yield on one core).
    #[arg(long, value_enum, default_value_t = WaitChoice::Auto)]
    pub wait: WaitChoice,
    /// Parts to run, comma-separated: host, ipc, step, lockstep, realtime (default all).
    #[arg(long, value_delimiter = ',')]
    pub parts: Vec<String>,
    /// Final busy-wait before each release of the timer baseline, us (the plant server's
    /// real-time loop spins its default 150 us).
    #[arg(long, default_value_t = 150)]
    pub spin_us: u64,
    /// SCHED_FIFO priority of the real-time run and of the timer baseline (1-99), with
    /// mlockall in the run. Default: 50 when this host permits SCHED_FIFO, else none.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Run the real-time part and the timer baseline under SCHED_OTHER even when SCHED_FIFO
    /// is permitted.
    #[arg(long, conflicts_with = "rt_priority")]
    pub no_rt: bool,
    /// Line-pressure strategy of the closed-loop parts.
    #[arg(long, value_enum, default_value_t = Strategy::Optimal)]
    pub strategy: Strategy,
    /// Echo side of the ping-pong (internal: the bench re-executes itself with it).
    #[arg(long, hide = true)]
    pub ipc_echo: Option<String>,
    /// Core index of the echo side (internal).
    #[arg(long, hide = true)]
    pub echo_core: Option<usize>,
    /// SCHED_FIFO priority of the echo side (internal).
    #[arg(long, hide = true)]
    pub echo_rt_priority: Option<i32>,
}

/// Where in FTP-72 the real-time run starts, s: past the opening idle, into the first hill,
/// so that the plant's step cost is that of driving.
const REALTIME_T0_S: f64 = 20.0;

/// SCHED_FIFO priority used when permitted and not given: mid-range, equal to the default of
/// threaded interrupt handlers on PREEMPT_RT kernels, so that it does not preempt them.
const DEFAULT_RT_PRIORITY: i32 = 50;

const PARTS: [&str; 5] = ["host", "ipc", "step", "lockstep", "realtime"];

/// How long each part runs.
#[derive(Debug, Clone, Copy)]
struct Budget {
    timer_cycles: u64,
    ipc_warmup: u64,
    ipc_rounds: u64,
    realtime_s: f64,
    /// Length of the FTP-72 slice of step-cost and lockstep, s (None: the whole cycle).
    slice_s: Option<f64>,
}

impl Budget {
    fn new(quick: bool, duration: Option<f64>) -> Self {
        if quick {
            Self {
                timer_cycles: 3_000,
                ipc_warmup: 10_000,
                ipc_rounds: 100_000,
                realtime_s: duration.unwrap_or(5.0),
                slice_s: Some(300.0),
            }
        } else {
            Self {
                timer_cycles: 30_000,
                ipc_warmup: 50_000,
                ipc_rounds: 1_000_000,
                realtime_s: duration.unwrap_or(60.0),
                slice_s: None,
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
    plot: bool,
}

/// Keeps a run's histograms that the bench reports (turnaround, plant step, command delivery,
/// tick lateness) for the logs and, where `plot` says so, the percentile plot.
fn keep_run_hists(
    kept: &mut Vec<Kept>,
    part: &'static str,
    hists: Vec<(String, hdrhistogram::Histogram<u64>)>,
    start: Duration,
    duration: Duration,
    plot: impl Fn(&str) -> bool,
) {
    const REPORTED: [&str; 4] = [
        "turnaround",
        "plant_step",
        "command_delivery",
        "tick_lateness",
    ];
    for (tag, hist) in hists {
        if let Some(tag) = REPORTED.into_iter().find(|t| *t == tag) {
            kept.push(Kept {
                part,
                tag,
                label: format!("{part} {tag}"),
                plot: plot(tag),
                hist,
                start,
                duration,
            });
        }
    }
}

/// Runs the subcommand.
pub fn main(args: Args) -> Result<ExitCode> {
    if let Some(run_id) = &args.ipc_echo {
        if args.wait == WaitChoice::Auto {
            return Err(
                BadInput("--wait auto: the echo side needs spin, yield or event".into()).into(),
            );
        }
        let wait = args.wait.resolve(false, false);
        ipc::echo(run_id, wait, args.echo_core, args.echo_rt_priority)?;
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
    let wait = args.wait.resolve(false, cores >= 2);
    let strategy = args.strategy;
    if let Some(p) = args.rt_priority {
        if !(1..=99).contains(&p) {
            return Err(BadInput(format!("--rt-priority {p}: allowed 1 to 99")).into());
        }
    }
    // The timer baseline runs under the same policy as the real-time loop it bounds.
    let rt_priority = if args.no_rt {
        None
    } else {
        let p = args.rt_priority.unwrap_or(DEFAULT_RT_PRIORITY);
        host::fifo_permitted(p).then_some(p)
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
    // A part that fails is reported with its error; the others still run.
    let mut failed: Vec<&str> = Vec::new();
    report.insert("quick".into(), json!(args.quick));

    if parts.contains(&"host") {
        let r = (|| -> Result<()> {
            let cpu0 = host::cpu_times();
            let info = host::info();
            // Core index 0 is where `hil run --pin` puts the plant server.
            let core = Some(0);
            let start = t0.elapsed();
            let tb = host::timer_baseline(
                budget.timer_cycles,
                STEP_NS,
                args.spin_us * 1_000,
                core,
                rt_priority,
            );
            let s = tb.summary();
            let mut v = serde_json::to_value(&info)?;
            let m = v.as_object_mut().context("host info is an object")?;
            m.insert("timer".into(), serde_json::to_value(&s)?);
            m.insert("timer_late_over_period".into(), json!(s.late_over_period));
            flat(m, "timer_late", &s.late);
            flat(m, "timer_sleep_overshoot", &s.sleep_overshoot);
            m.insert(
                "steal_pct".into(),
                json!(host::steal_pct(cpu0, host::cpu_times())),
            );
            report.insert("host".into(), v);
            kept.push(Kept {
                part: "host",
                tag: "timer_late",
                label: "timer lateness (sleep + spin)".into(),
                hist: tb.late,
                start,
                duration: tb.elapsed,
                plot: true,
            });
            kept.push(Kept {
                part: "host",
                tag: "timer_sleep_overshoot",
                label: "clock_nanosleep overshoot".into(),
                hist: tb.sleep_overshoot,
                start,
                duration: tb.elapsed,
                plot: false,
            });
            Ok(())
        })();
        if let Err(e) = r {
            failed.push("host");
            report.insert("host".into(), json!({ "error": format!("{e:#}") }));
        }
    }

    if parts.contains(&"ipc") {
        let r = (|| -> Result<()> {
            let cpu0 = host::cpu_times();
            // As `hil run --pin` places plant and controller: core 0 and core 1 when there are two.
            let distinct = cores >= 2;
            let placement = ipc::Placement {
                wait,
                ping_core: Some(0),
                echo_core: Some(if distinct { 1 } else { 0 }),
                // Polling under SCHED_FIFO starves the peer and is throttled: never.
                fifo_priority: None,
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
            m.insert("ping_core_id".into(), json!(pp.ping_core_id));
            m.insert("rtt".into(), serde_json::to_value(p)?);
            flat(&mut m, "rtt", &p);
            kept.push(Kept {
                part: "ipc_limit",
                tag: "rtt",
                label: format!("iceoryx2 RTT ({})", placement.wait.as_str()),
                hist: pp.rtt,
                start,
                duration: pp.elapsed,
                plot: true,
            });
            // The real-time loop blocks on events between ticks: its own floor is the event RTT.
            if wait != WaitStrategy::Event {
                let ev = ipc::Placement {
                    wait: WaitStrategy::Event,
                    ping_core: Some(0),
                    echo_core: Some(if cores >= 2 { 1 } else { 0 }),
                    // As the real-time run: SCHED_FIFO when permitted.
                    fifo_priority: rt_priority,
                };
                let start = t0.elapsed();
                let exe2 = exe.clone();
                let (w, r) = (budget.ipc_warmup / 10, budget.ipc_rounds / 10);
                let pe = std::thread::spawn(move || ipc::ping_pong(&exe2, ev, w, r))
                    .join()
                    .map_err(|_| anyhow::anyhow!("the event ping-pong thread panicked"))??;
                let p = Percentiles::of(&pe.rtt);
                m.insert("event_rtt".into(), serde_json::to_value(p)?);
                flat(&mut m, "event_rtt", &p);
                m.insert(
                    "event_round_trips_per_s".into(),
                    json!(pe.round_trips_per_s),
                );
                m.insert("event_sched_fifo_priority".into(), json!(pe.fifo_priority));
                kept.push(Kept {
                    part: "ipc_limit",
                    tag: "event_rtt",
                    label: "iceoryx2 RTT (event, the real-time wait)".into(),
                    hist: pe.rtt,
                    start,
                    duration: pe.elapsed,
                    plot: true,
                });
            }
            m.insert(
                "steal_pct".into(),
                json!(host::steal_pct(cpu0, host::cpu_times())),
            );
            report.insert("ipc_limit".into(), Value::Object(m));
            Ok(())
        })();
        if let Err(e) = r {
            failed.push("ipc_limit");
            report.insert("ipc_limit".into(), json!({ "error": format!("{e:#}") }));
        }
    }

    if parts.contains(&"step") {
        let r = (|| -> Result<()> {
            let cpu0 = host::cpu_times();
            let start = t0.elapsed();
            // On core 0, where the lockstep run pins the plant server.
            let slice = budget.slice_s;
            let sc = std::thread::spawn(move || {
                ipc::pin(Some(0));
                step::step_cost("ftp72", slice, strategy)
            })
            .join()
            .map_err(|_| anyhow::anyhow!("the step-cost thread panicked"))?
            .context("step-cost part")?;
            let mut m = Map::new();
            m.insert("cycle".into(), json!("ftp72"));
            m.insert("steps".into(), json!(sc.steps));
            m.insert("strategy".into(), json!(strategy.as_str()));
            m.insert(
                "steps_per_s".into(),
                json!(sc.steps as f64 / sc.elapsed.as_secs_f64().max(1e-9)),
            );
            for (key, h) in [
                ("step", &sc.step),
                ("plant", &sc.plant),
                ("controller", &sc.controller),
            ] {
                let p = Percentiles::of(h);
                m.insert(key.into(), serde_json::to_value(p)?);
                flat(&mut m, key, &p);
            }
            m.insert(
                "steal_pct".into(),
                json!(host::steal_pct(cpu0, host::cpu_times())),
            );
            report.insert("step_cost".into(), Value::Object(m));
            for (tag, label, h) in [
                ("step", "in-process step (plant + controller)", sc.step),
                ("plant", "plant step", sc.plant),
                ("controller", "controller update", sc.controller),
            ] {
                kept.push(Kept {
                    part: "step_cost",
                    tag,
                    label: label.into(),
                    hist: h,
                    start,
                    duration: sc.elapsed,
                    plot: tag == "step",
                });
            }
            Ok(())
        })();
        if let Err(e) = r {
            failed.push("step_cost");
            report.insert("step_cost".into(), json!({ "error": format!("{e:#}") }));
        }
    }

    if parts.contains(&"lockstep") {
        let r = (|| -> Result<()> {
            let cpu0 = host::cpu_times();
            let start = t0.elapsed();
            let dir = out.join("lockstep");
            let r = runs::hil_run(
                &exe,
                &runs::RunRequest {
                    pacing: Pacing::Lockstep,
                    strategy,
                    wait: wait.into(),
                    // Lockstep polls; never under SCHED_FIFO (RT throttling, starved peers).
                    rt_priority: None,
                    t0_s: None,
                    duration_s: budget.slice_s,
                    dir: &dir,
                },
            )
            .context("lockstep part")?;
            let sm = &r.summary;
            let steps_per_s = sm.steps_per_s;
            let mut m = Map::new();
            m.insert("run_dir".into(), json!(dir.display().to_string()));
            m.insert("exit_code".into(), json!(r.exit_code));
            m.insert("exit_reason".into(), json!(sm.exit_reason));
            m.insert("steps".into(), json!(sm.steps));
            m.insert("wall_s".into(), json!(sm.wall_s));
            m.insert("steps_per_s".into(), json!(steps_per_s));
            m.insert("wait".into(), json!(sm.wait));
            m.insert("trace_digest".into(), json!(sm.trace_digest));
            // Per-step wall time against the sum of its parts measured above in this run.
            let per_step_us = 1e6 / steps_per_s;
            let rtt = report
                .get("ipc_limit")
                .and_then(|v| v.get("rtt_p50_us"))
                .and_then(Value::as_f64);
            let cost = report
                .get("step_cost")
                .and_then(|v| v.get("step_p50_us"))
                .and_then(Value::as_f64);
            m.insert("per_step_us".into(), json!(per_step_us));
            match (rtt, cost) {
                (Some(a), Some(b)) => {
                    m.insert("limit_per_step_us".into(), json!(a + b));
                    m.insert("ratio_to_limit".into(), json!(per_step_us / (a + b)));
                }
                _ => {
                    m.insert("limit_per_step_us".into(), Value::Null);
                    m.insert("ratio_to_limit".into(), Value::Null);
                }
            }
            for (tag, key) in [
                ("turnaround", "turnaround"),
                ("plant_step", "plant_step"),
                ("command_delivery", "command_delivery"),
            ] {
                if let Some(h) = r.hist(tag) {
                    let p = Percentiles::of(h);
                    m.insert(key.into(), serde_json::to_value(p)?);
                    flat(&mut m, key, &p);
                }
            }
            // The same comparison on medians only: the loop's own per-step parts against the
            // limit's, which separates the loop's overhead from the host's stalls in the mean.
            let med = |k: &str| m.get(k).and_then(Value::as_f64);
            m.insert(
                "ratio_of_medians".into(),
                match (
                    med("turnaround_p50_us"),
                    med("plant_step_p50_us"),
                    rtt,
                    cost,
                ) {
                    (Some(t), Some(p), Some(a), Some(b)) => json!((t + p) / (a + b)),
                    _ => Value::Null,
                },
            );
            m.insert(
                "steal_pct".into(),
                json!(host::steal_pct(cpu0, host::cpu_times())),
            );
            report.insert("lockstep".into(), Value::Object(m));
            keep_run_hists(&mut kept, "lockstep", r.hists, start, r.elapsed, |t| {
                t == "turnaround"
            });
            Ok(())
        })();
        if let Err(e) = r {
            failed.push("lockstep");
            report.insert("lockstep".into(), json!({ "error": format!("{e:#}") }));
        }
    }

    if parts.contains(&"realtime") {
        let r = (|| -> Result<()> {
            let cpu0 = host::cpu_times();
            let start = t0.elapsed();
            let dir = out.join("realtime");
            let r = runs::hil_run(
                &exe,
                &runs::RunRequest {
                    pacing: Pacing::Realtime,
                    strategy,
                    wait: WaitChoice::Auto,
                    rt_priority,
                    t0_s: Some(REALTIME_T0_S),
                    duration_s: Some(budget.realtime_s),
                    dir: &dir,
                },
            )
            .context("realtime part")?;
            let sm = &r.summary;
            let (steps, wall_s) = (sm.steps as f64, sm.wall_s);
            let mut m = Map::new();
            m.insert("run_dir".into(), json!(dir.display().to_string()));
            m.insert("exit_code".into(), json!(r.exit_code));
            m.insert("exit_reason".into(), json!(sm.exit_reason));
            m.insert("cycle_t0_s".into(), json!(REALTIME_T0_S));
            m.insert("sched_fifo_priority".into(), json!(rt_priority));
            m.insert("duration_s".into(), json!(budget.realtime_s));
            m.insert("steps".into(), json!(steps as u64));
            m.insert("wall_s".into(), json!(wall_s));
            m.insert("loop_rate_hz".into(), json!(steps / wall_s));
            m.insert("wait".into(), json!(sm.wait));
            m.insert("late_commands".into(), json!(sm.late_commands));
            m.insert("stale_commands".into(), json!(sm.stale_commands));
            m.insert("failsafe_steps".into(), json!(sm.failsafe_steps));
            m.insert("overruns".into(), json!(sm.overruns));
            m.insert("overruns_source".into(), json!("summary.json"));
            m.insert("longest_overrun_run".into(), json!(sm.longest_overrun_run));
            m.insert("trace_digest".into(), json!(sm.trace_digest));
            for (tag, key) in [
                ("tick_lateness", "tick_lateness"),
                ("turnaround", "turnaround"),
                ("plant_step", "plant_step"),
                ("command_delivery", "command_delivery"),
            ] {
                if let Some(h) = r.hist(tag) {
                    let p = Percentiles::of(h);
                    m.insert(key.into(), serde_json::to_value(p)?);
                    flat(&mut m, key, &p);
                }
            }
            m.insert(
                "steal_pct".into(),
                json!(host::steal_pct(cpu0, host::cpu_times())),
            );
            report.insert("realtime".into(), Value::Object(m));
            keep_run_hists(&mut kept, "realtime", r.hists, start, r.elapsed, |t| {
                t != "command_delivery"
            });
            Ok(())
        })();
        if let Err(e) = r {
            failed.push("realtime");
            report.insert("realtime".into(), json!({ "error": format!("{e:#}") }));
        }
    }

    report.insert("failed_parts".into(), json!(failed));
    report.insert("goals".into(), goals(&report));
    report.insert("wall_s".into(), json!(t0.elapsed().as_secs_f64()));
    report.insert("out_dir".into(), json!(out.display().to_string()));
    write_outputs(&out, started, &kept, &mut report)?;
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
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("hil bench: part(s) failed: {}", failed.join(", "));
        Ok(ExitCode::from(crate::exit::FAULT))
    }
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
    report: &mut Map<String, Value>,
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
        .filter(|k| k.plot)
        .map(|k| plot::Curve {
            label: k.label.clone(),
            hist: &k.hist,
        })
        .collect();
    let svg = out.join("percentiles.svg");
    plot::write_svg(&svg, "hil bench: latency by percentile", &curves)?;
    report.insert("hlog_files".into(), Value::Object(files));
    report.insert("plot".into(), json!("percentiles.svg"));
    let path = out.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
