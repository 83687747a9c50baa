//! Issue 11: one closed loop, typed results. What the summary says about the controller comes
//! from the commands the plant accepted, real-time counters are summary fields, and the
//! hil-plant server is the same loop as the in-process run.

use std::time::Duration;

use hil_integration_tests::*;

/// Runs hil-plant and hil-controller by hand on a 3 s slice; returns the plant's summary and
/// stderr.
fn by_hand(
    tag: &str,
    plant_strategy: Option<&str>,
    ctrl_strategy: &str,
) -> (serde_json::Value, String) {
    let id = run_id(tag);
    let out = scratch(tag).join("run");
    let mut args = vec![
        "--run-id",
        id.as_str(),
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "3",
    ];
    if let Some(s) = plant_strategy {
        args.extend(["--strategy", s]);
    }
    let plant = PlantProc::spawn(&args);
    let mut ctrl = spawn_controller(&["--run-id", &id, "--strategy", ctrl_strategy]);
    let (code, stderr) = plant.finish(Duration::from_secs(30));
    let _ = wait_timeout(&mut ctrl, Duration::from_secs(10));
    assert_eq!(code, Some(0), "{stderr}");
    (read_summary(&out), stderr)
}

#[test]
fn a_plant_and_a_controller_started_with_different_strategies_report_the_controllers() {
    let _g = serial();
    let (sm, stderr) = by_hand("mismatch", Some("existing"), "optimal");
    assert_eq!(
        s(&sm, "strategy"),
        "optimal",
        "the controller's, from its commands"
    );
    assert_eq!(s(&sm, "expected_strategy"), "existing");
    assert!(
        stderr.contains("expected strategy 'existing' but the controller ran 'optimal'"),
        "{stderr}"
    );
    assert_eq!(u(&sm, "controller_identity_changes"), 0);
    assert_eq!(u(&sm, "schema_version"), 2);
    let cal = s(&sm, "calibration_id");
    assert_eq!(cal.len(), 8, "{cal}");

    // Without a label the plant still names what the controller ran; the same calibration
    // gives the same identity whatever the strategy.
    let (sm2, stderr2) = by_hand("nolabel", None, "existing");
    assert_eq!(s(&sm2, "strategy"), "existing");
    assert!(sm2["expected_strategy"].is_null());
    assert!(!stderr2.contains("expected strategy"), "{stderr2}");
    assert_eq!(s(&sm2, "calibration_id"), cal);
}

#[test]
fn a_controller_with_another_calibration_shows_another_identity() {
    let _g = serial();
    let dir = scratch("calid");
    let cal = dir.join("cal");
    std::fs::create_dir_all(&cal).unwrap();
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../controller/calibration");
    for f in std::fs::read_dir(&src).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, cal.join(f.file_name().unwrap())).unwrap();
    }
    let ctl = cal.join("controller.toml");
    let text = std::fs::read_to_string(&ctl).unwrap();
    // One calibration value changed by one part in 10^6.
    let key = "torque_reserve_factor = 1.1";
    assert!(text.contains(key), "controller.toml lost {key}");
    std::fs::write(
        &ctl,
        text.replacen(key, "torque_reserve_factor = 1.100001", 1),
    )
    .unwrap();
    let a = hil_run(&[
        "--duration",
        "2",
        "--run-id",
        &run_id("cal-a"),
        "--out",
        dir.join("a").to_str().unwrap(),
    ]);
    let b = hil_run(&[
        "--duration",
        "2",
        "--run-id",
        &run_id("cal-b"),
        "--calibration",
        cal.to_str().unwrap(),
        "--out",
        dir.join("b").to_str().unwrap(),
    ]);
    assert_eq!(a.code(), Some(0), "{}", a.stderr());
    assert_eq!(b.code(), Some(0), "{}", b.stderr());
    assert_ne!(
        s(a.summary(), "calibration_id"),
        s(b.summary(), "calibration_id")
    );
}

#[test]
fn a_realtime_summary_carries_overruns_and_their_longest_run() {
    let _g = serial();
    let dir = scratch("overruns");
    let r = hil_run(&[
        "--pacing",
        "realtime",
        "--duration",
        "1",
        "--run-id",
        &run_id("overruns"),
        "--out",
        dir.join("run").to_str().unwrap(),
    ]);
    let sm = r.summary();
    assert_eq!(s(sm, "pacing"), "realtime");
    let overruns = u(sm, "overruns");
    let longest = u(sm, "longest_overrun_run");
    assert!(longest <= overruns, "{longest} > {overruns}");
    assert!(overruns <= u(sm, "steps"));
    // The same figures are in summary.json, which is what hil bench reads.
    let file = read_summary(&dir.join("run"));
    assert_eq!(u(&file, "overruns"), overruns);
    assert_eq!(u(&file, "longest_overrun_run"), longest);
}

#[test]
fn a_plant_config_folder_says_which_files_it_took_from_where() {
    let dir = scratch("plantcfg");
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::create_dir_all(dir.join("config")).unwrap();
    std::fs::create_dir_all(dir.join("data")).unwrap();
    std::fs::copy(
        repo.join("plant/config/plant.toml"),
        dir.join("config/plant.toml"),
    )
    .unwrap();
    std::fs::copy(
        repo.join("plant/config/hydraulics.toml"),
        dir.join("config/hydraulics.toml"),
    )
    .unwrap();
    for f in std::fs::read_dir(repo.join("plant/data")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, dir.join("data").join(f.file_name().unwrap())).unwrap();
    }
    let cfg = dir.join("config");
    for transport in ["in-process", "shm"] {
        let r = hil_run(&[
            "--transport",
            transport,
            "--duration",
            "1",
            "--plant-config",
            cfg.to_str().unwrap(),
            "--run-id",
            &run_id(&format!("plantcfg-{transport}")),
            "--out",
            dir.join(transport).to_str().unwrap(),
        ]);
        let err = r.stderr();
        assert_eq!(r.code(), Some(0), "{err}");
        let has = |s: String| assert!(err.contains(&s), "{transport}: missing '{s}' in:\n{err}");
        has(format!("plant.toml: {}", cfg.join("plant.toml").display()));
        has(format!(
            "hydraulics.toml: {}",
            cfg.join("hydraulics.toml").display()
        ));
        has(format!(
            "gear_train.toml: built in (none in {})",
            cfg.display()
        ));
        has("data.engine_bsfc_csv: ".to_string());
    }
}
