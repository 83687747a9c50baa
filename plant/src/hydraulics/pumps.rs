//! The two fixed-displacement oil pumps: MOP on the AT input shaft, EOP driven electrically.
//!
//! For a fixed-displacement pump of geometric displacement D (m^3/rev) at shaft speed w
//! (rad/s) working against line pressure P (Pa, gauge; suction at sump pressure 0):
//!
//! ```text
//! Q     = eta_vol * D * w / (2 pi)                  delivered flow, m^3/s
//! T     = P * D / (2 pi * eta_mech)                 shaft torque, N m
//! P_sh  = T * w = P * Q / (eta_vol * eta_mech)      shaft power, W
//! ```
//!
//! The shaft-power line is the paper's eq. 2, P_pump = T_pump * w_pump = P * Q / eta_pump, with
//! eta_pump = eta_vol * eta_mech and Q the flow the pump actually delivers. The paper writes
//! Qreq there under its assumption that supply just meets demand; a fixed-displacement pump
//! delivers its whole flow at line pressure whatever the demand and the regulator spills the
//! excess, so Q here is the delivered flow and the loss scales with line pressure, not with
//! the demand (`pump_power_model = "displacement"`, the default).
//!
//! The MOP's torque also carries the other losses that scale with line pressure: the drag of
//! the rotating seal rings that feed the clutch pistons (4-10 rings in a planetary AT), as an
//! efficiency eta_seal on the pump's torque, T = P D / (2 pi eta_mech eta_seal).
//!
//! `pump_power_model = "required_flow"` computes the MOP's power as the paper's eq. 2 does,
//! P_sh = P Q / (eta_vol eta_mech eta_seal) with Q = min(Qreq(P), Q_mop): the required flow,
//! independent of speed once the MOP delivers it, and T = P_sh / w.
//!
//! MOP: shaft = AT input shaft. Only forward rotation pumps (the suction side runs dry in
//! reverse \[A\]); for w <= 0 flow and torque are zero. The torque loads the input shaft, >= 0,
//! opposing rotation.
//!
//! EOP: speed commanded by the TCU, clamped to its operating range [n_min, n_max] (100-2500 rpm
//! \[R\]); a command below n_min (or non-finite) stops it. Its motor is fed from the HV battery
//! through the low-voltage DC/DC converter:
//!
//! ```text
//! P_el = P_sh / (eta_motor * eta_dcdc) = P * Q / (eta_vol * eta_mech * eta_motor * eta_dcdc)
//! ```
//!
//! and is zero when stopped. The speed change is taken as immediate: the EOP's spin-up (about
//! 0.1 s) is of the order of the regulator's time constant and is lumped into it \[A\].
//!
//! Sources: TARGET_HEV.md (EOP 6.46 cc/rev, 100-2500 rpm \[R\]; MOP 10-14 cc/rev,
//! efficiencies \[A\]); paper section 2.2, eq. 2.

use super::params::{EopParams, MopParams, PumpPowerModel};
use hil_common::units::{M3_PER_CC, RAD_S_PER_RPM};

/// Mechanical oil pump in SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mop {
    /// D / (2 pi), m^3/rad.
    pub displacement_m3_per_rad: f64,
    /// eta_vol.
    pub volumetric_efficiency: f64,
    /// eta_mech.
    pub mechanical_efficiency: f64,
    /// eta_seal.
    pub seal_ring_efficiency: f64,
    /// How the shaft power is computed.
    pub power_model: PumpPowerModel,
    /// eta_vol * D / (2 pi), m^3/rad.
    flow_per_rad: f64,
    /// D / (2 pi eta_mech eta_seal), N m/Pa.
    torque_per_pa: f64,
    /// 1 / (eta_vol eta_mech eta_seal).
    inv_overall_efficiency: f64,
}

/// What a pump does in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PumpPoint {
    /// Shaft speed, rad/s (>= 0).
    pub speed_rad_s: f64,
    /// Delivered flow, m^3/s (>= 0).
    pub flow_m3_s: f64,
    /// Shaft torque, N m (>= 0, opposing rotation).
    pub torque_nm: f64,
    /// Shaft power T * w, W (>= 0).
    pub shaft_power_w: f64,
}

impl Mop {
    /// From `[mop]`.
    pub fn new(p: &MopParams) -> Self {
        let d = p.displacement_cc_per_rev * M3_PER_CC / std::f64::consts::TAU;
        let hydro_mechanical = p.mechanical_efficiency * p.seal_ring_efficiency;
        Self {
            displacement_m3_per_rad: d,
            volumetric_efficiency: p.volumetric_efficiency,
            mechanical_efficiency: p.mechanical_efficiency,
            seal_ring_efficiency: p.seal_ring_efficiency,
            power_model: p.pump_power_model,
            flow_per_rad: p.volumetric_efficiency * d,
            torque_per_pa: d / hydro_mechanical,
            inv_overall_efficiency: (p.volumetric_efficiency * hydro_mechanical).recip(),
        }
    }

    /// Scales the delivered flow to `fraction` of the nominal eta_vol D / (2 pi) (a worn pump
    /// losing volumetric efficiency; 1 restores it). Shaft torque is unchanged: it follows the
    /// geometric displacement. Not for the hot path of a step (fault onset and clearance).
    pub fn set_flow_fraction(&mut self, fraction: f64) {
        self.flow_per_rad = self.volumetric_efficiency * self.displacement_m3_per_rad * fraction;
    }

