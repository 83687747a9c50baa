//! ATF viscosity and the flow the hydraulic system consumes (leakage + lubrication).
//!
//! Viscosity, Walther's equation as standardised in ASTM D341:
//!
//! ```text
//! log10(log10(nu + 0.7)) = A - B * log10(T)
//! ```
//!
//! nu kinematic viscosity in cSt (mm^2/s), T absolute temperature in K; A and B are fitted
//! through two points of `[atf]` (about 30 cSt at 40 C and 6 cSt at 100 C for a low-viscosity
//! ATF \[A\]). The fit gives about 9.2 cSt at 80 C, 4.2 cSt at 120 C and 3000 cSt at -30 C.
//!
//! Flow demand Qreq (paper, section 2.2 and its eq. 1: spool-port, solenoid and seal-ring
//! leakage plus lubrication flow, all rising as the fluid thins) is modelled with two parts:
//!
//! ```text
//! Qreq(P, nu) = Q_or * sqrt(P / P_ref) + (K_lam / nu) * (P / P_ref)
//! ```
//!
//! - laminar clearance leakage (spool/housing gaps, seal-ring cuts): Hagen-Poiseuille flow
//!   through a fixed gap, proportional to the pressure difference P and to 1/nu;
//! - orifice flow (lubrication holes, solenoid bleed): turbulent, viscosity independent,
//!   proportional to sqrt(P).
//!
//! P line pressure in Pa (gauge, sump at 0), P_ref the reference pressure of `[flow_demand]`
//! (Pa). Q_or (m^3/s) and K_lam (m^3/s * cSt) are \[D\]: the unique values that reproduce the
//! paper's 3 L/min at -30 C and 23 L/min at 120 C \[R\] at P_ref through the viscosity fit above.
//! With the built-in values, Q_or = 2.97 L/min and K_lam = 84.9 L/min * cSt, so the demand at
//! P_ref is 12.2 L/min at 80 C. The paper also names shaft speed as a factor of the lubrication
//! flow; it is left out here \[A\].
//!
//! When the pumps deliver less than Qreq at the regulated pressure, the regulator's spill port
//! closes and the line settles where the leakage equals the supply: P solves Qreq(P) = Q, a
//! quadratic in sqrt(P), see [`FlowDemand::pressure_for_flow_pa`].

use super::params::HydraulicsParams;
use hil_common::units::{celsius_to_kelvin, M3_S_PER_L_MIN, PA_PER_BAR};

/// The constant added to the viscosity (cSt) inside Walther's double logarithm, ASTM D341.
const WALTHER_OFFSET_CST: f64 = 0.7;

/// Walther / ASTM D341 viscosity-temperature line through two points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viscosity {
    a: f64,
    b: f64,
}

impl Viscosity {
    /// The line through (t1_c, nu1_cst) and (t2_c, nu2_cst); temperatures in degC, nu in cSt.
    pub fn through(t1_c: f64, nu1_cst: f64, t2_c: f64, nu2_cst: f64) -> Self {
        let y = |nu: f64| (nu + WALTHER_OFFSET_CST).log10().log10();
        let x1 = celsius_to_kelvin(t1_c).log10();
        let x2 = celsius_to_kelvin(t2_c).log10();
        let b = (y(nu1_cst) - y(nu2_cst)) / (x2 - x1);
        let a = y(nu1_cst) + b * x1;
        Self { a, b }
    }

    /// The line of `[atf]`.
    pub fn from_params(p: &HydraulicsParams) -> Self {
        let a = &p.atf;
        Self::through(
            a.viscosity_ref1_temp_c,
            a.viscosity_ref1_cst,
            a.viscosity_ref2_temp_c,
            a.viscosity_ref2_cst,
        )
    }

    /// Kinematic viscosity at `temp_c`, cSt.
    pub fn cst_at(&self, temp_c: f64) -> f64 {
        let y = self.a - self.b * celsius_to_kelvin(temp_c).log10();
        10f64.powf(10f64.powf(y)) - WALTHER_OFFSET_CST
    }
}

