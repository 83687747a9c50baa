//! Supervision: the plant and the controller die with `hil run` (however it dies), write their
//! summary and trace on the way out, a stalled plant is not blamed on the controller, and a run
//! id in use is refused at once.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_integration_tests::*;

fn no_panic(stderr: &str) {
    assert!(
        !stderr.contains("panicked"),
        "a process panicked:\n{stderr}"
    );
}

/// Live (not zombie) hil-plant / hil-controller processes whose command line names `run_id`.
fn live_processes(run_id: &str) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&raw).replace('\0', " ");
        let ours = cmd.contains("hil-plant") || cmd.contains("hil-controller");
        let named = cmd.split_whitespace().any(|a| a == run_id);
        if !(ours && named) {
            continue;
        }
        let zombie = std::fs::read_to_string(e.path().join("stat"))
            .ok()
            .and_then(|st| {
                st.rsplit_once(')')
                    .map(|(_, rest)| rest.trim_start().starts_with('Z'))
            })
            .unwrap_or(false);
        if !zombie {
            found.push((pid, cmd));
        }
    }
    found
}

/// The pid of the live process running `binary` for `run_id`, waiting up to `timeout`.
fn wait_for_process(binary: &str, run_id: &str, timeout: Duration) -> u32 {
    let end = Instant::now() + timeout;
    loop {
        if let Some((pid, _)) = live_processes(run_id).into_iter().find(|(_, c)| {
            c.split_whitespace()
                .next()
                .is_some_and(|a| a.ends_with(binary))
        }) {
            return pid;
        }
        assert!(
            Instant::now() < end,
            "no {binary} for run {run_id} within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn spawn_hil_run(args: &[&str]) -> Child {
    Command::new(bin("hil"))
        .arg("run")
        .args(args)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hil run")
}

fn stderr_of(child: &mut Child) -> String {
    let mut e = String::new();
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut e);
    }
    e
}

