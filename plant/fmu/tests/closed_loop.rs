//! The FMU plant with the project's controller, driven through the FMI C functions at 1 ms,
//! reproduces the in-process run of a 60 s FTP-72 slice bit for bit: the same trace digest
//! (every bit of every trace row: speeds, line pressure, fuel, SOC, ...), the same fuel and SOC.

mod common;

use closed_loop::{build_controller, load_calibration, InProcessSpec};
use common::Fmu;
use hev_plant::abi::FMI3_OK;
use shm_schema::{Strategy, STEP_S};

/// The launch in EV, the change to HEV and the first shifts (FTP-72 from 340 s).
const T0_S: f64 = 340.0;
const DURATION_S: f64 = 60.0;

/// The closed loop over the FMU; `nudge_at`: at that step the motor torque command is moved by
/// 1e-6 N m.
fn fmu_closed_loop(strategy: Strategy, nudge_at: Option<u64>) -> (String, f64, f64, u64) {
    let mut ctrl =
        build_controller(load_calibration(None).expect("calibration"), strategy).expect("ctrl");
    let fmu = Fmu::instantiate("closed_loop");
    assert_eq!(fmu.set_string("cycle", "ftp72"), FMI3_OK);
    assert_eq!(fmu.set_f64("t0_s", T0_S), FMI3_OK);
    assert_eq!(fmu.set_f64("duration_s", DURATION_S), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_OK, "{}", fmu.last_log());
    let mut k = 0u64;
    let mut moved = false;
    loop {
        let state = fmu.read_state();
        assert_eq!(state.header.step, k);
        moved |= state.vehicle_speed_mps > 1.0;
        let mut cmd = ctrl.update(&state);
        if nudge_at == Some(k) {
            cmd.motor_torque_nm += 1e-6;
        }
        fmu.write_command(&cmd);
        let (s, ended) = fmu.do_step(k as f64 * STEP_S, STEP_S);
        assert_eq!(s, FMI3_OK, "doStep {k}: {}", fmu.last_log());
        k += 1;
        if ended {
            break;
        }
    }
    assert!(moved, "the slice drives off");
    (
        fmu.get_string("trace_digest"),
        fmu.get_f64("fuel_g"),
        fmu.get_f64("state.soc"),
        k,
    )
}

#[test]
fn fmu_plant_with_the_controller_equals_the_in_process_run_of_a_60_s_slice() {
    for strategy in [Strategy::Existing, Strategy::Optimal] {
        let mut spec = InProcessSpec::new("ftp72", strategy, "fmu-eq");
        spec.inputs.t0_s = Some(T0_S);
        spec.inputs.duration_s = Some(DURATION_S);
        let out = spec.run().expect("in-process run");
        let (digest, fuel_g, soc, steps) = fmu_closed_loop(strategy, None);
        assert_eq!(steps, 60_000);
        assert_eq!(steps, out.summary.steps, "{strategy}: steps");
        assert_eq!(digest, out.summary.trace_digest, "{strategy}: trace digest");
        assert_eq!(
            fuel_g.to_bits(),
            out.summary.fuel_g.to_bits(),
            "{strategy}: fuel"
        );
        assert_eq!(
            soc.to_bits(),
            out.summary.soc_end.to_bits(),
            "{strategy}: SOC"
        );
        assert!(out.summary.shifts > 0 && out.summary.mode_changes > 0);
        println!("{strategy}: digest {digest}, fuel {fuel_g} g, SOC {soc}");
    }
}

#[test]
fn a_micro_newton_metre_on_one_input_at_one_step_changes_the_digest() {
    let (a, ..) = fmu_closed_loop(Strategy::Optimal, None);
    let (b, ..) = fmu_closed_loop(Strategy::Optimal, Some(20_000));
    assert_ne!(
        a, b,
        "the digest does not see 1e-6 N m more motor torque at one step"
    );
}
