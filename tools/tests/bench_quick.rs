//! `hil bench --quick --json` runs every part and reports the keys scripts read. No timing is
//! asserted: the figures depend on the host; only their presence and the files are checked.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn out_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-bench-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn quick_bench_reports_every_headline_key_and_writes_its_files() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_hil"));
    let dir = exe.parent().expect("binary has a folder");
    for sibling in ["hil-plant", "hil-controller"] {
        assert!(
            dir.join(sibling).exists(),
            "{sibling} is not built next to hil; build the workspace first (cargo build --release --workspace)"
        );
    }
    let out = out_dir();
    let o = Command::new(&exe)
        .args(["bench", "--quick", "--json", "--duration", "1", "--out"])
        .arg(&out)
        .output()
        .expect("hil bench starts");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "hil bench failed: {stderr}");
    let v: Value = serde_json::from_slice(&o.stdout).expect("stdout is one JSON object");

    for (part, key) in [
        ("lockstep", "steps_per_s"),
        ("lockstep", "ratio_to_limit"),
        ("ipc_limit", "rtt_p50_us"),
        ("realtime", "late_commands"),
        ("realtime", "overruns"),
        ("realtime", "turnaround_p99_us"),
        ("host", "timer_late_over_period"),
    ] {
        let x = &v[part][key];
        assert!(x.is_number(), "{part}.{key} is not a number: {x}");
        assert!(x.as_f64().unwrap() >= 0.0, "{part}.{key} = {x}");
    }
    for p in ["tick_lateness", "turnaround", "plant_step"] {
        for q in ["p50_us", "p99_us", "p99_9_us", "p99_99_us", "max_us"] {
            let k = format!("{p}_{q}");
            assert!(v["realtime"][&k].is_number(), "realtime.{k} missing");
        }
    }
    assert!(v["step_cost"]["step_p50_us"].is_number());

    for f in [
        "bench.json",
        "percentiles.svg",
        "host.hlog",
        "ipc_limit.hlog",
        "step_cost.hlog",
        "lockstep.hlog",
        "realtime.hlog",
    ] {
        let p = out.join(f);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", p.display());
    }
    let hlog = std::fs::read_to_string(out.join("ipc_limit.hlog")).unwrap();
    assert!(
        hlog.contains("Tag=rtt,"),
        "interval line tagged rtt:\n{hlog}"
    );
    let svg = std::fs::read_to_string(out.join("percentiles.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("99.9%"),
        "percentile axis"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn doctor_prints_a_graded_finding_for_every_check() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_hil"));
    let o = Command::new(&exe)
        .args(["doctor", "--json"])
        .output()
        .expect("hil doctor starts");
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let checks: Vec<&str> = v["findings"]
        .as_array()
        .expect("findings array")
        .iter()
        .map(|f| f["check"].as_str().unwrap())
        .collect();
    for c in [
        "preempt_rt",
        "isolated_cores",
        "rt_throttling",
        "sched_fifo",
        "mlock",
        "dev_shm",
        "stale_nodes",
    ] {
        assert!(checks.contains(&c), "{c} missing from {checks:?}");
    }
    for f in v["findings"].as_array().unwrap() {
        let grade = f["grade"].as_str().unwrap();
        assert!(["ok", "warn", "fail"].contains(&grade), "{f}");
        assert_eq!(grade == "ok", f["fix"].as_str().unwrap().is_empty(), "{f}");
    }
}

#[test]
fn bench_refuses_an_unknown_part_with_exit_code_2() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_hil"));
    let o = Command::new(&exe)
        .args(["bench", "--parts", "host,warp", "--out"])
        .arg(std::env::temp_dir().join("hil-bench-bad"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("allowed"));
}
