//! Hydraulics: LCSV characteristic, regulator hysteresis and response, pumps, flow demand, sag,
//! and parameter validation.

use plant::hydraulics::{
    lcsv_current_for_line_pressure_a, lcsv_pressure_pa, line_pressure_cmd_pa, Hydraulics,
    HydraulicsError, HydraulicsInput, HydraulicsParams, Viscosity,
};

const BAR: f64 = 1.0e5;
const DT: f64 = 1.0e-3;
const L_MIN: f64 = 1.0e-3 / 60.0;

fn params() -> HydraulicsParams {
    HydraulicsParams::builtin().expect("built-in hydraulics.toml is valid")
}

fn rpm(n: f64) -> f64 {
    n * std::f64::consts::TAU / 60.0
}

/// Plenty of flow: MOP at 3000 rpm and the EOP at full speed.
fn well_fed(current_a: f64) -> HydraulicsInput {
    HydraulicsInput {
        lcsv_current_a: current_a,
        input_speed_rad_s: rpm(3000.0),
        eop_speed_cmd_rad_s: rpm(2500.0),
    }
}

fn run(h: &mut Hydraulics, inp: &HydraulicsInput, seconds: f64) -> f64 {
    let steps = (seconds / DT).round() as usize;
    for _ in 0..steps {
        h.step(inp, DT);
    }
    h.output().line_pressure_pa
}

#[test]
fn vfs_characteristic_endpoints_and_normal_high() {
    let p = params();
    assert!((lcsv_pressure_pa(&p, 0.050) - 500.0e3).abs() < 1e-6);
    assert!((lcsv_pressure_pa(&p, 0.850) - 10.0e3).abs() < 1e-6);
    // Normal-high: no current (and anything below 50 mA) gives the maximum signal.
    assert_eq!(lcsv_pressure_pa(&p, 0.0), lcsv_pressure_pa(&p, 0.050));
    assert_eq!(lcsv_pressure_pa(&p, 0.020), lcsv_pressure_pa(&p, 0.050));
    assert_eq!(lcsv_pressure_pa(&p, 1.2), lcsv_pressure_pa(&p, 0.850));
    // Linear in between: 450 mA is half-way.
    assert!((lcsv_pressure_pa(&p, 0.450) - 255.0e3).abs() < 1e-6);
    // Strictly falling on the sloped part.
    let mut last = f64::INFINITY;
    for k in 0..=80 {
        let i = 0.050 + 0.010 * k as f64;
        let s = lcsv_pressure_pa(&p, i);
        assert!(s < last, "signal not falling at {i} A");
        last = s;
    }
}

#[test]
fn regulator_maps_signal_range_onto_pinit_pmax() {
    let p = params();
    assert!((line_pressure_cmd_pa(&p, 0.0) - p.regulator.p_max_bar * BAR).abs() < 1e-6);
    assert!((line_pressure_cmd_pa(&p, 0.850) - p.regulator.p_init_bar * BAR).abs() < 1e-6);
    for target_bar in [4.0, 5.5, 8.0, 12.3, 16.0] {
        let i = lcsv_current_for_line_pressure_a(&p, target_bar * BAR);
        let back = line_pressure_cmd_pa(&p, i);
        assert!(
            (back - target_bar * BAR).abs() < 1e-6,
            "{target_bar} bar -> {i} A -> {back} Pa"
        );
    }
}

#[test]
fn zero_current_gives_pmax_from_below_and_above() {
    let p = params();
    let pmax = p.regulator.p_max_bar * BAR;
    let mut h = Hydraulics::new(&p);
    // From a drained line, and after sitting at Pinit, zero current brings the line to Pmax.
    let got = run(&mut h, &well_fed(0.0), 1.0);
    assert!((got - pmax).abs() < 1.0, "from drained: {got} Pa");
    h.settle(&well_fed(0.850));
    let got = run(&mut h, &well_fed(0.0), 1.0);
    assert!((got - pmax).abs() < 1.0, "from Pinit: {got} Pa");
    assert_eq!(h.output().line_pressure_cmd_pa, pmax);
}

