//! `ClosedLoop::step` is the 1 ms hot path of every run: it must not allocate. A counting global
//! allocator sees every allocation made while the in-process loop steps through the launch,
//! the first shifts and the EV to HEV change of FTP-72, under both strategies and both pacings'
//! bookkeeping (lockstep untimed, lockstep timed, as the shm server times every step).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use closed_loop::{InProcessSpec, LoopOptions};
use shm_schema::Strategy;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn the_loop_step_does_not_allocate_through_launch_shifts_and_mode_change() {
    for strategy in [Strategy::Existing, Strategy::Optimal] {
        for measure_latency in [false, true] {
            let mut spec = InProcessSpec::new("ftp72", strategy, "noalloc");
            spec.inputs.t0_s = Some(340.0);
            spec.inputs.duration_s = Some(30.0);
            spec.options = LoopOptions {
                measure_latency,
                ..spec.options
            };
            let mut lp = spec.build().expect("loop");
            // The first step connects (in process: at once) and starts the clock.
            assert!(lp.step().is_some());
            let before = ALLOCS.load(Ordering::Relaxed);
            let mut n = 0u64;
            let mut checksum = 0.0;
            while let Some(row) = lp.step() {
                checksum += row.line_pressure_bar;
                n += 1;
            }
            let after = ALLOCS.load(Ordering::Relaxed);
            assert_eq!(n, 29_999);
            assert!(checksum > 0.0);
            assert_eq!(
                after - before,
                0,
                "allocations inside ClosedLoop::step ({strategy}, timed {measure_latency})"
            );
            let out = lp.finish().expect("finish");
            assert!(out.summary.shifts > 0, "the slice shifts");
            assert!(out.summary.mode_changes > 0, "the slice changes mode");
        }
    }
}
