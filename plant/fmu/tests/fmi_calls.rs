//! The FMI calls beside the plain closed loop: a doStep over several internal steps, saved and
//! restored states, and what the FMU refuses (with the message it logs).

mod common;

use std::ffi::{c_void, CString};

use common::Fmu;
use hev_plant::abi::*;
use shm_schema::STEP_S;

fn initialised(t0: f64, duration: f64) -> Fmu {
    let fmu = Fmu::instantiate("calls");
    assert_eq!(fmu.set_f64("t0_s", t0), FMI3_OK);
    assert_eq!(fmu.set_f64("duration_s", duration), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_OK, "{}", fmu.last_log());
    fmu
}

fn drive(fmu: &Fmu) {
    assert_eq!(fmu.set_f64("cmd.motor_torque_nm", 60.0), FMI3_OK);
    assert_eq!(fmu.set_f64("cmd.lcsv_current_a", 0.3), FMI3_OK);
    assert_eq!(fmu.set_f64("cmd.eop_speed_rad_s", 200.0), FMI3_OK);
    for i in 0..8 {
        assert_eq!(
            fmu.set_f64(&format!("cmd.element_pressure_pa[{i}]"), 6.0e5),
            FMI3_OK
        );
    }
}

#[test]
fn one_do_step_of_25_ms_equals_25_steps_of_1_ms() {
    let a = initialised(340.0, 2.0);
    let b = initialised(340.0, 2.0);
    drive(&a);
    drive(&b);
    for n in 0..40u64 {
        let t = n as f64 * 0.025;
        assert_eq!(a.do_step(t, 0.025).0, FMI3_OK, "{}", a.last_log());
        for j in 0..25u64 {
            assert_eq!(b.do_step(t + j as f64 * STEP_S, STEP_S).0, FMI3_OK);
        }
        assert_eq!(a.read_state(), b.read_state(), "after {} s", t + 0.025);
    }
    assert_eq!(a.get_f64("time"), 1.0);
    assert_eq!(a.get_string("trace_digest"), b.get_string("trace_digest"));
}

#[test]
fn a_restored_state_repeats_the_same_future_bit_for_bit() {
    let fmu = initialised(340.0, 5.0);
    drive(&fmu);
    assert_eq!(fmu.do_step(0.0, 1.0).0, FMI3_OK);
    let mut saved: *mut c_void = std::ptr::null_mut();
    assert_eq!(unsafe { fmi3GetFMUState(fmu.inst, &mut saved) }, FMI3_OK);
    assert!(!saved.is_null());
    let at_save = fmu.read_state();
    assert_eq!(fmu.do_step(1.0, 2.0).0, FMI3_OK);
    let first = (fmu.read_state(), fmu.get_string("trace_digest"));
    assert_ne!(first.0, at_save);
    assert_eq!(unsafe { fmi3SetFMUState(fmu.inst, saved) }, FMI3_OK);
    assert_eq!(fmu.read_state(), at_save);
    assert_eq!(fmu.get_f64("time"), 1.0);
    assert_eq!(fmu.do_step(1.0, 2.0).0, FMI3_OK);
    assert_eq!((fmu.read_state(), fmu.get_string("trace_digest")), first);
    assert_eq!(unsafe { fmi3FreeFMUState(fmu.inst, &mut saved) }, FMI3_OK);
    assert!(saved.is_null());
}

#[test]
fn a_step_that_is_not_a_whole_number_of_ms_is_refused_naming_the_step() {
    let fmu = initialised(0.0, 2.0);
    assert_eq!(fmu.do_step(0.0, 0.0015).0, FMI3_ERROR);
    let msg = fmu.last_log();
    assert!(
        msg.contains("communicationStepSize = 0.0015 s") && msg.contains("whole multiple"),
        "{msg}"
    );
    assert_eq!(
        fmu.do_step(0.5, 0.001).0,
        FMI3_ERROR,
        "a time the FMU is not at"
    );
    assert!(
        fmu.last_log().contains("the FMU is at 0 s"),
        "{}",
        fmu.last_log()
    );
    // Past the slice's end.
    assert_eq!(fmu.do_step(0.0, 2.0).0, FMI3_OK);
    let (s, ended) = fmu.do_step(2.0, 0.001);
    assert_eq!(s, FMI3_ERROR);
    assert!(!ended);
    assert!(
        fmu.last_log().contains("the cycle slice ends at 2 s"),
        "{}",
        fmu.last_log()
    );
}

#[test]
fn the_slice_end_is_reported_as_terminate_simulation() {
    let fmu = initialised(0.0, 0.5);
    let (s, ended) = fmu.do_step(0.0, 0.5);
    assert_eq!(s, FMI3_OK);
    assert!(ended);
}

#[test]
fn a_bad_cycle_or_slice_is_refused_at_initialization_naming_it() {
    let fmu = Fmu::instantiate("bad_cycle");
    assert_eq!(fmu.set_string("cycle", "/nonexistent/cycle.csv"), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_ERROR);
    let msg = fmu.last_log();
    assert!(msg.contains("/nonexistent/cycle.csv"), "{msg}");

    let fmu = Fmu::instantiate("bad_slice");
    assert_eq!(fmu.set_f64("t0_s", -1.0), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_ERROR);
    assert!(fmu.last_log().contains("t0_s = -1"), "{}", fmu.last_log());

    let fmu = Fmu::instantiate("past_end");
    assert_eq!(fmu.set_f64("t0_s", 5000.0), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_ERROR);
    assert!(fmu.last_log().contains("t0 = 5000"), "{}", fmu.last_log());
}

#[test]
fn parameters_are_fixed_after_initialization_and_outputs_cannot_be_set() {
    let fmu = initialised(0.0, 1.0);
    assert_eq!(fmu.set_f64("t0_s", 1.0), FMI3_ERROR);
    assert!(
        fmu.last_log().contains("t0_s is a fixed parameter"),
        "{}",
        fmu.last_log()
    );
    assert_eq!(fmu.set_f64("state.soc", 0.5), FMI3_ERROR);
    assert!(
        fmu.last_log().contains("state.soc is an output"),
        "{}",
        fmu.last_log()
    );
    let vr = [fmu.vr("state.gear")];
    let mut x = [0.0f64];
    let s = unsafe { fmi3GetFloat64(fmu.inst, vr.as_ptr(), 1, x.as_mut_ptr(), 1) };
    assert_eq!(s, FMI3_ERROR);
    assert!(
        fmu.last_log().contains("is an Int32, not a Float64"),
        "{}",
        fmu.last_log()
    );
}

#[test]
fn a_description_from_another_build_is_refused_at_instantiation() {
    let name = CString::new("other").unwrap();
    let token = CString::new("{00000000-0000-0000-0000-000000000000}").unwrap();
    let inst = unsafe {
        fmi3InstantiateCoSimulation(
            name.as_ptr(),
            token.as_ptr(),
            std::ptr::null(),
            false,
            false,
            false,
            false,
            std::ptr::null(),
            0,
            std::ptr::null_mut(),
            None,
            std::ptr::null(),
        )
    };
    assert!(inst.is_null());
}
