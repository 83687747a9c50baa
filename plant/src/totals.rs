//! Run totals: fuel, distance, SOC, event counts and the energy books.
//!
//! Energy is integrated in one place, [`crate::plant::Plant::step`], as power x dt with each
//! shaft power taken at the step's mean speed (exact for the explicit scheme, see
//! [`crate::drivetrain`]). Sources: fuel (LHV x mass) and battery chemical energy (E i dt;
//! negative when charging). Sinks: engine losses (fuel - brake work), motor and ISG losses
//! (electrical - mechanical), battery ohmic loss, the MOP (shaft work on the input) and the EOP
//! (electrical, through its DC/DC), friction brakes, rolling resistance, aerodynamic drag, grade
//! (potential energy), slip heat of the mode clutch and of the gearbox elements, and the change
//! of kinetic energy. Changing gear changes the members' inertia reflected to the input; the
//! kinetic energy that brings (0.5 dJ w^2) is booked as `inertia_change_j`.
//! Closure: sources - sinks - dKE = residual, |residual| small against the energy throughput.

use serde::Serialize;

/// A slip event: an element that should hold started to slip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlipEvent {
    /// Simulated time, s.
    pub time_s: f64,
    /// Step number.
    pub step: u64,
    /// Element slot, or [`SlipEvent::MODE_CLUTCH`].
    pub element: u32,
    /// Gear engaged.
    pub gear: i32,
}

impl SlipEvent {
    /// Element value of the mode clutch (bit 31 of `slip_flags`).
    pub const MODE_CLUTCH: u32 = 31;
}

/// Energy books, J. Signs: sources and sinks positive in their usual direction.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EnergyBooks {
    /// Fuel chemical energy burnt, LHV x mass.
    pub fuel_j: f64,
    /// Battery chemical energy drawn (E i dt), negative when net charging.
    pub battery_chemical_j: f64,
    /// Engine brake work (negative while dragged).
    pub engine_work_j: f64,
    /// Engine losses: fuel - brake work (heat, exhaust, friction when dragged).
    pub engine_loss_j: f64,
    /// Motor shaft work.
    pub motor_work_j: f64,
    /// Motor + inverter losses.
    pub motor_loss_j: f64,
    /// ISG shaft work at the crank.
    pub isg_work_j: f64,
    /// ISG losses.
    pub isg_loss_j: f64,
    /// Battery ohmic loss.
    pub battery_loss_j: f64,
    /// Battery terminal energy delivered (motor + ISG + EOP + accessories, electrical).
    pub battery_terminal_j: f64,
    /// Mechanical oil pump: shaft work taken from the input shaft.
    pub mop_j: f64,
    /// Electric oil pump: electrical energy from the HV battery (through the DC/DC).
    pub eop_j: f64,
    /// Accessories: electrical energy from the HV battery (`[accessories]`).
    pub accessory_j: f64,
    /// Friction brakes.
    pub brake_j: f64,
    /// Rolling resistance.
    pub rolling_j: f64,
    /// Aerodynamic drag.
    pub aero_j: f64,
    /// Grade (potential energy gained).
    pub grade_j: f64,
    /// Mode clutch slip heat (incl. the loss when it locks).
    pub mode_clutch_slip_j: f64,
    /// Gearbox element slip heat (shifts and slip; incl. locking).
    pub gearbox_slip_j: f64,
    /// Kinetic energy of the drivetrain and vehicle at the start.
    pub kinetic_start_j: f64,
    /// Kinetic energy now.
    pub kinetic_end_j: f64,
    /// Kinetic energy brought by changes of the reflected member inertia (gear changes).
    pub inertia_change_j: f64,
}

impl EnergyBooks {
    /// Sum of the sources: fuel, battery chemical energy and inertia changes.
    pub fn sources_j(&self) -> f64 {
        self.fuel_j + self.battery_chemical_j + self.inertia_change_j
    }

    /// Sum of the sinks and the change of kinetic energy.
    pub fn sinks_j(&self) -> f64 {
        self.engine_loss_j
            + self.motor_loss_j
            + self.isg_loss_j
            + self.battery_loss_j
            + self.mop_j
            + self.eop_j
            + self.accessory_j
            + self.brake_j
            + self.rolling_j
            + self.aero_j
            + self.grade_j
            + self.mode_clutch_slip_j
            + self.gearbox_slip_j
            + (self.kinetic_end_j - self.kinetic_start_j)
    }

