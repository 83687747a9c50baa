//! The committed line-pressure calibration is what `hil map` derives from the committed gear
//! train and regulator limits (issue 2). Regenerate with `hil map` when this fails.

use controller::line_pressure::LinePressureCalibration;
use hil_tools::map;

const COMMITTED: &str = include_str!("../../controller/calibration/line_pressure.toml");

#[test]
fn committed_calibration_equals_derivation_from_committed_configs() {
    let derived = map::builtin_calibration_toml().expect("built-in inputs derive");
    if derived != COMMITTED {
        let line = derived
            .lines()
            .zip(COMMITTED.lines())
            .position(|(a, b)| a != b)
            .map_or_else(|| "length".to_string(), |i| format!("line {}", i + 1));
        panic!(
            "controller/calibration/line_pressure.toml is stale (first difference at {line}); run `hil map`"
        );
    }
}

#[test]
fn committed_calibration_parses_to_the_derived_values() {
    let (cfg, lim) = map::builtin_inputs().expect("built-in inputs");
    let derived = map::derive_calibration(&cfg, &lim).expect("derives");
    let committed =
        LinePressureCalibration::from_toml_str(COMMITTED, "line_pressure.toml").expect("loads");
    assert_eq!(committed, derived);
    assert_eq!(LinePressureCalibration::builtin(), derived);
}