#[test]
fn step_up_settles_within_hysteresis_band_below_command() {
    let p = params();
    let phys = p.regulator.hysteresis_bar * BAR;
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(lcsv_current_for_line_pressure_a(&p, 6.0 * BAR)));
    let cmd = 12.0 * BAR;
    let inp = well_fed(lcsv_current_for_line_pressure_a(&p, cmd));
    let got = run(&mut h, &inp, 1.0);
    assert!(
        got <= cmd + 1.0 && got >= cmd - phys - 1.0,
        "settled {got} Pa for {cmd}"
    );
    // A rise of more than Phys ends on the lower branch, a full band below the command.
    assert!(
        (got - (cmd - phys)).abs() < 1.0,
        "settled {got} Pa, expected cmd - Phys"
    );
}

#[test]
fn step_down_settles_on_the_command() {
    let p = params();
    let phys = p.regulator.hysteresis_bar * BAR;
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(lcsv_current_for_line_pressure_a(&p, 12.0 * BAR)));
    let cmd = 6.0 * BAR;
    let got = run(
        &mut h,
        &well_fed(lcsv_current_for_line_pressure_a(&p, cmd)),
        1.0,
    );
    assert!(
        got <= cmd + 1.0 && got >= cmd - phys - 1.0,
        "settled {got} Pa for {cmd}"
    );
    assert!(
        (got - cmd).abs() < 1.0,
        "falling command lands on the nominal branch: {got}"
    );
}

#[test]
fn reversal_inside_the_band_does_not_move_the_pressure() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(lcsv_current_for_line_pressure_a(&p, 10.0 * BAR)));
    let before = h.output().line_pressure_pa;
    // Command up by 0.3 bar (< Phys = 0.5 bar): the valve does not follow.
    let got = run(
        &mut h,
        &well_fed(lcsv_current_for_line_pressure_a(&p, 10.3 * BAR)),
        0.5,
    );
    assert!((got - before).abs() < 1e-6, "moved from {before} to {got}");
}

#[test]
fn line_pressure_responds_first_order_with_the_configured_time_constant() {
    let p = params();
    let tau = p.regulator_response.time_constant_s;
    let mut h = Hydraulics::new(&p);
    let (p0, p1) = (14.0 * BAR, 6.0 * BAR);
    h.settle(&well_fed(lcsv_current_for_line_pressure_a(&p, p0)));
    let got = run(
        &mut h,
        &well_fed(lcsv_current_for_line_pressure_a(&p, p1)),
        tau,
    );
    let expected = p1 + (p0 - p1) * (-1.0f64).exp();
    assert!(
        (got - expected).abs() < 1.0,
        "after tau: {got} Pa, expected {expected}"
    );
}

#[test]
fn viscosity_fit_passes_through_its_points() {
    let p = params();
    let v = Viscosity::from_params(&p);
    assert!((v.cst_at(p.atf.viscosity_ref1_temp_c) - p.atf.viscosity_ref1_cst).abs() < 1e-9);
    assert!((v.cst_at(p.atf.viscosity_ref2_temp_c) - p.atf.viscosity_ref2_cst).abs() < 1e-9);
    assert!(v.cst_at(-30.0) > 1000.0 && v.cst_at(120.0) < 6.0);
}

#[test]
fn flow_demand_is_3_l_min_cold_and_23_l_min_hot_at_reference_pressure_and_monotone() {
    let p = params();
    let h = Hydraulics::new(&p);
    let d = h.demand();
    assert!((d.flow_at_ref_m3_s(-30.0) / L_MIN - 3.0).abs() < 1e-9);
    assert!((d.flow_at_ref_m3_s(120.0) / L_MIN - 23.0).abs() < 1e-9);
    let mut last = 0.0;
    for k in 0..=150 {
        let t = -30.0 + k as f64;
        let q = d.flow_at_ref_m3_s(t);
        assert!(q > last, "demand not rising at {t} C");
        last = q;
    }
    // The evaluated-at-temperature path agrees with the reference one.
    let mut hot = Hydraulics::new(&p);
    hot.set_atf_temp_c(120.0);
    let q = hot
        .demand()
        .flow_m3_s(p.flow_demand.reference_pressure_bar * BAR);
    assert!((q / L_MIN - 23.0).abs() < 1e-9);
}

#[test]
fn flow_demand_grows_with_pressure() {
    let p = params();
    let h = Hydraulics::new(&p);
    let d = h.demand();
    let mut last = d.flow_m3_s(0.0);
    assert_eq!(last, 0.0);
    for k in 1..=32 {
        let q = d.flow_m3_s(0.5 * BAR * k as f64);
        assert!(q > last);
        last = q;
    }
    // Inverse: the pressure at which the demand equals a flow.
    for p_bar in [0.5, 4.0, 10.0, 16.0] {
        let q = d.flow_m3_s(p_bar * BAR);
        assert!((d.pressure_for_flow_pa(q) - p_bar * BAR).abs() < 1e-6 * BAR);
    }
}

