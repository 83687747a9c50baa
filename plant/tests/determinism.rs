//! Issue 3: two runs of the same command sequence give bit-identical state.

mod common;

use plant::{Plant, PlantConfig};
use shm_schema::{ControlCommand, PlantState};
use xxhash_rust::xxh3::Xxh3;

/// Hashes every field of the state by construction: the derived `Debug` text names each field
/// and prints floats in their shortest round-trip form, so a field added to `PlantState` is
/// hashed without this test changing (the trace row's generated `hash_into` does the same for
/// the trace's columns).
fn hash_state(h: &mut Xxh3, s: &PlantState) {
    h.update(format!("{s:?}").as_bytes());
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
