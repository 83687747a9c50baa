//! step-cost: one closed-loop step in process, with no IPC.
//!
//! Per step k: c_k = t(after plant step) - t(before reading the sensors), covering the plant's
//! sensor read-out, the controller's update (HPCU, TCU, EMS) and the plant's integration from
//! t_k to t_k+1, which is everything the shared-memory loop does per step besides moving the two
//! samples. The plant's and the controller's shares are recorded as histograms of their own.
//! Clock reads cost tens of ns on a VM's vDSO; they are included in c_k.

use std::time::Duration;

use anyhow::{Context, Result};
use controller::{Calibration, Controller};
use hdrhistogram::Histogram;
use plant::{Cycle, Plant, PlantConfig};
use shm_schema::Strategy;
use shm_transport::clock::now_ns;

use super::hist;

/// Histograms of the in-process step.
pub struct StepCost {
    /// Whole step (sensors + controller + plant), ns.
    pub step: Histogram<u64>,
    /// Plant integration only, ns.
    pub plant: Histogram<u64>,
    /// Controller update only, ns.
    pub controller: Histogram<u64>,
    /// Steps measured.
    pub steps: u64,
    /// Wall time of the loop.
    pub elapsed: Duration,
}

/// Runs the cycle `cycle` (name or path), from 0 to `t1_s` (None: all of it), under `strategy`.
pub fn step_cost(cycle: &str, t1_s: Option<f64>, strategy: Strategy) -> Result<StepCost> {
    let cfg = PlantConfig::builtin().context("loading the built-in plant configuration")?;
    let mut cyc = Cycle::resolve(cycle).with_context(|| format!("loading cycle '{cycle}'"))?;
    if let Some(t1) = t1_s {
        if t1 < cyc.duration_s() {
            cyc = cyc.slice(0.0, t1);
        }
    }
    let mut plant = Plant::new(&cfg, cyc).context("building the plant")?;
    let cal = Calibration::builtin().context("loading the built-in calibration")?;
    let mut ctrl = Controller::new(cal, strategy);
    let mut step = hist::new_ns();
    let mut plant_h = hist::new_ns();
    let mut ctrl_h = hist::new_ns();
    let total = plant.total_steps();
    let t_start = now_ns();
    for _ in 0..total {
        let t0 = now_ns();
        let state = plant.sensors();
        let t1 = now_ns();
        let cmd = ctrl.update(&state);
        let t2 = now_ns();
        plant.step(&cmd);
        let t3 = now_ns();
        hist::record(&mut step, t3 - t0);
        hist::record(&mut ctrl_h, t2 - t1);
        hist::record(&mut plant_h, t3 - t2);
    }
    Ok(StepCost {
        step,
        plant: plant_h,
        controller: ctrl_h,
        steps: total,
        elapsed: Duration::from_nanos(now_ns() - t_start),
    })
}