#[test]
fn mop_torque_and_power_scale_with_line_pressure() {
    let p = params();
    let w = rpm(2000.0);
    let at = |bar: f64| {
        let mut h = Hydraulics::new(&p);
        h.settle(&HydraulicsInput {
            lcsv_current_a: lcsv_current_for_line_pressure_a(&p, bar * BAR),
            input_speed_rad_s: w,
            eop_speed_cmd_rad_s: rpm(2500.0),
        })
    };
    let lo = at(4.0);
    let hi = at(16.0);
    assert!(!lo.flow_limited && !hi.flow_limited);
    assert!((hi.mop_torque_nm / lo.mop_torque_nm - 4.0).abs() < 1e-9);
    assert!((hi.mop_power_w / lo.mop_power_w - 4.0).abs() < 1e-9);
    // Same flow at both pressures: fixed displacement, excess spilled.
    assert_eq!(lo.mop_flow_m3_s, hi.mop_flow_m3_s);
    // T = P D / (2 pi eta_mech eta_seal), P_shaft = T w = P Q / (eta_vol eta_mech eta_seal)
    // (eq. 2 with the seal rings' drag).
    let d_m3 = p.mop.displacement_cc_per_rev * 1e-6;
    let hm = p.mop.mechanical_efficiency * p.mop.seal_ring_efficiency;
    let t = 16.0 * BAR * d_m3 / (std::f64::consts::TAU * hm);
    assert!((hi.mop_torque_nm - t).abs() < 1e-9);
    assert!((hi.mop_power_w - hi.mop_torque_nm * w).abs() < 1e-9);
    let eta = p.mop.volumetric_efficiency * hm;
    assert!((hi.mop_power_w - 16.0 * BAR * hi.mop_flow_m3_s / eta).abs() < 1e-6);
    let q = p.mop.volumetric_efficiency * d_m3 * 2000.0 / 60.0;
    assert!((hi.mop_flow_m3_s - q).abs() < 1e-12);
}

#[test]
fn mop_does_nothing_at_standstill_or_backwards() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    for w in [0.0, -50.0, f64::NAN] {
        let out = h.step(
            &HydraulicsInput {
                lcsv_current_a: 0.0,
                input_speed_rad_s: w,
                eop_speed_cmd_rad_s: 0.0,
            },
            DT,
        );
        assert_eq!(out.mop_flow_m3_s, 0.0);
        assert_eq!(out.mop_torque_nm, 0.0);
        assert_eq!(out.mop_power_w, 0.0);
    }
}

#[test]
fn eop_electric_power_follows_eq2_through_motor_and_dcdc_and_is_zero_when_off() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    let inp = HydraulicsInput {
        lcsv_current_a: lcsv_current_for_line_pressure_a(&p, 8.0 * BAR),
        input_speed_rad_s: 0.0,
        eop_speed_cmd_rad_s: rpm(2000.0),
    };
    let out = h.settle(&inp);
    let e = &p.eop;
    let eta =
        e.volumetric_efficiency * e.mechanical_efficiency * e.motor_efficiency * e.dcdc_efficiency;
    assert!(out.eop_flow_m3_s > 0.0);
    let expected = out.line_pressure_pa * out.eop_flow_m3_s / eta;
    assert!((out.eop_electric_power_w - expected).abs() < 1e-9 * expected);
    let q = e.volumetric_efficiency * e.displacement_cc_per_rev * 1e-6 * 2000.0 / 60.0;
    assert!((out.eop_flow_m3_s - q).abs() < 1e-12);
    // Off, and below the minimum speed, draws nothing and delivers nothing.
    for cmd in [0.0, rpm(50.0), -10.0, f64::NAN] {
        let out = h.step(
            &HydraulicsInput {
                eop_speed_cmd_rad_s: cmd,
                ..inp
            },
            DT,
        );
        assert_eq!(out.eop_electric_power_w, 0.0);
        assert_eq!(out.eop_flow_m3_s, 0.0);
    }
    // Above the maximum speed: clamped.
    let out = h.step(
        &HydraulicsInput {
            eop_speed_cmd_rad_s: rpm(9000.0),
            ..inp
        },
        DT,
    );
    assert!((out.eop_speed_rad_s - rpm(e.max_speed_rpm)).abs() < 1e-9);
}

