//! hil-plant: the 1 kHz plant server. Publishes PlantState k over iceoryx2, waits for
//! ControlCommand k, integrates one step; writes the run directory at the end, whatever the end.
//!
//! Exit codes: 0 the cycle completed; 1 a fault (controller lost, transport failure); 2 bad
//! input (config, cycle or argument); 130 interrupted by SIGINT or SIGTERM (summary written).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use plant::output::{self, LatencyHistogram, TraceWriter};
use plant::runner::{PlantRunner, RunInfo, RunnerInputs, RunnerSetup, SocCorrection};
use shm_schema::{ServiceNames, STEP_NS};
use shm_transport::clock::{now_ns, set_timer_slack_ns, sleep_then_spin_until_ns};
use shm_transport::rt;
use shm_transport::signal::{install_termination_handler, signal_name, termination_signal};
use shm_transport::{PlantLink, Received, WaitStrategy};

const EXIT_FAULT: u8 = 1;
const EXIT_BAD_INPUT: u8 = 2;
const EXIT_INTERRUPTED: u8 = 130;

/// Steps between two dead-peer checks while fail-safe.
const PEER_CHECK_STEPS: u64 = 20;

/// The HIL plant server.
#[derive(Parser, Debug)]
#[command(name = "hil-plant", version, about)]
struct Args {
    /// Run id; namespaces the iceoryx2 services.
    #[arg(long)]
    run_id: String,
    /// Drive cycle: `ftp72` or a CSV path (time_s,speed_kmh).
    #[arg(long, default_value = "ftp72")]
    cycle: String,
    /// Slice start, s.
    #[arg(long)]
    t0: Option<f64>,
    /// Slice end, s.
    #[arg(long)]
    t1: Option<f64>,
    /// Slice length from t0, s (instead of --t1).
    #[arg(long)]
    duration: Option<f64>,
    /// lockstep (as fast as possible, deterministic) or realtime (1 ms absolute deadlines).
    #[arg(long, default_value = "lockstep")]
    pacing: String,
    /// spin, yield or event; auto: event in realtime, spin when pinned, else yield.
    #[arg(long, default_value = "auto")]
    wait: String,
    /// Pin the stepping thread to this core index.
    #[arg(long)]
    pin_core: Option<usize>,
    /// True when the controller is pinned to another core (lets auto choose spin).
    #[arg(long)]
    peer_on_other_core: bool,
    /// Request SCHED_FIFO at this priority (1-99); polling waits then become event waits.
    #[arg(long)]
    rt_priority: Option<i32>,
    /// Lock all pages in RAM (mlockall).
    #[arg(long)]
    mlock: bool,
    /// Run directory.
    #[arg(long)]
    out: PathBuf,
    /// Keep every N-th step in trace.csv (1 = full 1 kHz, 0 = no trace).
    #[arg(long, default_value_t = 100)]
    trace_decimation: u64,
    /// No good command within this many ms sends the plant fail-safe.
    #[arg(long, default_value_t = 100)]
    watchdog_ms: u64,
    /// Give up after this long in fail-safe without the controller coming back, ms.
    #[arg(long, default_value_t = 2000)]
    failsafe_hold_ms: u64,
    /// Realtime: the command must be there this long after the step's deadline, us.
    #[arg(long, default_value_t = 800)]
    budget_us: u64,
    /// Realtime: spin the last part of each sleep, us.
    #[arg(long, default_value_t = 150)]
    final_spin_us: u64,
    /// How long to wait for the controller to connect, ms.
    #[arg(long, default_value_t = 15000)]
    connect_timeout_ms: u64,
    /// Plant configuration folder or plant.toml (default: built in).
    #[arg(long)]
    plant_config: Option<PathBuf>,
    /// Runner configuration (SOC correction; default: built in).
    #[arg(long)]
    runner_config: Option<PathBuf>,
    /// Strategy label for the summary (the controller decides the strategy).
    #[arg(long, default_value = "existing")]
    strategy: String,
    /// Print `connected` and `progress <step> <total>` lines on stdout for an orchestrator.
    #[arg(long)]
    progress: bool,
}

