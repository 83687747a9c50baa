//! Pins the wire layout. A failure here means the contract changed: bump SCHEMA_VERSION and the
//! `vN` in the type names, then update these numbers in the same change.

use core::mem::{align_of, offset_of, size_of};
use shm_schema::{ControlCommand, Header, PlantState, ZeroCopySend, SCHEMA_VERSION};

#[test]
fn header_layout_is_pinned() {
    assert_eq!(size_of::<Header>(), 32);
    assert_eq!(align_of::<Header>(), 8);
    assert_eq!(offset_of!(Header, schema_version), 0);
    assert_eq!(offset_of!(Header, run_tag), 4);
    assert_eq!(offset_of!(Header, step), 8);
    assert_eq!(offset_of!(Header, sim_time_s), 16);
    assert_eq!(offset_of!(Header, send_time_ns), 24);
}

#[test]
fn plant_state_layout_is_pinned() {
    assert_eq!(size_of::<PlantState>(), 280);
    assert_eq!(align_of::<PlantState>(), 8);
    assert_eq!(offset_of!(PlantState, header), 0);
    assert_eq!(offset_of!(PlantState, accel_pedal), 32);
    assert_eq!(offset_of!(PlantState, soc), 112);
    assert_eq!(offset_of!(PlantState, line_pressure_pa), 152);
    assert_eq!(offset_of!(PlantState, element_pressure_pa), 192);
    assert_eq!(offset_of!(PlantState, gear), 256);
    assert_eq!(offset_of!(PlantState, fault_flags), 276);
}

#[test]
fn control_command_layout_is_pinned() {
    assert_eq!(size_of::<ControlCommand>(), 192);
    assert_eq!(align_of::<ControlCommand>(), 8);
    assert_eq!(offset_of!(ControlCommand, engine_torque_nm), 32);
    assert_eq!(offset_of!(ControlCommand, element_pressure_pa), 72);
    assert_eq!(offset_of!(ControlCommand, lcsv_current_a), 136);
    assert_eq!(offset_of!(ControlCommand, gear_cmd), 168);
    assert_eq!(offset_of!(ControlCommand, calibration_id), 188);
}

#[test]
fn type_names_carry_the_schema_version() {
    let v = format!(".v{SCHEMA_VERSION}");
    // SAFETY: type_name is unsafe only because implementors promise the name identifies the
    // layout; reading it has no precondition.
    unsafe {
        assert!(PlantState::type_name().ends_with(&v));
        assert!(ControlCommand::type_name().ends_with(&v));
        assert!(Header::type_name().ends_with(&v));
    }
}
