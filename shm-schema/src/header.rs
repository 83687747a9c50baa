use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{SCHEMA_VERSION, STEP_S};

/// Header carried at the front of every payload.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil.Header.v2")]
pub struct Header {
    /// [`SCHEMA_VERSION`] of the sender; a receiver rejects any other value.
    pub schema_version: u32,
    /// A tag derived from the run id, so that a sample from another run is recognised even if
    /// it reached this run's service.
    pub run_tag: u32,
    /// Step number k. The controller's answer carries the step of the state it answers.
    pub step: u64,
    /// Simulated time of the state, k * dt, in seconds.
    pub sim_time_s: f64,
    /// Sender's CLOCK_MONOTONIC at send, in nanoseconds; 0 when not stamped (in-process runs).
    /// Used only for latency figures, never by model code.
    pub send_time_ns: u64,
}

impl Header {
    /// A header for step `step` of the run tagged `run_tag`, not yet time-stamped.
    pub fn new(step: u64, run_tag: u32) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            run_tag,
            step,
            sim_time_s: step as f64 * STEP_S,
            send_time_ns: 0,
        }
    }
}

impl Default for Header {
    fn default() -> Self {
        Self::new(0, 0)
    }
}