    /// sources - sinks, J.
    pub fn residual_j(&self) -> f64 {
        self.sources_j() - self.sinks_j()
    }

    /// Energy throughput used to judge closure: the sum of magnitudes of every term, J.
    pub fn throughput_j(&self) -> f64 {
        [
            self.fuel_j,
            self.battery_chemical_j,
            self.inertia_change_j,
            self.engine_loss_j,
            self.motor_loss_j,
            self.isg_loss_j,
            self.battery_loss_j,
            self.mop_j,
            self.eop_j,
            self.accessory_j,
            self.brake_j,
            self.rolling_j,
            self.aero_j,
            self.grade_j,
            self.mode_clutch_slip_j,
            self.gearbox_slip_j,
            self.kinetic_end_j - self.kinetic_start_j,
        ]
        .iter()
        .map(|v| v.abs())
        .sum::<f64>()
            * 0.5
    }
}

/// Totals of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Totals {
    /// Fuel burnt, g.
    pub fuel_g: f64,
    /// Distance driven, km.
    pub distance_km: f64,
    /// SOC at the start.
    pub soc_start: f64,
    /// SOC now.
    pub soc_end: f64,
    /// Energy books, J.
    pub energy: EnergyBooks,
    /// Slip events (gearbox elements and mode clutch), counted beyond the log's capacity.
    pub slip_events: u64,
    /// Steps with any element slipping while it should hold.
    pub slip_steps: u64,
    /// Slip events, oldest first, at most the configured capacity.
    pub slip_log: Vec<SlipEvent>,
    /// Completed gear shifts.
    pub shifts: u64,
    /// Changes of the commanded HPCU mode.
    pub mode_changes: u64,
    /// Steps whose state went non-finite and was reset.
    pub nonfinite_steps: u64,
    /// Steps integrated.
    pub steps: u64,
}

impl Totals {
    /// Empty totals with a slip log of `capacity` entries allocated now.
    pub fn new(soc_start: f64, capacity: usize) -> Self {
        Self {
            fuel_g: 0.0,
            distance_km: 0.0,
            soc_start,
            soc_end: soc_start,
            energy: EnergyBooks::default(),
            slip_events: 0,
            slip_steps: 0,
            slip_log: Vec::with_capacity(capacity),
            shifts: 0,
            mode_changes: 0,
            nonfinite_steps: 0,
            steps: 0,
        }
    }

    /// Records a slip event; keeps it if the log has room (never reallocates).
    #[inline]
    pub fn record_slip(&mut self, ev: SlipEvent) {
        self.slip_events += 1;
        if self.slip_log.len() < self.slip_log.capacity() {
            self.slip_log.push(ev);
        }
    }

    /// The energy books as name -> J (the [`EnergyBooks`] field names, plus `residual_j`), for
    /// summaries. Allocates; not for the step.
    pub fn energy_by_sink_j(&self) -> std::collections::BTreeMap<String, f64> {
        let mut m = std::collections::BTreeMap::new();
        if let Ok(serde_json::Value::Object(fields)) = serde_json::to_value(self.energy) {
            for (k, v) in fields {
                if let Some(x) = v.as_f64() {
                    m.insert(k, x);
                }
            }
        }
        m.insert("residual_j".to_string(), self.energy.residual_j());
        m
    }

    /// Fuel volume, L, for a density in g/L.
    pub fn fuel_l(&self, density_g_per_l: f64) -> f64 {
        self.fuel_g / density_g_per_l
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slip_log_is_bounded_and_counts_beyond_its_capacity() {
        let mut t = Totals::new(0.6, 2);
        let ev = SlipEvent {
            time_s: 1.0,
            step: 1000,
            element: 1,
            gear: 1,
        };
        for _ in 0..5 {
            t.record_slip(ev);
        }
        assert_eq!(t.slip_events, 5);
        assert_eq!(t.slip_log.len(), 2);
        assert_eq!(t.slip_log.capacity(), 2);
    }

    #[test]
    fn energy_by_sink_names_every_book_and_the_residual() {
        let mut t = Totals::new(0.6, 1);
        t.energy.mop_j = 12.0;
        t.energy.fuel_j = 20.0;
        let m = t.energy_by_sink_j();
        assert_eq!(m["mop_j"], 12.0);
        assert_eq!(m["eop_j"], 0.0);
        assert_eq!(m["residual_j"], 8.0);
    }
}
