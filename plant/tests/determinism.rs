//! Issue 3: two runs of the same command sequence give bit-identical state.

mod common;

use plant::{Plant, PlantConfig};
use shm_schema::{ControlCommand, PlantState};
use xxhash_rust::xxh3::Xxh3;

fn hash_state(h: &mut Xxh3, s: &PlantState) {
    h.update(&s.header.step.to_le_bytes());
    for v in [
        s.header.sim_time_s,
        s.accel_pedal,
        s.brake_pedal,
        s.vehicle_speed_mps,
        s.vehicle_accel_mps2,
        s.engine_speed_rad_s,
        s.input_speed_rad_s,
        s.output_speed_rad_s,
        s.engine_max_torque_nm,
        s.motor_max_torque_nm,
        s.motor_min_torque_nm,
        s.soc,
        s.battery_voltage_v,
        s.battery_current_a,
        s.battery_max_discharge_w,
        s.battery_max_charge_w,
        s.line_pressure_pa,
        s.atf_temp_c,
        s.mop_flow_m3_s,
        s.demand_flow_m3_s,
        s.mode_clutch_pressure_pa,
    ]
    .iter()
    .chain(s.element_pressure_pa.iter())
    {
        h.update(&v.to_bits().to_le_bytes());
    }
    for v in [
        s.gear as u32,
        s.shift_phase,
        s.engine_state,
        s.mode_clutch_state,
        s.slip_flags,
        s.fault_flags,
    ] {
        h.update(&v.to_le_bytes());
    }
}

/// Records the command sequence of a scripted run, then replays it open loop.
fn record() -> Vec<ControlCommand> {
    let cfg = PlantConfig::builtin().unwrap();
    let mut plant = Plant::new(&cfg, common::manoeuvre_cycle()).unwrap();
    let mut script = common::Script::new(&cfg);
    let mut cmds = Vec::new();
    common::run(&mut plant, &mut script, |_, _, c| cmds.push(*c));
    cmds
}

fn replay(cmds: &[ControlCommand]) -> (u64, plant::Totals) {
    let cfg = PlantConfig::builtin().unwrap();
    let mut plant = Plant::new(&cfg, common::manoeuvre_cycle()).unwrap();
    let mut h = Xxh3::new();
    for c in cmds {
        hash_state(&mut h, &plant.sensors());
        plant.trace_row().hash_into(&mut h);
        plant.step(c);
    }
    hash_state(&mut h, &plant.sensors());
    (h.digest(), plant.totals().clone())
}

#[test]
fn two_runs_of_the_same_command_sequence_are_bit_identical() {
    let cmds = record();
    assert_eq!(cmds.len(), 60_000);
    let (a, ta) = replay(&cmds);
    let (b, tb) = replay(&cmds);
    assert_eq!(a, b);
    assert_eq!(ta, tb);
    assert!(ta.shifts > 0 && ta.fuel_g > 0.0);
}

#[test]
fn the_state_digest_sees_a_one_ulp_change_of_one_command() {
    let cmds = record();
    let (a, _) = replay(&cmds);
    let mut changed = cmds.clone();
    let c = &mut changed[30_000];
    c.motor_torque_nm = f64::from_bits(c.motor_torque_nm.to_bits() + 1);
    let (b, _) = replay(&changed);
    assert_ne!(a, b);
}
