//! One row of the full-rate trace: the plant's state at t_k with the command that produced it.
//!
//! Columns and units are in [`TraceRow::HEADER`]; `mode` is the HPCU mode of the last command
//! (EV, HEV or REGEN), `slip` is 1 when an element that should hold is slipping. The row is
//! `Copy` so that the runner can hand it to a writer thread without allocating; `hash_into`
//! feeds the exact f64 bits to the run digest.

use std::io::{self, Write};

use shm_schema::HpcuMode;
use xxhash_rust::xxh3::Xxh3;

/// One trace row.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraceRow {
    /// Step number k.
    pub step: u64,
    /// Simulated time t_k, s.
    pub time_s: f64,
    /// Cycle target speed, km/h.
    pub target_speed_kmh: f64,
    /// Vehicle speed, km/h.
    pub vehicle_speed_kmh: f64,
    /// Accelerator pedal, 0..1.
    pub accel_pedal: f64,
    /// Brake pedal, 0..1.
    pub brake_pedal: f64,
    /// Gear engaged (off-going during a shift).
    pub gear: i32,
    /// Gear commanded.
    pub gear_cmd: i32,
    /// HPCU mode of the last command, [`HpcuMode`] as u32.
    pub mode: u32,
    /// Shift phase, [`shm_schema::ShiftPhase`] as u32.
    pub shift_phase: u32,
    /// Engine state, [`shm_schema::EngineState`] as u32.
    pub engine_state: u32,
    /// Mode clutch state, [`shm_schema::ModeClutchState`] as u32.
    pub mode_clutch_state: u32,
    /// Torque the gearbox carried at its input, N m.
    pub input_torque_nm: f64,
    /// Line pressure the TCU asked for, bar.
    pub line_pressure_cmd_bar: f64,
    /// Actual line pressure, bar.
    pub line_pressure_bar: f64,
    /// Mode clutch pressure, bar.
    pub mode_clutch_pressure_bar: f64,
    /// Engine speed, rpm.
    pub engine_speed_rpm: f64,
    /// Motor (input shaft) speed, rpm.
    pub motor_speed_rpm: f64,
    /// Engine brake torque, N m.
    pub engine_torque_nm: f64,
    /// Motor torque, N m.
    pub motor_torque_nm: f64,
    /// ISG torque at the crank, N m.
    pub isg_torque_nm: f64,
    /// Friction brake torque at the wheels, N m.
    pub friction_brake_torque_nm: f64,
    /// Battery SOC.
    pub soc: f64,
    /// Battery terminal power, W.
    pub battery_power_w: f64,
    /// MOP shaft power, W.
    pub mop_power_w: f64,
    /// EOP electrical power, W.
    pub eop_power_w: f64,
    /// Cumulative fuel, g.
    pub fuel_g: f64,
    /// 1 when an element that should hold is slipping.
    pub slip: u8,
}

fn mode_name(mode: u32) -> &'static str {
    HpcuMode::from_u32(mode).as_str()
}

impl TraceRow {
    /// CSV column names, in `write_csv` order.
    pub const HEADER: &'static [&'static str] = &[
        "time_s",
        "target_speed_kmh",
        "vehicle_speed_kmh",
        "accel_pedal",
        "brake_pedal",
        "gear",
        "mode",
        "input_torque_nm",
        "line_pressure_cmd_bar",
        "line_pressure_bar",
        "engine_speed_rpm",
        "motor_speed_rpm",
        "soc",
        "fuel_g",
        "slip",
        "step",
        "gear_cmd",
        "shift_phase",
        "engine_state",
        "mode_clutch_state",
        "mode_clutch_pressure_bar",
        "engine_torque_nm",
        "motor_torque_nm",
        "isg_torque_nm",
        "friction_brake_torque_nm",
        "battery_power_w",
        "mop_power_w",
        "eop_power_w",
    ];

    /// Writes the header line.
    pub fn write_header(w: &mut impl Write) -> io::Result<()> {
        writeln!(w, "{}", Self::HEADER.join(","))
    }

    /// Writes the row as one CSV line (no allocation beyond the writer's buffer).
    pub fn write_csv(&self, w: &mut impl Write) -> io::Result<()> {
        writeln!(
            w,
            "{:.3},{:.4},{:.4},{:.4},{:.4},{},{},{:.3},{:.4},{:.4},{:.2},{:.2},{:.6},{:.5},{},{},{},{},{},{},{:.4},{:.3},{:.3},{:.3},{:.2},{:.2},{:.2},{:.2}",
            self.time_s,
            self.target_speed_kmh,
            self.vehicle_speed_kmh,
            self.accel_pedal,
            self.brake_pedal,
            self.gear,
            mode_name(self.mode),
            self.input_torque_nm,
            self.line_pressure_cmd_bar,
            self.line_pressure_bar,
            self.engine_speed_rpm,
            self.motor_speed_rpm,
            self.soc,
            self.fuel_g,
            self.slip,
            self.step,
            self.gear_cmd,
            self.shift_phase,
            self.engine_state,
            self.mode_clutch_state,
            self.mode_clutch_pressure_bar,
            self.engine_torque_nm,
            self.motor_torque_nm,
            self.isg_torque_nm,
            self.friction_brake_torque_nm,
            self.battery_power_w,
            self.mop_power_w,
            self.eop_power_w,
        )
    }

    /// Feeds every field's exact bits to the digest.
    #[inline]
    pub fn hash_into(&self, h: &mut Xxh3) {
        h.update(&self.step.to_le_bytes());
        for v in [
            self.time_s,
            self.target_speed_kmh,
            self.vehicle_speed_kmh,
            self.accel_pedal,
            self.brake_pedal,
            self.input_torque_nm,
            self.line_pressure_cmd_bar,
            self.line_pressure_bar,
            self.mode_clutch_pressure_bar,
            self.engine_speed_rpm,
            self.motor_speed_rpm,
            self.engine_torque_nm,
            self.motor_torque_nm,
            self.isg_torque_nm,
            self.friction_brake_torque_nm,
            self.soc,
            self.battery_power_w,
            self.mop_power_w,
            self.eop_power_w,
            self.fuel_g,
        ] {
            h.update(&v.to_bits().to_le_bytes());
        }
        for v in [
            self.gear as u32,
            self.gear_cmd as u32,
            self.mode,
            self.shift_phase,
            self.engine_state,
            self.mode_clutch_state,
            u32::from(self.slip),
        ] {
            h.update(&v.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_line_has_one_field_per_header_column() {
        let mut buf = Vec::new();
        TraceRow::write_header(&mut buf).unwrap();
        TraceRow::default().write_csv(&mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let mut lines = text.lines();
        let h = lines.next().unwrap().split(',').count();
        let r = lines.next().unwrap().split(',').count();
        assert_eq!(h, TraceRow::HEADER.len());
        assert_eq!(r, h);
        assert!(text.contains(",EV,"));
    }

    #[test]
    fn hash_sees_a_one_bit_change() {
        let a = TraceRow::default();
        let mut b = a;
        b.soc = f64::from_bits(a.soc.to_bits() + 1);
        let mut ha = Xxh3::new();
        let mut hb = Xxh3::new();
        a.hash_into(&mut ha);
        b.hash_into(&mut hb);
        assert_ne!(ha.digest(), hb.digest());
    }
}
