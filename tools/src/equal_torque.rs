//! The paper's "4th below 2nd" figure as the paper reads it: from the optimal map at equal
//! input torque (section 5.4, region E of Figure 15 against Figure 10), not from cycle means.
//!
//! At input torque T (N m) in HEV mode:
//!   r(T) = (P_2,HEV(T) - P_4,HEV(T)) / P_2,HEV(T),
//! with P_j,HEV the optimal map of gear j (bar). Off the floor and below Pmax, 2nd needs
//! `Phys + N_UD T / C_UD + Pkiss_UD` (UD the limiting element, N_UD = 1.172) and 4th in HEV the
//! mode clutch's `Phys + T / C_mode + Pkiss_mode`, so as T grows
//!   r(T) -> 1 - C_UD / (N_UD C_mode),
//! with C the capacity coefficients (N m/Pa). The figure reported is the mean of r over the
//! torque range the optimal run's input torque spans in region E (4th gear, HEV, cycle time
//! 345-360 s; its 5th to 95th percentile), sampled uniformly in T.
//!
//! The cycle-mean figure of `hil compare` (mean pressure in 4th HEV against mean pressure in 2nd
//! HEV over the whole cycle) compares different torques and stands beside this one, labelled.

use anyhow::Result;
use controller::line_pressure::LinePressureCalibration;
use hil_common::units::PA_PER_BAR;

use crate::figures::Trace;

/// Region Q of FTP-72 (paper section 5.4), cycle time, s.
pub const REGION_Q_S: (f64, f64) = (345.0, 360.0);
/// Percentiles of region E's input torque that bound its range.
pub const REGION_E_PERCENTILES: (f64, f64) = (0.05, 0.95);
/// Samples of the mean over the torque range.
const SAMPLES: usize = 201;

/// r(T) for 4th below 2nd in HEV, %.
pub fn fourth_below_second_hev_pct(lp: &LinePressureCalibration, torque_nm: f64) -> f64 {
    let p2 = lp.optimal_pa(2, true, torque_nm);
    let p4 = lp.optimal_pa(4, true, torque_nm);
    100.0 * (p2 - p4) / p2
}

/// The mean of r(T) over [lo, hi] N m, %.
pub fn mean_over_range_pct(lp: &LinePressureCalibration, lo_nm: f64, hi_nm: f64) -> f64 {
    let sum: f64 = (0..SAMPLES)
        .map(|k| {
            let t = lo_nm + (hi_nm - lo_nm) * k as f64 / (SAMPLES - 1) as f64;
            fourth_below_second_hev_pct(lp, t)
        })
        .sum();
    sum / SAMPLES as f64
}

/// Input-torque range of region E in a trace: the 5th to the 95th percentile of |T_in| over
/// the rows in region Q, 4th gear, HEV, moving (the percentiles leave out the short peaks of a
/// shift or a blend), N m. None when the trace has no such row.
pub fn region_e_torque_range(trace: &Trace) -> Result<Option<(f64, f64)>> {
    let t = trace.col("cycle_time_s")?;
    let gear = trace.col("gear")?;
    let mode = trace.col("mode")?;
    let v = trace.col("vehicle_speed_kmh")?;
    let tq = trace.col("input_torque_nm")?;
    let mut e: Vec<f64> = (0..trace.len())
        .filter(|&i| {
            (REGION_Q_S.0..=REGION_Q_S.1).contains(&t[i])
                && gear[i] as i64 == 4
                && mode[i] as i64 == 1
                && v[i] > 0.5
        })
        .map(|i| tq[i].abs())
        .collect();
    if e.is_empty() {
        return Ok(None);
    }
    e.sort_by(f64::total_cmp);
    let at = |q: f64| e[((e.len() - 1) as f64 * q).round() as usize];
    Ok(Some((
        at(REGION_E_PERCENTILES.0),
        at(REGION_E_PERCENTILES.1),
    )))
}

/// The limit `1 - C_UD / (N_UD C_mode)` in %, from the capacities, N m/Pa.
pub fn limit_pct(c_ud_nm_per_pa: f64, n_ud: f64, c_mode_nm_per_pa: f64) -> f64 {
    100.0 * (1.0 - c_ud_nm_per_pa / (n_ud * c_mode_nm_per_pa))
}

/// The map's pressures at `torque_nm` in 2nd and 4th (HEV), bar, for reports.
pub fn pressures_bar(lp: &LinePressureCalibration, torque_nm: f64) -> (f64, f64) {
    (
        lp.optimal_pa(2, true, torque_nm) / PA_PER_BAR,
        lp.optimal_pa(4, true, torque_nm) / PA_PER_BAR,
    )
}
