//! Issue 20: `hil run --controller external` closed by the Python example controller
//! (tools/python/examples/simple_controller.py over hil_client and iceoryx2's Python package).
//!
//! Needs `python3` with `iceoryx2==0.10.0` (`.ci/run` installs it); without it each test prints
//! why it was skipped and passes.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use hil_integration_tests::*;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("repository root")
        .to_path_buf()
}

/// None when python3 with the iceoryx2 package is there; otherwise why not.
fn python_missing() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import iceoryx2, tomllib"])
        .output()
    {
        Err(e) => Some(format!("python3 not runnable: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "python3 cannot import iceoryx2 (install it with `python3 -m pip install iceoryx2==0.10.0`): {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    }
}

macro_rules! need_python {
    ($name:expr) => {
        if let Some(why) = python_missing() {
            eprintln!("SKIP {}: {why}", $name);
            return;
        }
    };
}

fn spawn_hil_external(args: &[&str]) -> Child {
    Command::new(bin("hil"))
        .args(["run", "--controller", "external", "--json"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hil run")
}

fn spawn_simple_controller(conn: &Path) -> Child {
    Command::new("python3")
        .arg(repo().join("tools/python/examples/simple_controller.py"))
        .arg("--connection")
        .arg(conn)
        .args(["--timeout-s", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn simple_controller.py")
}

fn finish(mut child: Child, what: &str, timeout: Duration) -> (Option<i32>, String, String) {
    let status = wait_timeout(&mut child, timeout).unwrap_or_else(|| {
        let _ = child.kill();
        panic!("{what} did not exit within {timeout:?}")
    });
    let (mut out, mut err) = (String::new(), String::new());
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut out);
    }
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    (status.code(), out, err)
}

#[test]
fn an_external_python_controller_answers_every_step_of_a_30_s_slice() {
    need_python!("an_external_python_controller_answers_every_step_of_a_30_s_slice");
    let _g = serial();
    let dir = scratch("ext30");
    let id = run_id("ext30");
    let hil = spawn_hil_external(&[
        "--duration",
        "30",
        "--run-id",
        &id,
        "--out",
        dir.to_str().unwrap(),
        "--connect-timeout-s",
        "60",
    ]);
    let py = spawn_simple_controller(&dir.join("connection.json"));
    let (code, out, err) = finish(hil, "hil run", Duration::from_secs(180));
    let (py_code, _, py_err) = finish(py, "simple_controller.py", Duration::from_secs(30));
    assert_eq!(code, Some(0), "hil run: {err}\npython: {py_err}");
    assert_eq!(py_code, Some(0), "python: {py_err}");
    // hil run said what a client needs.
    for needle in [
        "connection file",
        &format!("hil/v2/{id}/plant_state"),
        "hil.PlantState.v2",
        "prefix",
    ] {
        assert!(
            err.contains(needle),
            "'{needle}' not in hil run's stderr:\n{err}"
        );
    }
    // The iceoryx2 root and prefix a client got are the plant's, in both files it wrote.
    let conn: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("connection.json")).unwrap())
            .unwrap();
    let toml = std::fs::read_to_string(dir.join("config/iceoryx2.toml")).unwrap();
    for key in ["root_path", "prefix"] {
        let v = s(&conn["iceoryx2"], key);
        assert!(!v.is_empty());
        assert!(toml.contains(&format!("{v:?}")), "{key} {v} not in {toml}");
    }
    let sm: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(s(&sm, "exit_reason"), "completed");
    assert_eq!(s(&sm, "controller"), "external");
    assert_eq!(u(&sm, "total_steps"), 30_000);
    assert_eq!(u(&sm, "steps"), 30_000);
    assert_eq!(u(&sm, "late_commands"), 0);
    assert_eq!(u(&sm, "failsafe_steps"), 0);
    assert_eq!(u(&sm["rejected_commands"], "step"), 0);
    assert_eq!(u(&sm["rejected_commands"], "run_tag"), 0);
    assert_eq!(u(&sm["rejected_commands"], "schema_version"), 0);
    assert_eq!(u(&sm["rejected_commands"], "nonfinite"), 0);
    // Every step answered by the controller itself: one turnaround per step, and the client
    // counted as many commands sent.
    assert_eq!(u(&sm["latency"]["turnaround"], "count"), 30_000);
    assert!(py_err.contains("answered 30000 states"), "python: {py_err}");
    // What the controller said about itself: strategy value and calibration id as sent.
    assert_eq!(u(&sm, "controller_strategy_raw"), 0xFFFF_FFFF);
    assert!(sm["strategy"].is_null(), "{}", sm["strategy"]);
    let cal = s(&sm, "calibration_id");
    assert!(
        py_err.contains(&format!("calibration id {cal}")),
        "summary calibration id {cal}; python: {py_err}"
    );
    assert_eq!(u(&sm, "controller_identity_changes"), 0);
}

#[test]
fn killing_the_external_controller_mid_run_sends_the_plant_failsafe_and_exit_1() {
    need_python!("killing_the_external_controller_mid_run_sends_the_plant_failsafe_and_exit_1");
    let _g = serial();
    let dir = scratch("extkill");
    let id = run_id("extkill");
    let hil = spawn_hil_external(&[
        "--duration",
        "30",
        "--pacing",
        "realtime",
        "--run-id",
        &id,
        "--out",
        dir.to_str().unwrap(),
        "--connect-timeout-s",
        "60",
    ]);
    let mut py = spawn_simple_controller(&dir.join("connection.json"));
    // Wait until the client has attached, let it control for a while (real time: about 2000
    // steps), then SIGKILL it.
    let mut py_err = BufReader::new(py.stderr.take().expect("stderr"));
    let mut line = String::new();
    loop {
        line.clear();
        let n = py_err.read_line(&mut line).expect("python stderr");
        assert!(n > 0, "simple_controller.py ended before attaching");
        if line.contains("attached") {
            break;
        }
    }
    std::thread::sleep(Duration::from_secs(2));
    signal(&py, libc::SIGKILL);
    let _ = py.wait();
    let (code, out, err) = finish(hil, "hil run", Duration::from_secs(60));
    assert_eq!(code, Some(1), "{err}");
    let sm: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(s(&sm, "controller"), "external");
    assert_eq!(s(&sm, "exit_reason"), "controller_lost", "{err}");
    assert!(u(&sm["failsafe"], "episodes") >= 1);
    let start = sm["failsafe"]["start_step"].as_u64().expect("start_step");
    assert!(
        start > 0,
        "fail-safe from step 0: the controller never controlled"
    );
    assert!(u(&sm, "steps") < u(&sm, "total_steps"));
    assert!(u(&sm, "failsafe_steps") > 0);
}

#[test]
fn the_python_scenario_test_passes() {
    need_python!("the_python_scenario_test_passes");
    let _g = serial();
    let out = Command::new("python3")
        .arg(repo().join("tools/python/tests/test_scenario.py"))
        .env("HIL_BIN", bin("hil"))
        .output()
        .expect("spawn test_scenario.py");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
