//! Issue 14: the MOP is sized from the paper's hot flow requirement and the EOP's cut-out, its
//! seal-ring losses scale with line pressure, and the paper's eq. 2 is a selectable power model.

use plant::hydraulics::{HydraulicsParams, Mop, PumpPowerModel};

const L_PER_M3: f64 = 1000.0;
const CC_PER_L: f64 = 1000.0;

#[test]
fn the_mop_displacement_is_the_hot_flow_requirement_over_the_eop_cut_out_speed() {
    let p = HydraulicsParams::builtin().unwrap();
    let n_rpm = p
        .mop
        .sizing_speed_rpm
        .expect("the built-in MOP names the speed it is sized for");
    let derived_cc =
        p.flow_demand.hot_flow_l_min * CC_PER_L / (p.mop.volumetric_efficiency * n_rpm);
    // The file carries the derivation rounded to 0.1 cc/rev.
    assert!(
        (p.mop.displacement_cc_per_rev - derived_cc).abs() <= 0.05,
        "hydraulics.toml mop.displacement_cc_per_rev = {} but the hot flow over the cut-out gives {derived_cc:.3}",
        p.mop.displacement_cc_per_rev
    );
    // At the sizing speed the MOP delivers the hot requirement.
    let mop = Mop::new(&p.mop);
    let w = n_rpm * std::f64::consts::TAU / 60.0;
    let q_l_min = mop.flow_m3_s(w) * L_PER_M3 * 60.0;
    assert!(
        (q_l_min - p.flow_demand.hot_flow_l_min).abs() < 0.05,
        "{q_l_min} L/min"
    );
}

#[test]
fn seal_ring_losses_scale_the_torque_with_line_pressure() {
    let p = HydraulicsParams::builtin().unwrap();
    let mut no_seal = p.mop;
    no_seal.seal_ring_efficiency = 1.0;
    let (with, without) = (Mop::new(&p.mop), Mop::new(&no_seal));
    let w = 200.0;
    for bar in [4.0, 8.0, 16.0] {
        let a = with.point(w, bar * 1e5, 0.0).torque_nm;
        let b = without.point(w, bar * 1e5, 0.0).torque_nm;
        assert!((a * p.mop.seal_ring_efficiency - b).abs() < 1e-12 * b.max(1.0));
    }
    let t4 = with.point(w, 4e5, 0.0).torque_nm;
    let t8 = with.point(w, 8e5, 0.0).torque_nm;
    assert!((t8 - 2.0 * t4).abs() < 1e-12);
}

#[test]
fn required_flow_power_follows_demand_not_speed_and_displacement_power_follows_speed() {
    let p = HydraulicsParams::builtin().unwrap();
    let mut rf = p.mop;
    rf.pump_power_model = PumpPowerModel::RequiredFlow;
    let (disp, req) = (Mop::new(&p.mop), Mop::new(&rf));
    let (pa, q_req) = (6e5, 10.0 / L_PER_M3 / 60.0); // 6 bar, 10 L/min
    let eta =
        p.mop.volumetric_efficiency * p.mop.mechanical_efficiency * p.mop.seal_ring_efficiency;
    // Fast enough that the MOP delivers more than the demand: power P Qreq / eta at any speed.
    for w in [150.0, 300.0, 600.0] {
        assert!(req.flow_m3_s(w) > q_req);
        let pt = req.point(w, pa, q_req);
        assert!(
            (pt.shaft_power_w - pa * q_req / eta).abs() < 1e-9,
            "{w}: {pt:?}"
        );
    }
    let d1 = disp.point(150.0, pa, q_req).shaft_power_w;
    let d2 = disp.point(300.0, pa, q_req).shaft_power_w;
    assert!((d2 - 2.0 * d1).abs() < 1e-9);
    // Below the demand the MOP can only give what it delivers; at standstill nothing.
    let slow = 20.0;
    assert!(req.flow_m3_s(slow) < q_req);
    let pt = req.point(slow, pa, q_req);
    assert!((pt.shaft_power_w - pa * req.flow_m3_s(slow) / eta).abs() < 1e-9);
    assert_eq!(req.point(0.0, pa, q_req).shaft_power_w, 0.0);
    // Eq. 2 with the delivered flow is the displacement model.
    let q = disp.flow_m3_s(300.0);
    assert!((disp.point(300.0, pa, q).shaft_power_w - pa * q / eta).abs() < 1e-9);
}