fn main() -> ExitCode {
    install_termination_handler();
    shm_transport::quiet_iceoryx2_logs();
    let args = Args::parse();
    match run(args) {
        Ok(code) => code,
        Err(Failure::BadInput(e)) => {
            eprintln!("hil-plant: bad input: {e:#}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
        Err(Failure::Fault(e)) => {
            eprintln!("hil-plant: fault: {e:#}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

enum Failure {
    BadInput(anyhow::Error),
    Fault(anyhow::Error),
}

fn bad(e: impl Into<anyhow::Error>) -> Failure {
    Failure::BadInput(e.into())
}

fn fault(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Fault(e.into())
}

struct Setup {
    runner: PlantRunner,
    soc: SocCorrection,
    info: RunInfo,
    realtime: bool,
}

fn setup(args: &Args) -> Result<Setup, Failure> {
    let realtime = match args.pacing.as_str() {
        "lockstep" => false,
        "realtime" => true,
        other => {
            return Err(bad(anyhow::anyhow!(
                "--pacing '{other}': allowed lockstep or realtime"
            )))
        }
    };
    if let Err(e) = ServiceNames::for_run(&args.run_id) {
        return Err(bad(anyhow::anyhow!("--run-id: {e}")));
    }
    let inputs = RunnerInputs {
        plant_config: args.plant_config.clone(),
        runner_config: args.runner_config.clone(),
        cycle: args.cycle.clone(),
        t0_s: args.t0,
        t1_s: args.t1,
        duration_s: args.duration,
    };
    // Consecutive steps without a good command (missing or rejected) before fail-safe. A
    // lockstep server also trips the watchdog on wall time while waiting for one command.
    let watchdog_steps = (args.watchdog_ms * 1_000_000 / STEP_NS).max(1);
    let RunnerSetup {
        runner,
        soc,
        t0_s,
        t1_s,
    } = RunnerSetup::build(&inputs, ServiceNames::run_tag(&args.run_id), watchdog_steps)
        .map_err(bad)?;
    let info = RunInfo {
        run_id: args.run_id.clone(),
        strategy: args.strategy.clone(),
        pacing: args.pacing.clone(),
        transport: "shm".into(),
        cycle: args.cycle.clone(),
        t0_s,
        t1_s,
        trace_decimation: args.trace_decimation,
        ..RunInfo::default()
    };
    Ok(Setup {
        runner,
        soc,
        info,
        realtime,
    })
}

fn choose_wait(args: &Args, realtime: bool, fifo: bool) -> Result<WaitStrategy, Failure> {
    let w = match args.wait.as_str() {
        "auto" => {
            shm_transport::choose_wait(realtime, args.pin_core.is_some() && args.peer_on_other_core)
        }
        s => WaitStrategy::parse(s).ok_or_else(|| {
            bad(anyhow::anyhow!(
                "--wait '{s}': allowed spin, yield, event or auto"
            ))
        })?,
    };
    if fifo && w != WaitStrategy::Event {
        eprintln!("hil-plant: SCHED_FIFO granted: waiting on events instead of {w} polling");
        return Ok(w.under_fifo());
    }
    Ok(w)
}

fn run(args: Args) -> Result<ExitCode, Failure> {
    let Setup {
        mut runner,
        soc,
        mut info,
        realtime,
    } = setup(&args)?;
    output::create_run_dir(&args.out).map_err(bad)?;
    let mut writer =
        TraceWriter::start(&args.out.join("trace.csv"), args.trace_decimation).map_err(fault)?;

    let fifo = rt::apply_process_setup("hil-plant", args.pin_core, args.mlock, args.rt_priority)
        .map_err(|e| bad(anyhow::anyhow!(e)))?;
    let wait = choose_wait(&args, realtime, fifo)?;
    info.wait = wait.as_str().into();
    if realtime && !set_timer_slack_ns(1) {
        eprintln!("hil-plant: PR_SET_TIMERSLACK refused; timer wake-ups may be up to 50 us late");
    }

    match shm_transport::cleanup_stale_resources() {
        Ok((cleaned, failed)) if cleaned + failed > 0 => {
            eprintln!("hil-plant: removed stale resources of {cleaned} dead node(s), {failed} could not be removed")
        }
        Ok(_) => {}
        Err(e) => eprintln!("hil-plant: stale-resource cleanup skipped: {e}"),
    }
    let mut link = PlantLink::open_plant(&args.run_id, wait)
        .with_context(|| format!("opening the plant end of run '{}'", args.run_id))
        .map_err(fault)?;
    if let Err(e) = link.wait_for_peer(Duration::from_millis(args.connect_timeout_ms)) {
        let (reason, code) = match e {
            shm_transport::TransportError::Interrupted(s) => {
                (format!("interrupted:{}", signal_name(s)), EXIT_INTERRUPTED)
            }
            _ => ("controller_not_connected".to_string(), EXIT_FAULT),
        };
        info.exit_reason = reason;
        info.exit_detail = format!("before step 0: {e}");
        return finish(&args, runner, writer, info, &soc, &[], code);
    }
    if args.progress {
        println!("connected");
        let _ = std::io::stdout().flush();
    }

    let progress = Arc::new(AtomicU64::new(0));
    let stop_progress = Arc::new(AtomicBool::new(false));
    let progress_thread = args.progress.then(|| {
        let p = progress.clone();
        let stop = stop_progress.clone();
        let total = runner.total_steps();
        std::thread::spawn(move || {
            let mut out = std::io::stdout();
            while !stop.load(Ordering::Relaxed) {
                let _ = writeln!(out, "progress {} {}", p.load(Ordering::Relaxed), total);
                let _ = out.flush();
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    });

    let mut turnaround = LatencyHistogram::new("turnaround");
    let mut cmd_delivery = LatencyHistogram::new("command_delivery");
    let mut step_exec = LatencyHistogram::new("plant_step");
    let mut lateness = LatencyHistogram::new("tick_lateness");
    let mut stale = 0u64;
    let mut overruns = 0u64;
    let (mut overrun_run, mut longest_overrun_run) = (0u64, 0u64);
    let watchdog_ns = args.watchdog_ms * 1_000_000;
    let hold_ns = args.failsafe_hold_ms * 1_000_000;
    let budget_ns = args.budget_us * 1_000;
    let spin_ns = args.final_spin_us * 1_000;
    let mut failsafe_since_ns: Option<u64> = None;
    let mut exit_reason = "completed".to_string();
    let mut exit_detail = String::new();
    let mut code = 0u8;

    let t_start = now_ns();
    // Real-time ticks start 2 ms after connection, so that the first deadline is in the future.
    let tick0 = t_start + 2 * STEP_NS;
    let mut last_good_ns = t_start;
    let mut last_good_step: Option<u64> = None;
    // Lockstep publishes state k+1 as soon as step k is integrated and does the step's
    // bookkeeping (trace row, digest, histograms) while the controller works on it.
    let mut published: Option<(u64, u64)> = None;
    while !runner.done() {
        if let Some(sig) = termination_signal() {
            exit_reason = format!("interrupted:{}", signal_name(sig));
            exit_detail = format!(
                "{} received at step {}",
                signal_name(sig),
                runner.step_index()
            );
            code = EXIT_INTERRUPTED;
            break;
        }
        let k = runner.step_index();
        let deadline_k = tick0 + k * STEP_NS;
        let t_sent = match published.take() {
            Some((step, t)) if step == k => t,
            _ => {
                if realtime {
                    sleep_then_spin_until_ns(deadline_k, spin_ns, || {
                        termination_signal().is_some()
                    });
                    lateness.record(now_ns().saturating_sub(deadline_k));
                }
                match publish(&mut runner, &link) {
                    Ok(t) => t,
                    Err(e) => {
                        exit_reason = "transport_error".into();
                        exit_detail = format!("sending state {k}: {e}");
                        code = EXIT_FAULT;
                        break;
                    }
                }
            }
        };
        let wait_until = if realtime {
            deadline_k + budget_ns
        } else if runner.in_failsafe() {
            // Fail-safe in lockstep: the world runs at 1 ms per step while waiting.
            t_sent + STEP_NS
        } else {
            t_sent + watchdog_ns
        };
        let received = match link.receive_command(k, wait_until, &mut stale) {
            Ok(r) => r,
            Err(e) => {
                exit_reason = "transport_error".into();
                exit_detail = format!("receiving command {k}: {e}");
                code = EXIT_FAULT;
                break;
            }
        };
        let t_exec = now_ns();
        match received {
            Received::Sample(cmd) => {
                turnaround.record(t_exec - t_sent);
                cmd_delivery.record(t_exec.saturating_sub(cmd.header.send_time_ns));
                let was_failsafe = runner.in_failsafe();
                let rejected_before = runner.rejections().total();
                runner.apply_command(Some(&cmd));
                if !runner.in_failsafe() && runner.rejections().total() == rejected_before {
                    last_good_ns = t_exec;
                    last_good_step = Some(k);
                    if was_failsafe {
                        failsafe_since_ns = None;
                        eprintln!("hil-plant: good commands resumed at step {k}; fail-safe left");
                    }
                }
            }
            Received::Timeout => {
                // Lockstep: the wait itself was the watchdog. Real time: the step's budget
                // passed; the watchdog counts wall time since the last good command (steps do
                // not measure it while the loop catches up after an overrun).
                if !runner.in_failsafe() && (!realtime || t_exec - last_good_ns >= watchdog_ns) {
                    runner.trip_watchdog();
                }
                runner.apply_command(None);
            }
            Received::Interrupted => {
                // The state of step k is out; the loop's top ends the run.
                published = Some((k, t_sent));
                continue;
            }
        }
        let t_stepped = now_ns();
        let mut send_error = None;
        if !realtime && !runner.in_failsafe() && !runner.done() {
            match publish(&mut runner, &link) {
                Ok(t) => published = Some((k + 1, t)),
                Err(e) => send_error = Some(e),
            }
        }
        let row = runner.record_step();
        step_exec.record(t_stepped - t_exec);
        if let Some(e) = send_error {
            writer.offer(k, &row);
            progress.store(k + 1, Ordering::Relaxed);
            exit_reason = "transport_error".into();
            exit_detail = format!("sending state {}: {e}", k + 1);
            code = EXIT_FAULT;
            break;
        }
        if runner.in_failsafe() {
            let now = now_ns();
            let since = *failsafe_since_ns.get_or_insert_with(|| {
                let ms = (now - last_good_ns) as f64 / 1e6;
                runner.set_failsafe_detect_ms(ms);
                eprintln!(
                    "hil-plant: no good command for {ms:.1} ms (watchdog {} ms): fail-safe from step {k} (t = {:.3} s): LCSV current 0 (Pmax), motor torque 0",
                    args.watchdog_ms,
                    k as f64 * 1e-3
                );
                now
            });
            let gone = k % PEER_CHECK_STEPS == 0 && link.peer_gone();
            if gone || now - since > hold_ns {
                exit_reason = "controller_lost".into();
                exit_detail = format!(
                    "no good command after step {}; fail-safe from step {} for {:.0} ms; {}",
                    last_good_step.map_or("none".to_string(), |s| s.to_string()),
                    runner.failsafe_record().start_step.unwrap_or(k),
                    (now - since) as f64 / 1e6,
                    if gone {
                        "the controller's process is gone"
                    } else {
                        "the controller did not come back within --failsafe-hold-ms"
                    }
                );
                code = EXIT_FAULT;
                writer.offer(k, &row);
                progress.store(k + 1, Ordering::Relaxed);
                break;
            }
        }
        writer.offer(k, &row);
        if realtime && now_ns() > deadline_k + STEP_NS {
            overruns += 1;
            overrun_run += 1;
            longest_overrun_run = longest_overrun_run.max(overrun_run);
        } else {
            overrun_run = 0;
        }
        progress.store(k + 1, Ordering::Relaxed);
    }
    let wall_s = (now_ns() - t_start) as f64 / 1e9;
    drop(link);
    stop_progress.store(true, Ordering::Relaxed);
    if let Some(h) = progress_thread {
        let _ = h.join();
    }
    if args.progress {
        println!("progress {} {}", runner.step_index(), runner.total_steps());
    }
    let episodes = runner.failsafe_record().episodes;
    if code == 0 && episodes > 0 {
        // The cycle completed, but part of it ran without the controller: not a clean run.
        eprintln!("hil-plant: {episodes} fail-safe episode(s) during the run");
        code = EXIT_FAULT;
    }
    info.wall_s = wall_s;
    info.exit_reason = exit_reason;
    info.exit_detail = exit_detail;
    info.stale_commands = stale;
    if overruns > 0 {
        eprintln!(
            "hil-plant: {overruns} step(s) overran their 1 ms period (longest run {longest_overrun_run})"
        );
    }
    let hists = [&turnaround, &cmd_delivery, &step_exec, &lateness];
    finish(&args, runner, writer, info, &soc, &hists, code)
}

/// Publishes the runner's current state, time-stamped; returns the send time.
#[inline]
fn publish(
    runner: &mut PlantRunner,
    link: &PlantLink,
) -> Result<u64, shm_transport::TransportError> {
    let mut state = runner.state();
    let t = now_ns();
    state.header.send_time_ns = t;
    link.send(state)?;
    Ok(t)
}

fn finish(
    args: &Args,
    runner: PlantRunner,
    writer: TraceWriter,
    mut info: RunInfo,
    soc: &SocCorrection,
    hists: &[&LatencyHistogram],
    code: u8,
) -> Result<ExitCode, Failure> {
    let stats = writer.finish().map_err(fault)?;
    info.trace_rows_written = stats.written;
    info.trace_rows_dropped = stats.dropped;
    for h in hists {
        if !h.hist.is_empty() {
            info.latency.insert(h.name.to_string(), h.figures());
        }
    }
    let summary =
        output::write_run_outputs(&args.out, &runner, &info, soc, hists).map_err(fault)?;
    let what = if summary.exit_detail.is_empty() {
        summary.exit_reason.clone()
    } else {
        format!("{}: {}", summary.exit_reason, summary.exit_detail)
    };
    eprintln!(
        "hil-plant: {what}; {} of {} steps in {:.3} s; summary {}",
        summary.steps,
        summary.total_steps,
        summary.wall_s,
        args.out.join("summary.json").display()
    );
    if stats.dropped > 0 {
        eprintln!(
            "hil-plant: {} trace rows dropped (writer behind); raise --trace-decimation",
            stats.dropped
        );
    }
    Ok(ExitCode::from(code))
}
