//! The committed line-pressure and derived calibrations are what `hil map` derives from the
//! committed gear train, regulator limits and hydraulics (issue 2). Regenerate with `hil map`
//! when this fails.

use controller::calibration::{
    DerivedCalibration, CAPACITY_RESOLUTION_NM_PER_BAR, KISS_RESOLUTION_BAR, RATIO_RESOLUTION,
};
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

const COMMITTED_DERIVED: &str = include_str!("../../controller/calibration/derived.toml");

#[test]
fn committed_derived_calibration_equals_derivation_from_committed_configs() {
    let derived = map::builtin_derived_toml().expect("built-in inputs derive");
    if derived != COMMITTED_DERIVED {
        let line = derived
            .lines()
            .zip(COMMITTED_DERIVED.lines())
            .position(|(a, b)| a != b)
            .map_or_else(|| "length".to_string(), |i| format!("line {}", i + 1));
        panic!(
            "controller/calibration/derived.toml is stale (first difference at {line}); run `hil map`"
        );
    }
}

#[test]
fn the_controller_reads_exactly_the_derived_values() {
    let (cfg, _) = map::builtin_inputs().expect("built-in inputs");
    let train = plant::transmission::GearTrain::solve(&cfg).expect("solves");
    let hyd = map::builtin_hydraulics().expect("hydraulics");
    let derived = map::derive_derived(&train, &hyd).expect("derives");
    assert_eq!(DerivedCalibration::builtin().expect("loads"), derived);
    let cal = controller::Calibration::builtin().expect("calibration");
    assert_eq!(DerivedCalibration::of(&cal.controller), derived);
}

#[test]
fn rounded_derived_values_are_within_half_a_step_of_the_exact_ones() {
    // Gear ratios, kiss point and capacity are written at their published precision; the
    // closed-loop goldens depend on those rounded values. Exact values and how far they are:
    // ratios 4.212048 2.637311 1.799889 1.385542 1.000000 0.771930, Pkiss 1.138614 bar,
    // C_mode 43.8116 N m/bar.
    let (cfg, _) = map::builtin_inputs().expect("built-in inputs");
    let train = plant::transmission::GearTrain::solve(&cfg).expect("solves");
    let d = DerivedCalibration::builtin().expect("loads");
    for (i, &r) in d.vehicle.gear_ratios.iter().enumerate() {
        let exact = train.gear(i as i32 + 1).expect("gear").ratio;
        assert!(
            (r - exact).abs() <= 0.5 * RATIO_RESOLUTION + 1e-12,
            "gear {}: {r} vs {exact}",
            i + 1
        );
    }
    let kiss = train.mode_clutch.kiss_pressure_pa / 1e5;
    assert!((d.mode_change.mode_clutch_kiss_bar - kiss).abs() <= 0.5 * KISS_RESOLUTION_BAR + 1e-12);
    let c = train.mode_clutch.capacity_nm_per_pa * 1e5;
    assert!(
        (d.mode_change.mode_clutch_capacity_nm_per_bar - c).abs()
            <= 0.5 * CAPACITY_RESOLUTION_NM_PER_BAR + 1e-12
    );
}

#[test]
fn the_fast_fill_times_are_each_elements_piston_stroke_at_the_fast_fill_pressure() {
    let cfg = plant::PlantConfig::builtin().expect("plant config");
    let train = plant::transmission::GearTrain::solve(&cfg.gear_train).expect("solves");
    let cal = controller::calibration::ControllerCalibration::builtin().expect("calibration");
    let sc = cal.tcu.shift_control.as_ref().expect("shift control");
    assert_eq!(
        sc.fast_fill_s.len(),
        train.elements.len(),
        "one per element slot"
    );
    let supply = sc.fast_fill_bar * 1.0e5;
    for (e, &t_cal) in train.elements.iter().zip(&sc.fast_fill_s) {
        let fill = cfg.plant.transmission.piston_fill.for_element(
            e,
            cfg.hydraulics.atf.density_kg_m3,
            shm_schema::STEP_S,
        );
        let t = fill.stroke_time_s(supply);
        assert!(
            (t - t_cal).abs() <= 0.5e-3 + 1e-12,
            "{}: controller.toml fast_fill_s {t_cal} s, its piston strokes in {t:.4} s at {} bar",
            e.name,
            sc.fast_fill_bar
        );
    }
}

#[test]
fn the_mode_clutch_fill_time_is_its_piston_stroke_at_the_fill_pressure() {
    let cfg = plant::PlantConfig::builtin().expect("plant config");
    let train = plant::transmission::GearTrain::solve(&cfg.gear_train).expect("solves");
    let cal = controller::Calibration::builtin().expect("calibration");
    let m = &cal.controller.mode_change;
    let fill = cfg.plant.mode_clutch.piston_fill.for_element(
        &train.mode_clutch,
        cfg.hydraulics.atf.density_kg_m3,
        shm_schema::STEP_S,
    );
    let t = fill.stroke_time_s(m.mode_clutch_fill_bar * 1.0e5);
    assert!(
        (t - m.mode_clutch_fill_s).abs() <= 0.5e-3 + 1e-12,
        "controller.toml mode_clutch_fill_s {} s, the mode clutch's piston strokes in {t:.4} s at {} bar",
        m.mode_clutch_fill_s,
        m.mode_clutch_fill_bar
    );
    // The fill pressure is the regulator's floor: the line gives it whenever a pump runs.
    assert_eq!(
        m.mode_clutch_fill_bar * 1.0e5,
        cal.line_pressure.p_init_pa()
    );
}
