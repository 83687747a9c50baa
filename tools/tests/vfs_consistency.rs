//! The TCU carries its own copy of the line-pressure solenoid's characteristic, which `hil map`
//! writes into derived.toml from hydraulics.toml; it must agree with the plant's solenoid and
//! regulator, or every line-pressure command lands at the wrong pressure.

use controller::vfs::InverseVfs;
use controller::Calibration;
use plant::hydraulics::{line_pressure_cmd_pa, HydraulicsParams};

#[test]
fn the_tcu_inverse_vfs_lands_on_the_plant_regulator_pressure_it_asks_for() {
    let cal = Calibration::builtin().expect("calibration");
    let vfs = InverseVfs::new(&cal.controller.tcu.lcsv, "controller.toml").expect("vfs");
    let hyd = HydraulicsParams::builtin().expect("hydraulics");
    let p_init = hyd.regulator.p_init_bar * 1e5;
    let p_max = hyd.regulator.p_max_bar * 1e5;
    let mut p = p_init;
    while p <= p_max {
        let i = vfs.current_a(p);
        let got = line_pressure_cmd_pa(&hyd, i);
        assert!(
            (got - p).abs() < 1.0,
            "TCU asks {p} Pa with {i} A; the plant regulates to {got} Pa"
        );
        p += 0.25e5;
    }
    assert_eq!(
        line_pressure_cmd_pa(&hyd, 0.0),
        p_max,
        "normal-high: zero current is Pmax"
    );
}