    /// Delivered flow at input-shaft speed `input_speed_rad_s`, m^3/s.
    pub fn flow_m3_s(&self, input_speed_rad_s: f64) -> f64 {
        self.flow_per_rad * forward(input_speed_rad_s)
    }

    /// Flow, torque and power at input-shaft speed `input_speed_rad_s`, line pressure
    /// `line_pressure_pa` and required flow `demand_flow_m3_s` (used by the `required_flow`
    /// power model only).
    pub fn point(
        &self,
        input_speed_rad_s: f64,
        line_pressure_pa: f64,
        demand_flow_m3_s: f64,
    ) -> PumpPoint {
        let w = forward(input_speed_rad_s);
        let p = line_pressure_pa.max(0.0);
        let torque_nm = if w <= 0.0 {
            0.0
        } else {
            match self.power_model {
                PumpPowerModel::Displacement => p * self.torque_per_pa,
                PumpPowerModel::RequiredFlow => {
                    let q = demand_flow_m3_s.max(0.0).min(self.flow_per_rad * w);
                    p * q * self.inv_overall_efficiency / w
                }
            }
        };
        PumpPoint {
            speed_rad_s: w,
            flow_m3_s: self.flow_per_rad * w,
            torque_nm,
            shaft_power_w: torque_nm * w,
        }
    }
}

/// Electric oil pump with its motor and DC/DC converter, in SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eop {
    /// D / (2 pi), m^3/rad.
    pub displacement_m3_per_rad: f64,
    /// n_min, rad/s.
    pub min_speed_rad_s: f64,
    /// n_max, rad/s.
    pub max_speed_rad_s: f64,
    /// eta_vol.
    pub volumetric_efficiency: f64,
    /// eta_mech.
    pub mechanical_efficiency: f64,
    /// eta_motor * eta_dcdc: pump shaft power / HV electric power.
    pub electric_efficiency: f64,
    /// eta_vol * D / (2 pi), m^3/rad.
    flow_per_rad: f64,
    /// D / (2 pi eta_mech), N m/Pa.
    torque_per_pa: f64,
    /// 1 / (eta_motor * eta_dcdc).
    inv_electric_efficiency: f64,
}

/// What the EOP does in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EopPoint {
    /// The pump.
    pub pump: PumpPoint,
    /// Power drawn from the HV battery, W (>= 0).
    pub electric_power_w: f64,
}

impl Eop {
    /// From `[eop]`.
    pub fn new(p: &EopParams) -> Self {
        let d = p.displacement_cc_per_rev * M3_PER_CC / std::f64::consts::TAU;
        let electric_efficiency = p.motor_efficiency * p.dcdc_efficiency;
        Self {
            displacement_m3_per_rad: d,
            min_speed_rad_s: p.min_speed_rpm * RAD_S_PER_RPM,
            max_speed_rad_s: p.max_speed_rpm * RAD_S_PER_RPM,
            volumetric_efficiency: p.volumetric_efficiency,
            mechanical_efficiency: p.mechanical_efficiency,
            electric_efficiency,
            flow_per_rad: p.volumetric_efficiency * d,
            torque_per_pa: d / p.mechanical_efficiency,
            inv_electric_efficiency: electric_efficiency.recip(),
        }
    }

    /// Speed the EOP runs at for command `cmd_rad_s`, rad/s: 0 below n_min (or non-finite),
    /// otherwise clamped to n_max.
    pub fn speed_rad_s(&self, cmd_rad_s: f64) -> f64 {
        // NaN fails the comparison and stops the pump.
        if cmd_rad_s >= self.min_speed_rad_s {
            cmd_rad_s.min(self.max_speed_rad_s)
        } else {
            0.0
        }
    }

    /// Delivered flow at speed command `cmd_rad_s`, m^3/s.
    pub fn flow_m3_s(&self, cmd_rad_s: f64) -> f64 {
        self.flow_per_rad * self.speed_rad_s(cmd_rad_s)
    }

    /// Flow, shaft torque and power and electric power at speed command `cmd_rad_s` and line
    /// pressure `line_pressure_pa`.
    pub fn point(&self, cmd_rad_s: f64, line_pressure_pa: f64) -> EopPoint {
        let w = self.speed_rad_s(cmd_rad_s);
        let torque_nm = if w > 0.0 {
            line_pressure_pa.max(0.0) * self.torque_per_pa
        } else {
            0.0
        };
        let shaft_power_w = torque_nm * w;
        EopPoint {
            pump: PumpPoint {
                speed_rad_s: w,
                flow_m3_s: self.flow_per_rad * w,
                torque_nm,
                shaft_power_w,
            },
            electric_power_w: shaft_power_w * self.inv_electric_efficiency,
        }
    }
}

/// Forward shaft speed: negative and non-finite speeds count as standstill.
fn forward(speed_rad_s: f64) -> f64 {
    if speed_rad_s > 0.0 && speed_rad_s.is_finite() {
        speed_rad_s
    } else {
        0.0
    }
}
