//! Issue 3: over a 60 s scripted manoeuvre (EV launch, shifts, engine start and HEV drive,
//! engine stop, regenerative braking, idle) the energy books close within 0.5 %.

mod common;

use plant::{Plant, PlantConfig};

#[test]
fn energy_books_close_within_half_a_percent_over_a_60_s_manoeuvre() {
    let cfg = PlantConfig::builtin().unwrap();
    let mut plant = Plant::new(&cfg, common::manoeuvre_cycle()).unwrap();
    let mut script = common::Script::new(&cfg);
    let mut max_err_kmh: f64 = 0.0;
    common::run(&mut plant, &mut script, |p, _s, _c| {
        let r = p.trace_row();
        if r.time_s > 3.0 {
            max_err_kmh = max_err_kmh.max((r.vehicle_speed_kmh - r.target_speed_kmh).abs());
        }
        if std::env::var_os("PLANT_TRACE").is_some() && r.step % 250 == 0 {
            let mut out = std::io::stdout();
            r.write_csv(&mut out).unwrap();
        }
    });
    let t = plant.totals();
    let e = &t.energy;
    println!("{t:#?}");
    println!(
        "residual {} J of throughput {} J; speed error max {max_err_kmh} km/h",
        e.residual_j(),
        e.throughput_j()
    );
    // The manoeuvre exercises every book.
    assert!(e.fuel_j > 0.0 && t.fuel_g > 0.0);
    assert!(e.mop_j > 0.0 && e.eop_j > 0.0);
    assert!(e.brake_j > 0.0 && e.rolling_j > 0.0 && e.aero_j > 0.0);
    assert!(e.mode_clutch_slip_j > 0.0 && e.gearbox_slip_j > 0.0);
    assert!(e.battery_chemical_j != 0.0 && e.motor_loss_j > 0.0 && e.isg_loss_j > 0.0);
    assert!(t.shifts >= 4, "shifts {}", t.shifts);
    assert!(t.mode_changes >= 3, "mode changes {}", t.mode_changes);
    assert!(max_err_kmh < 4.0, "speed error {max_err_kmh} km/h");
    let closure = e.residual_j().abs() / e.throughput_j();
    assert!(closure < 0.005, "books close to {:.4} %", closure * 100.0);
}