fn kill_pid(pid: u32, sig: i32) {
    // SAFETY: kill on a pid found alive just before; the worst case is ESRCH.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// Waits until the run in `out` has stepped: its trace holds more than `bytes` (a loaded host
/// can take seconds to start the two processes, so a fixed sleep may catch step 0).
fn wait_for_trace(out: &Path, bytes: u64) {
    let end = Instant::now() + Duration::from_secs(30);
    while std::fs::metadata(out.join("trace.csv")).map_or(0, |m| m.len()) <= bytes {
        assert!(
            Instant::now() < end,
            "no trace rows in {} within 30 s",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every row of the trace has the header's number of fields; returns the row count.
fn complete_rows(path: &Path) -> u64 {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(text.ends_with('\n'), "trace ends mid-row");
    let mut lines = text.lines();
    let fields = lines.next().expect("header").split(',').count();
    let mut n = 0;
    for (i, row) in lines.enumerate() {
        assert_eq!(row.split(',').count(), fields, "row {i}: {row}");
        n += 1;
    }
    n
}

/// Checks the run directory of a run ended by a signal, and that no process of it is left.
fn check_interrupted_run(id: &str, out: &Path, reason_prefix: &str) {
    std::thread::sleep(Duration::from_secs(2));
    let left = live_processes(id);
    assert!(
        left.is_empty(),
        "processes of run {id} still alive: {left:?}"
    );
    let sm = read_summary(out);
    let reason = s(&sm, "exit_reason");
    assert!(reason.starts_with(reason_prefix), "{reason}");
    assert!(u(&sm, "steps") > 0 && u(&sm, "steps") < u(&sm, "total_steps"));
    let rows = complete_rows(&out.join("trace.csv"));
    assert_eq!(rows, u(&sm, "trace_rows_written"));
    assert_eq!(u(&sm, "trace_rows_dropped"), 0);
}

fn run_again(id: &str, dir: &Path) {
    let again = hil_run(&[
        "--duration",
        "2",
        "--run-id",
        id,
        "--out",
        dir.join("again").to_str().unwrap(),
    ]);
    no_panic(&again.stderr());
    assert_eq!(again.code(), Some(0), "{}", again.stderr());
    assert_eq!(s(again.summary(), "exit_reason"), "completed");
}

#[test]
fn sigkill_of_hil_run_takes_plant_and_controller_down_with_summary_and_trace() {
    let _g = serial();
    let dir = scratch("sv-kill");
    let id = run_id("sv-kill");
    let out = dir.join("run");
    let mut hil = spawn_hil_run(&[
        "--run-id",
        &id,
        "--trace-decimation",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_for_process("hil-plant", &id, Duration::from_secs(10));
    wait_for_process("hil-controller", &id, Duration::from_secs(10));
    wait_for_trace(&out, 256 * 1024);
    signal(&hil, libc::SIGKILL);
    let status = wait_timeout(&mut hil, Duration::from_secs(5)).expect("hil run killed");
    assert_eq!(status.code(), None, "killed by a signal");
    // The plant and the controller inherited hil run's stderr and hold it open until they end.
    check_interrupted_run(&id, &out, "interrupted:SIGTERM");
    let err = stderr_of(&mut hil);
    no_panic(&err);
    run_again(&id, &dir);
}

#[test]
fn sighup_to_hil_run_writes_the_summary_and_trace_and_leaves_no_process() {
    let _g = serial();
    let dir = scratch("sv-hup");
    let id = run_id("sv-hup");
    let out = dir.join("run");
    let mut hil = spawn_hil_run(&[
        "--run-id",
        &id,
        "--trace-decimation",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_for_process("hil-plant", &id, Duration::from_secs(10));
    wait_for_trace(&out, 256 * 1024);
    signal(&hil, libc::SIGHUP);
    let status = wait_timeout(&mut hil, Duration::from_secs(20)).expect("hil run exits");
    let err = stderr_of(&mut hil);
    no_panic(&err);
    assert_eq!(status.code(), Some(130), "{err}");
    check_interrupted_run(&id, &out, "interrupted:SIGHUP");
    run_again(&id, &dir);
}

#[test]
fn a_plant_stopped_250_ms_in_real_time_counts_overruns_not_a_controller_fault() {
    let _g = serial();
    let dir = scratch("sv-stop");
    let id = run_id("sv-stop");
    let out = dir.join("run");
    let mut hil = spawn_hil_run(&[
        "--run-id",
        &id,
        "--pacing",
        "realtime",
        "--duration",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let plant = wait_for_process("hil-plant", &id, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1500));
    kill_pid(plant, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(250));
    kill_pid(plant, libc::SIGCONT);
    let status = wait_timeout(&mut hil, Duration::from_secs(30)).expect("hil run exits");
    let mut stdout = String::new();
    let _ = hil.stdout.take().map(|mut o| o.read_to_string(&mut stdout));
    let err = stderr_of(&mut hil);
    no_panic(&err);
    let sm = read_summary(&out);
    assert_eq!(s(&sm, "exit_reason"), "completed", "{err}");
    assert_eq!(
        u(&sm["failsafe"], "episodes"),
        0,
        "the plant's own stall sent it fail-safe:\n{err}"
    );
    assert!(
        u(&sm, "overruns") > 0,
        "a 250 ms stop of the plant is its overrun: {sm}"
    );
    assert_eq!(status.code(), Some(0), "{err}");
}

#[test]
fn a_run_id_in_use_is_refused_at_once_naming_the_live_pids() {
    let _g = serial();
    let dir = scratch("sv-busy");
    let id = run_id("sv-busy");
    let mut first = spawn_hil_run(&[
        "--run-id",
        &id,
        "--out",
        dir.join("first").to_str().unwrap(),
    ]);
    let plant = wait_for_process("hil-plant", &id, Duration::from_secs(10));
    let ctrl = wait_for_process("hil-controller", &id, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(500));

    let t = Instant::now();
    let second = hil_run(&[
        "--run-id",
        &id,
        "--out",
        dir.join("second").to_str().unwrap(),
    ]);
    let took = t.elapsed();
    assert_eq!(second.code(), Some(2), "{}", second.stderr());
    assert!(took < Duration::from_secs(2), "refused after {took:?}");
    let msg = second.stderr();
    assert!(
        msg.contains(&format!("run id '{id}' is in use by hil-plant pid {plant}")),
        "{msg}"
    );
    assert!(msg.contains(&format!("hil-controller pid {ctrl}")), "{msg}");

    let p2 = Command::new(bin("hil-plant"))
        .args(["--run-id", &id, "--out"])
        .arg(dir.join("plant2"))
        .output()
        .expect("spawn hil-plant");
    let msg = String::from_utf8_lossy(&p2.stderr);
    assert_eq!(p2.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains(&format!("run id '{id}' is in use by hil-plant pid {plant}")),
        "{msg}"
    );
    let c2 = Command::new(bin("hil-controller"))
        .args(["--run-id", &id])
        .output()
        .expect("spawn hil-controller");
    let msg = String::from_utf8_lossy(&c2.stderr);
    assert_eq!(c2.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains(&format!(
            "run id '{id}' is in use by hil-controller pid {ctrl}"
        )),
        "{msg}"
    );

    // The first run was not disturbed.
    signal(&first, libc::SIGINT);
    let status = wait_timeout(&mut first, Duration::from_secs(20)).expect("first run exits");
    let err = stderr_of(&mut first);
    no_panic(&err);
    assert_eq!(status.code(), Some(130), "{err}");
    let sm = read_summary(&dir.join("first"));
    assert_eq!(s(&sm, "exit_reason"), "interrupted:SIGINT");
    assert_eq!(u(&sm["failsafe"], "episodes"), 0);
    assert_eq!(u(&sm, "stale_commands"), 0);
}

#[test]
fn hil_run_with_its_stdout_and_stderr_closed_finishes_the_run_without_panicking() {
    // A terminal that went away: both of hil run's output streams are pipes whose read ends
    // are closed before it prints anything, so each write fails with EPIPE.
    let _g = serial();
    let dir = scratch("sv-closed-out");
    let out = dir.join("run");
    for transport in ["in-process", "shm"] {
        let id = run_id(&format!("sv-closed-{transport}"));
        let mut child = Command::new(bin("hil"))
            .args(["run", "--duration", "2", "--transport", transport])
            .args(["--run-id", &id, "--out"])
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn hil run");
        drop(child.stdout.take());
        drop(child.stderr.take());
        let status = wait_timeout(&mut child, Duration::from_secs(60)).expect("hil run exits");
        // 101 is Rust's exit code for a panic.
        assert_eq!(status.code(), Some(0), "{transport}: {status}");
        let sm = read_summary(&out);
        assert_eq!(s(&sm, "exit_reason"), "completed", "{transport}");
        assert!(out.join("trace.csv").is_file(), "{transport}");
    }
}

/// User plus system CPU time of `pid` so far, s (from /proc/<pid>/stat).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')').expect("comm") + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    // SAFETY: sysconf has no memory effects.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

#[test]
fn a_controller_whose_plant_is_stopped_does_not_spin() {
    // Lockstep with the default wait: while the plant is stopped the controller may poll for a
    // bounded moment, then it must block.
    let _g = serial();
    let dir = scratch("sv-idle");
    let id = run_id("sv-idle");
    let out = dir.join("run");
    let mut hil = spawn_hil_run(&[
        "--run-id",
        &id,
        "--trace-decimation",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let plant = wait_for_process("hil-plant", &id, Duration::from_secs(10));
    let ctrl = wait_for_process("hil-controller", &id, Duration::from_secs(10));
    wait_for_trace(&out, 256 * 1024);
    kill_pid(plant, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(100));
    let before = cpu_s(ctrl);
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_s(ctrl) - before;
    kill_pid(plant, libc::SIGCONT);
    signal(&hil, libc::SIGINT);
    let status = wait_timeout(&mut hil, Duration::from_secs(30)).expect("hil run exits");
    let err = stderr_of(&mut hil);
    no_panic(&err);
    assert_eq!(status.code(), Some(130), "{err}");
    println!("controller CPU over a 2 s stop of its plant: {used:.3} s");
    assert!(
        used < 0.5,
        "the controller burnt {used:.2} s of CPU in 2 s while its plant was stopped"
    );
}