#[test]
fn line_drains_with_pumps_stopped() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(lcsv_current_for_line_pressure_a(&p, 10.0 * BAR)));
    let stopped = HydraulicsInput {
        lcsv_current_a: 0.0,
        input_speed_rad_s: 0.0,
        eop_speed_cmd_rad_s: 0.0,
    };
    let got = run(&mut h, &stopped, 1.0);
    assert!(got < 0.01 * BAR, "line still at {got} Pa with no flow");
    assert!(h.output().flow_limited);
}

#[test]
fn line_sags_where_pump_flow_meets_leakage() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    h.set_atf_temp_c(120.0);
    // MOP alone at 600 rpm into hot oil, command Pmax.
    let inp = HydraulicsInput {
        lcsv_current_a: 0.0,
        input_speed_rad_s: rpm(600.0),
        eop_speed_cmd_rad_s: 0.0,
    };
    let got = run(&mut h, &inp, 2.0);
    let out = h.output();
    assert!(out.flow_limited);
    assert!(
        got < p.regulator.p_max_bar * BAR - 1.0 * BAR,
        "no sag: {got} Pa"
    );
    assert!(got > 0.0);
    // Steady state: the system consumes what the pump delivers.
    assert!((out.demand_flow_m3_s - out.mop_flow_m3_s).abs() < 1e-6 * out.mop_flow_m3_s);
    // Adding the EOP lifts the line back to the command.
    let got = run(
        &mut h,
        &HydraulicsInput {
            eop_speed_cmd_rad_s: rpm(2500.0),
            input_speed_rad_s: rpm(2500.0),
            ..inp
        },
        2.0,
    );
    assert!(
        (got - p.regulator.p_max_bar * BAR).abs() < 1.0,
        "recovered to {got}"
    );
    assert!(!h.output().flow_limited);
}

#[test]
fn non_finite_inputs_keep_the_state_finite() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(0.4));
    let bad = HydraulicsInput {
        lcsv_current_a: f64::NAN,
        input_speed_rad_s: f64::INFINITY,
        eop_speed_cmd_rad_s: f64::NAN,
    };
    for dt in [DT, f64::NAN, -1.0, 0.0] {
        let out = h.step(&bad, dt);
        assert!(out.line_pressure_pa.is_finite() && out.mop_torque_nm.is_finite());
        assert!(out.eop_electric_power_w.is_finite() && out.demand_flow_m3_s.is_finite());
    }
}

#[test]
fn two_runs_are_bit_identical() {
    let p = params();
    let trace = |h: &mut Hydraulics| {
        let mut acc = Vec::new();
        for k in 0..3000 {
            let x = k as f64 * DT;
            let inp = HydraulicsInput {
                lcsv_current_a: 0.45 + 0.4 * (7.0 * x).sin(),
                input_speed_rad_s: rpm(800.0 + 700.0 * (3.0 * x).cos()),
                eop_speed_cmd_rad_s: if k % 700 < 300 { rpm(2000.0) } else { 0.0 },
            };
            acc.push(h.step(&inp, DT).line_pressure_pa.to_bits());
        }
        acc
    };
    assert_eq!(
        trace(&mut Hydraulics::new(&p)),
        trace(&mut Hydraulics::new(&p))
    );
}

fn with(edit: impl Fn(&mut toml::Table)) -> Result<HydraulicsParams, HydraulicsError> {
    let mut t: toml::Table = plant::hydraulics::params::BUILTIN_TOML.parse().unwrap();
    edit(&mut t);
    HydraulicsParams::from_toml_str(&toml::to_string(&t).unwrap(), "test.toml")
}

fn set(t: &mut toml::Table, table: &str, key: &str, v: f64) {
    t[table]
        .as_table_mut()
        .unwrap()
        .insert(key.into(), toml::Value::Float(v));
}

#[test]
fn builtin_parameters_are_valid_and_keep_the_regulator_keys() {
    let p = params();
    assert_eq!(p.regulator.p_init_bar, 4.0);
    assert_eq!(p.regulator.p_max_bar, 16.0);
    assert_eq!(p.regulator.hysteresis_bar, 0.5);
    assert!(with(|_| {}).is_ok());
}

