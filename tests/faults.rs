//! Issue 8: faults in real processes. Nothing panics, the summary says what happened and when,
//! the trace is flushed up to the fault, exit codes tell success (0), fault (1), bad input (2)
//! and interruption (130) apart, and the next run starts clean.

use std::process::{Command, Stdio};
use std::time::Duration;

use hil_integration_tests::*;

fn no_panic(stderr: &str) {
    assert!(
        !stderr.contains("panicked"),
        "a process panicked:\n{stderr}"
    );
}

#[test]
fn sigkill_of_the_controller_at_20_seeded_steps_always_ends_in_failsafe() {
    let _g = serial();
    let dir = scratch("kill20");
    // Seeded LCG (Knuth MMIX constants): the same 20 kill steps on every run of the test.
    let mut x: u64 = 0x5eed_1234;
    for i in 0..20 {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let kill_step = 1_000 + (x >> 33) % 40_000;
        let id = run_id(&format!("k{i}"));
        let out = dir.join(i.to_string());
        let mut plant = PlantProc::spawn(&[
            "--run-id",
            &id,
            "--out",
            out.to_str().unwrap(),
            "--trace-decimation",
            "50",
        ]);
        let mut ctrl = spawn_controller(&["--run-id", &id]);
        plant.wait_for_step(kill_step, Duration::from_secs(30));
        signal(&ctrl, libc::SIGKILL);
        let _ = ctrl.wait();
        let (code, stderr) = plant.finish(Duration::from_secs(20));
        no_panic(&stderr);
        assert_eq!(code, Some(1), "kill {i} at step {kill_step}: {stderr}");
        let sm = read_summary(&out);
        assert_eq!(s(&sm, "exit_reason"), "controller_lost", "kill {i}");
        let start = sm["failsafe"]["start_step"].as_u64().expect("start_step");
        assert!(
            start >= kill_step,
            "kill {i}: fail-safe at {start} before kill at {kill_step}"
        );
        let (rows, _) = trace_rows(&out.join("trace.csv"));
        assert_eq!(rows as u64, u(&sm, "trace_rows_written"), "kill {i}");
        assert_eq!(u(&sm, "trace_rows_dropped"), 0, "kill {i}");
    }
    let again = hil_run(&[
        "--duration",
        "2",
        "--run-id",
        &run_id("after20"),
        "--out",
        dir.join("again").to_str().unwrap(),
    ]);
    assert_eq!(again.code(), Some(0), "{}", again.stderr());
}

#[test]
fn sigkill_of_the_plant_lets_the_controller_exit_cleanly_and_the_next_run_start() {
    let _g = serial();
    let dir = scratch("killplant");
    let id = run_id("killplant");
    let mut plant =
        PlantProc::spawn(&["--run-id", &id, "--out", dir.join("run").to_str().unwrap()]);
    let mut ctrl = spawn_controller(&["--run-id", &id]);
    plant.wait_for_step(10_000, Duration::from_secs(30));
    signal(&plant.child, libc::SIGKILL);
    let _ = plant.child.wait();
    let status = wait_timeout(&mut ctrl, Duration::from_secs(10))
        .expect("controller exits after the plant died");
    let mut err = String::new();
    if let Some(mut e) = ctrl.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    no_panic(&err);
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("plant went away"), "{err}");
    // Same run id again: the dead plant's ports are cleaned at start-up.
    let again = hil_run(&[
        "--duration",
        "2",
        "--run-id",
        &id,
        "--out",
        dir.join("again").to_str().unwrap(),
    ]);
    assert_eq!(again.code(), Some(0), "{}", again.stderr());
}

fn interrupt_hil_run(sig: i32, tag: &str) {
    let dir = scratch(tag);
    let out = dir.join("run");
    let mut child = Command::new(bin("hil"))
        .args([
            "run",
            "--run-id",
            &run_id(tag),
            "--trace-decimation",
            "1",
            "--out",
        ])
        .arg(&out)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hil run");
    std::thread::sleep(Duration::from_millis(1500));
    signal(&child, sig);
    let status = wait_timeout(&mut child, Duration::from_secs(20)).expect("hil run exits");
    let out_text = {
        use std::io::Read;
        let mut s = String::new();
        let _ = child.stdout.take().map(|mut o| o.read_to_string(&mut s));
        let mut e = String::new();
        let _ = child.stderr.take().map(|mut o| o.read_to_string(&mut e));
        no_panic(&e);
        (s, e)
    };
    assert_eq!(status.code(), Some(130), "{}", out_text.1);
    let sm = read_summary(&out);
    let reason = s(&sm, "exit_reason");
    assert!(reason.starts_with("interrupted:"), "{reason}");
    assert!(u(&sm, "steps") > 0 && u(&sm, "steps") < u(&sm, "total_steps"));
    let printed: Value = serde_json::from_str(&out_text.0).expect("--json summary on stdout");
    assert_eq!(printed["steps"], sm["steps"]);
    let (rows, _) = trace_rows(&out.join("trace.csv"));
    assert_eq!(rows as u64, u(&sm, "trace_rows_written"));
    assert_eq!(
        u(&sm, "trace_rows_written") + u(&sm, "trace_rows_dropped"),
        u(&sm, "steps"),
        "every step offered at decimation 1"
    );
}

