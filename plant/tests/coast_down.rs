//! Issue 3: a coast-down from 100 km/h matches the road-load integral.
//!
//! In neutral with no brake, m_eq dv/dt = -(F_r + c v^2) with F_r = C_rr m g and
//! c = rho C_d A / 2, m_eq = m + J_w / r^2. With a = F_r / m_eq and b = c / m_eq:
//! v(t) = sqrt(a/b) tan(atan(v0 sqrt(b/a)) - sqrt(a b) t), and the kinetic energy lost equals the
//! road-load work (rolling + aero books).

use plant::{Cycle, Plant, PlantConfig};
use shm_schema::ControlCommand;

#[test]
fn coast_down_from_100_kmh_matches_the_closed_form_road_load_integral() {
    let mut cfg = PlantConfig::builtin().unwrap();
    cfg.plant.transmission.initial_gear = 0;
    let cycle = Cycle::from_csv_str("time_s,speed_kmh\n0,100\n60,100\n", "flat").unwrap();
    let mut plant = Plant::new(&cfg, cycle).unwrap();
    let v0 = 100.0 / 3.6;
    plant.set_vehicle_speed_mps(v0);
    let ke0 = plant.kinetic_energy_j();
    let vp = &cfg.plant.vehicle;
    let m_eq = vp.equivalent_mass_kg();
    let a = vp.rolling_resistance_coefficient * vp.mass_kg * vp.gravity_m_s2 / m_eq;
    let b = 0.5 * vp.air_density_kg_m3 * vp.drag_coefficient * vp.frontal_area_m2 / m_eq;
    let cmd = ControlCommand::default(); // gear 0, nothing applied
    for k in 1..=30_000u64 {
        plant.step(&cmd);
        if k % 5000 == 0 {
            let t = k as f64 * 1e-3;
            let v = (a / b).sqrt() * ((v0 * (b / a).sqrt()).atan() - (a * b).sqrt() * t).tan();
            let got = plant.vehicle_speed_mps();
            assert!(
                (got - v).abs() < 1e-3 * v0,
                "t = {t}: {got} vs closed form {v}"
            );
        }
    }
    let e = plant.totals().energy;
    let lost = ke0 - plant.kinetic_energy_j();
    let road = e.rolling_j + e.aero_j;
    assert!(lost > 0.3 * ke0);
    assert!(
        (road - lost).abs() < 1e-6 * lost,
        "road {road} vs kinetic {lost}"
    );
    assert_eq!(e.brake_j, 0.0);
}
