use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{Header, MAX_ELEMENTS};

/// What the control units command for the step that integrates from t_k to t_{k+1}.
///
/// Sign conventions as in [`crate::PlantState`]: motoring torque positive, generating negative.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil.ControlCommand.v2")]
pub struct ControlCommand {
    /// `header.step` equals the step of the [`crate::PlantState`] this command answers.
    pub header: Header,
    /// EMS: requested engine brake torque, N m. The plant limits it to the full-load curve.
    pub engine_torque_nm: f64,
    /// HPCU: starter-generator torque at the crankshaft, N m (cranking > 0).
    pub isg_torque_nm: f64,
    /// HPCU: traction motor torque at the input shaft, N m.
    pub motor_torque_nm: f64,
    /// HPCU: friction brake torque summed over the wheels, N m (>= 0).
    pub friction_brake_torque_nm: f64,
    /// HPCU: mode (engine) clutch pressure command, Pa.
    pub mode_clutch_pressure_pa: f64,
    /// TCU: pressure command of each friction element, Pa, in gear-train configuration order.
    pub element_pressure_pa: [f64; MAX_ELEMENTS],
    /// TCU: line-pressure control solenoid (normal-high VFS) current, A. Zero gives Pmax.
    pub lcsv_current_a: f64,
    /// TCU: the line pressure the current above was chosen for, Pa (for traces).
    pub line_pressure_target_pa: f64,
    /// TCU: electric oil pump speed command, rad/s (0 = off).
    pub eop_speed_rad_s: f64,
    /// TCU: the transmission input torque the line pressure was chosen for, N m.
    pub input_torque_est_nm: f64,
    /// TCU: gear to be in: 1..=6, 0 neutral, -1 reverse. A change starts a shift.
    pub gear_cmd: i32,
    /// EMS: 1 = fuel on (run), 0 = fuel off (stop, or fuel cut while dragged).
    pub engine_run: u32,
    /// HPCU mode, [`HpcuMode`] as u32.
    pub hpcu_mode: u32,
    /// Line-pressure strategy in force, [`Strategy`] as u32.
    pub strategy: u32,
    /// Controller-side flags: see the `FLAG_*` constants.
    pub flags: u32,
    /// Identity of the calibration the controller runs: the low 32 bits of an xxh3 digest over
    /// every calibration value it loaded (0 = not given). The plant reports it in its summary.
    pub calibration_id: u32,
}

impl ControlCommand {
    /// The TCU holds Pmax for a shift.
    pub const FLAG_SHIFT_PMAX_HOLD: u32 = 1 << 0;
    /// The controller received a non-finite state and answered with its safe command.
    pub const FLAG_SAFE_COMMAND: u32 = 1 << 1;

    /// The plant's fail-safe command: zero LCSV current (normal-high solenoid, so maximum line
    /// pressure), zero motor torque, engine fuel off, friction brakes released, gear held.
    pub fn failsafe(header: Header, gear: i32) -> Self {
        Self {
            header,
            gear_cmd: gear,
            ..Self::default()
        }
    }

    /// True when every floating-point field is finite.
    pub fn is_finite(&self) -> bool {
        let scalars = [
            self.header.sim_time_s,
            self.engine_torque_nm,
            self.isg_torque_nm,
            self.motor_torque_nm,
            self.friction_brake_torque_nm,
            self.mode_clutch_pressure_pa,
            self.lcsv_current_a,
            self.line_pressure_target_pa,
            self.eop_speed_rad_s,
            self.input_torque_est_nm,
        ];
        scalars.iter().all(|v| v.is_finite())
            && self.element_pressure_pa.iter().all(|v| v.is_finite())
    }
}

impl Default for ControlCommand {
    fn default() -> Self {
        Self {
            header: Header::default(),
            engine_torque_nm: 0.0,
            isg_torque_nm: 0.0,
            motor_torque_nm: 0.0,
            friction_brake_torque_nm: 0.0,
            mode_clutch_pressure_pa: 0.0,
            element_pressure_pa: [0.0; MAX_ELEMENTS],
            lcsv_current_a: 0.0,
            line_pressure_target_pa: 0.0,
            eop_speed_rad_s: 0.0,
            input_torque_est_nm: 0.0,
            gear_cmd: 0,
            engine_run: 0,
            hpcu_mode: 0,
            strategy: 0,
            flags: 0,
            calibration_id: 0,
        }
    }
}

/// The hybrid control unit's operating mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum HpcuMode {
    /// Motor only, mode clutch open.
    Ev = 0,
    /// Engine on and coupled through the mode clutch, motor assisting or charging.
    Hev = 1,
    /// Regenerative braking: mode clutch open, motor generating.
    Regen = 2,
}

impl HpcuMode {
    /// Decodes the wire value; unknown values read as `Ev`.
    pub fn from_u32(v: u32) -> Self {
        match v {
            1 => Self::Hev,
            2 => Self::Regen,
            _ => Self::Ev,
        }
    }

    /// The name used in traces and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ev => "EV",
            Self::Hev => "HEV",
            Self::Regen => "REGEN",
        }
    }
}

/// Line-pressure strategy of the TCU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[repr(u32)]
pub enum Strategy {
    /// Line pressure proportional to input torque, whatever the gear and mode.
    Existing = 0,
    /// The per-gear, per-mode optimal map from the lever analysis.
    Optimal = 1,
    /// The optimal map with slip detected from the speed sensors: line pressure raised at once
    /// and a bounded correction learned per gear and mode.
    #[cfg_attr(feature = "serde", serde(rename = "optimal-adaptive"))]
    #[cfg_attr(feature = "clap", value(name = "optimal-adaptive"))]
    OptimalAdaptive = 2,
}

impl Strategy {
    /// Decodes the wire value; unknown values read as `Existing`.
    pub fn from_u32(v: u32) -> Self {
        Self::try_from_u32(v).unwrap_or(Self::Existing)
    }

    /// Decodes the wire value; None for a value no strategy has.
    pub fn try_from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Existing),
            1 => Some(Self::Optimal),
            2 => Some(Self::OptimalAdaptive),
            _ => None,
        }
    }

    /// The name used on the command line, in traces and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Existing => "existing",
            Self::Optimal => "optimal",
            Self::OptimalAdaptive => "optimal-adaptive",
        }
    }

    /// Parses the command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "existing" => Some(Self::Existing),
            "optimal" => Some(Self::Optimal),
            "optimal-adaptive" => Some(Self::OptimalAdaptive),
            _ => None,
        }
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