#[test]
fn efficiency_above_one_is_rejected_naming_file_key_and_range() {
    let e = with(|t| set(t, "mop", "volumetric_efficiency", 1.2)).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            HydraulicsError::OutOfRange {
                key: "mop.volumetric_efficiency",
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("test.toml") && msg.contains("1.2") && msg.contains("(0, 1]"),
        "{msg}"
    );
    let e = with(|t| set(t, "eop", "dcdc_efficiency", 0.0)).unwrap_err();
    assert!(e.to_string().contains("eop.dcdc_efficiency"), "{e}");
}

#[test]
fn non_positive_displacement_is_rejected() {
    let e = with(|t| set(t, "mop", "displacement_cc_per_rev", -12.0)).unwrap_err();
    assert!(e.to_string().contains("mop.displacement_cc_per_rev"), "{e}");
    let e = with(|t| set(t, "eop", "displacement_cc_per_rev", 0.0)).unwrap_err();
    assert!(e.to_string().contains("eop.displacement_cc_per_rev"), "{e}");
}

#[test]
fn pinit_not_below_pmax_is_rejected() {
    let e = with(|t| set(t, "regulator", "p_init_bar", 16.0)).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, HydraulicsError::Inconsistent { .. }), "{msg}");
    assert!(
        msg.contains("regulator.p_init_bar") && msg.contains("regulator.p_max_bar"),
        "{msg}"
    );
}

#[test]
fn other_bad_values_name_their_keys() {
    let cases: [(&str, &str, f64); 8] = [
        ("regulator", "hysteresis_bar", -0.1),
        ("regulator_response", "time_constant_s", 0.0),
        ("atf", "temp_c", 400.0),
        ("atf", "temp_c", f64::NAN),
        ("eop", "min_speed_rpm", 3000.0),
        ("lcsv", "current_at_max_signal_a", 0.9),
        ("flow_demand", "hot_flow_l_min", 2.0),
        ("flow_demand", "reference_pressure_bar", -1.0),
    ];
    for (table, key, v) in cases {
        let e = with(|t| set(t, table, key, v)).unwrap_err();
        assert!(
            e.to_string().contains(&format!("{table}.{key}")),
            "{table}.{key} = {v}: {e}"
        );
    }
}

#[test]
fn unknown_and_missing_keys_are_parse_errors_naming_the_key() {
    let e = with(|t| set(t, "mop", "displacement_cc", 12.0)).unwrap_err();
    assert!(matches!(e, HydraulicsError::Parse { .. }));
    assert!(
        e.to_string().contains("test.toml") && e.to_string().contains("displacement_cc"),
        "{e}"
    );
    let e = with(|t| {
        t["eop"].as_table_mut().unwrap().remove("dcdc_efficiency");
    })
    .unwrap_err();
    assert!(e.to_string().contains("dcdc_efficiency"), "{e}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(128))]

    /// Whatever the history of commands, a held command settles within [cmd - Phys, cmd].
    #[test]
    fn any_command_history_settles_within_the_band(
        currents in proptest::collection::vec(0.0f64..1.0, 1..16),
    ) {
        let p = params();
        let phys = p.regulator.hysteresis_bar * BAR;
        let tau = p.regulator_response.time_constant_s;
        let mut h = Hydraulics::new(&p);
        for &i in &currents {
            let got = run(&mut h, &well_fed(i), 12.0 * tau);
            let cmd = line_pressure_cmd_pa(&p, i);
            proptest::prop_assert!(got <= cmd + 10.0, "{got} above {cmd}");
            proptest::prop_assert!(got >= cmd - phys - 10.0, "{got} below {cmd} - Phys");
        }
    }
}

#[test]
fn new_system_is_drained_and_flow_limited() {
    let p = params();
    let out = Hydraulics::new(&p).output();
    assert_eq!(out.line_pressure_pa, 0.0);
    assert_eq!(out.line_pressure_cmd_pa, p.regulator.p_max_bar * BAR);
    assert!(out.flow_limited);
    assert_eq!(out.mop_power_w + out.eop_electric_power_w, 0.0);
    assert_eq!(out.atf_temp_c, p.atf.temp_c);
}

#[test]
fn invalid_dt_leaves_the_state_unchanged() {
    let p = params();
    let mut h = Hydraulics::new(&p);
    h.settle(&well_fed(0.6));
    let before = h;
    for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        h.step(&well_fed(0.1), dt);
        assert_eq!(h.hysteresis_state_pa(), before.hysteresis_state_pa());
        assert_eq!(
            h.output().line_pressure_pa,
            before.output().line_pressure_pa
        );
    }
    assert_eq!(Hydraulics::new(&p), Hydraulics::new(&p));
}