/// Leakage + lubrication demand, fitted to the two points of `[flow_demand]` and evaluated at
/// one ATF temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowDemand {
    viscosity: Viscosity,
    /// Reference pressure P_ref, Pa.
    pub p_ref_pa: f64,
    /// Orifice (viscosity-independent) share at P_ref, Q_or, m^3/s. \[D\]
    pub orifice_flow_ref_m3_s: f64,
    /// Laminar share at P_ref times viscosity, K_lam, m^3/s * cSt. \[D\]
    pub laminar_flow_ref_m3_s_cst: f64,
    /// ATF temperature the coefficients below hold for, degC.
    temp_c: f64,
    /// Viscosity at `temp_c`, cSt.
    viscosity_cst: f64,
    /// Q_or / sqrt(P_ref), m^3/s per sqrt(Pa).
    orifice_coeff: f64,
    /// K_lam / (nu * P_ref), m^3/s per Pa.
    laminar_coeff: f64,
}

impl FlowDemand {
    /// Fits Q_or and K_lam to `[flow_demand]` and evaluates at `atf.temp_c`. The validation of
    /// `HydraulicsParams` rejects parameters that would give a negative Q_or.
    pub fn fit(p: &HydraulicsParams) -> Self {
        let f = &p.flow_demand;
        let viscosity = Viscosity::from_params(p);
        let nu_cold = viscosity.cst_at(f.cold_temp_c);
        let nu_hot = viscosity.cst_at(f.hot_temp_c);
        let q_cold = f.cold_flow_l_min * M3_S_PER_L_MIN;
        let q_hot = f.hot_flow_l_min * M3_S_PER_L_MIN;
        let k_lam = (q_hot - q_cold) / (nu_hot.recip() - nu_cold.recip());
        let q_or = q_cold - k_lam / nu_cold;
        let mut d = Self {
            viscosity,
            p_ref_pa: f.reference_pressure_bar * PA_PER_BAR,
            orifice_flow_ref_m3_s: q_or,
            laminar_flow_ref_m3_s_cst: k_lam,
            temp_c: f64::NAN,
            viscosity_cst: f64::NAN,
            orifice_coeff: 0.0,
            laminar_coeff: 0.0,
        };
        d.set_temp_c(p.atf.temp_c);
        d
    }

    /// Re-evaluates the coefficients at another ATF temperature, degC.
    pub fn set_temp_c(&mut self, temp_c: f64) {
        self.temp_c = temp_c;
        self.viscosity_cst = self.viscosity.cst_at(temp_c);
        // A hand-built, unvalidated parameter set could fit a negative orifice share; clamp so
        // that demand stays monotone in pressure and the sag solution stays defined.
        self.orifice_coeff = self.orifice_flow_ref_m3_s.max(0.0) / self.p_ref_pa.sqrt();
        self.laminar_coeff =
            self.laminar_flow_ref_m3_s_cst.max(0.0) / (self.viscosity_cst * self.p_ref_pa);
    }

    /// ATF temperature, degC.
    pub fn temp_c(&self) -> f64 {
        self.temp_c
    }

    /// ATF kinematic viscosity at the present temperature, cSt.
    pub fn viscosity_cst(&self) -> f64 {
        self.viscosity_cst
    }

    /// The viscosity-temperature line.
    pub fn viscosity(&self) -> &Viscosity {
        &self.viscosity
    }

    /// Qreq at line pressure `p_pa` (negative counts as 0), m^3/s.
    pub fn flow_m3_s(&self, p_pa: f64) -> f64 {
        let p = p_pa.max(0.0);
        self.orifice_coeff * p.sqrt() + self.laminar_coeff * p
    }

    /// Qreq at the reference pressure and temperature `temp_c`, m^3/s (for checks and studies;
    /// evaluates the viscosity line).
    pub fn flow_at_ref_m3_s(&self, temp_c: f64) -> f64 {
        self.orifice_flow_ref_m3_s + self.laminar_flow_ref_m3_s_cst / self.viscosity.cst_at(temp_c)
    }

    /// The line pressure at which the system consumes exactly `q_m3_s`, Pa: the root of
    /// b*s^2 + a*s - Q = 0 in s = sqrt(P), written in the form that stays accurate when b*Q is
    /// small next to a^2.
    pub fn pressure_for_flow_pa(&self, q_m3_s: f64) -> f64 {
        if q_m3_s.is_nan() || q_m3_s <= 0.0 {
            return 0.0;
        }
        let a = self.orifice_coeff;
        let b = self.laminar_coeff;
        let den = a + (a * a + 4.0 * b * q_m3_s).sqrt();
        if den <= 0.0 {
            // No leakage path at all: nothing bounds the pressure but the regulator.
            return f64::INFINITY;
        }
        let s = 2.0 * q_m3_s / den;
        s * s
    }
}