#[test]
fn sigint_to_hil_run_writes_the_summary_and_trace_and_exits_130() {
    let _g = serial();
    interrupt_hil_run(libc::SIGINT, "sigint");
}

#[test]
fn sigterm_to_hil_run_writes_the_summary_and_trace_and_exits_130() {
    let _g = serial();
    interrupt_hil_run(libc::SIGTERM, "sigterm");
}

#[test]
fn a_controller_stalled_past_the_watchdog_gets_failsafe_then_control_back() {
    let _g = serial();
    let dir = scratch("stall");
    let r = hil_run(&[
        "--duration",
        "20",
        "--run-id",
        &run_id("stall"),
        "--watchdog-ms",
        "100",
        "--out",
        dir.join("run").to_str().unwrap(),
        "--controller-arg=--fault-stall-at-step",
        "--controller-arg=5000",
        "--controller-arg=--fault-stall-ms",
        "--controller-arg=400",
    ]);
    no_panic(&r.stderr());
    assert_eq!(
        r.code(),
        Some(1),
        "a run with a fail-safe episode is a fault: {}",
        r.stderr()
    );
    let sm = r.summary();
    assert_eq!(s(sm, "exit_reason"), "completed");
    assert_eq!(u(sm, "steps"), 20_000);
    let fs = &sm["failsafe"];
    assert_eq!(fs["episodes"].as_u64(), Some(1));
    let start = fs["start_step"].as_u64().expect("start");
    let back = fs["recovered_step"].as_u64().expect("recovered");
    assert!(start >= 5_000 && back > start, "fail-safe {start}..{back}");
    // While fail-safe the plant ran at 1 ms per step for the rest of the 400 ms stall.
    let fs_steps = u(sm, "failsafe_steps");
    assert!(
        (150..=400).contains(&fs_steps),
        "fail-safe steps {fs_steps}"
    );
}

#[test]
fn wrong_schema_version_and_wrong_step_are_rejected_and_counted() {
    let _g = serial();
    let dir = scratch("reject");
    let r = hil_run(&[
        "--duration",
        "5",
        "--run-id",
        &run_id("reject"),
        "--out",
        dir.join("run").to_str().unwrap(),
        "--controller-arg=--fault-bad-schema-at-step",
        "--controller-arg=1000",
        "--controller-arg=--fault-bad-step-at-step",
        "--controller-arg=2000",
    ]);
    assert_eq!(r.code(), Some(0), "{}", r.stderr());
    let rej = &r.summary()["rejected_commands"];
    assert_eq!(rej["schema_version"].as_u64(), Some(1), "{rej}");
    assert_eq!(rej["step"].as_u64(), Some(1), "{rej}");
    assert_eq!(rej["run_tag"].as_u64(), Some(0), "{rej}");
    assert_eq!(u(r.summary(), "failsafe_steps"), 0);
}

#[test]
fn two_runs_at_once_with_different_ids_do_not_see_each_other() {
    let _g = serial();
    let dir = scratch("pair");
    let spawn = |i: u32| {
        Command::new(bin("hil"))
            .args([
                "run",
                "--duration",
                "20",
                "--json",
                "--run-id",
                &run_id(&format!("pair{i}")),
            ])
            .arg("--out")
            .arg(dir.join(i.to_string()))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let (a, b) = (spawn(0), spawn(1));
    let (a, b) = (
        a.wait_with_output().expect("a"),
        b.wait_with_output().expect("b"),
    );
    let alone = hil_run(&[
        "--duration",
        "20",
        "--transport",
        "in-process",
        "--out",
        dir.join("alone").to_str().unwrap(),
    ]);
    for o in [&a, &b] {
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let sm: Value = serde_json::from_slice(&o.stdout).expect("summary");
        assert_eq!(sm["rejected_commands"]["run_tag"].as_u64(), Some(0));
        assert_eq!(u(&sm, "stale_commands"), 0);
        assert_eq!(s(&sm, "trace_digest"), s(alone.summary(), "trace_digest"));
    }
}

#[test]
fn bad_input_to_the_binaries_exits_2_with_what_is_allowed() {
    let _g = serial();
    let r = hil_run(&["--pacing", "sometimes", "--duration", "1"]);
    assert_eq!(r.code(), Some(2));
    assert!(
        r.stderr().contains("possible values: lockstep, realtime"),
        "{}",
        r.stderr()
    );
    let r = hil_run(&["--cycle", "/nonexistent/cycle.csv", "--duration", "1"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr());
    assert!(
        r.stderr().contains("/nonexistent/cycle.csv"),
        "{}",
        r.stderr()
    );
    let r = hil_run(&["--t0", "100", "--t1", "50"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr());
    let r = hil_run(&["--run-id", "a/b", "--duration", "1"]);
    assert_eq!(r.code(), Some(2), "{}", r.stderr());
}
