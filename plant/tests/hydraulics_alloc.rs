//! Hydraulics::step does not allocate: counted with a global allocator. One test in this binary
//! so no other test's allocations are counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use plant::hydraulics::{Hydraulics, HydraulicsInput, HydraulicsParams};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwards the caller's layout to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let p = HydraulicsParams::builtin().expect("built-in hydraulics.toml is valid");
    let mut h = Hydraulics::new(&p);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut acc = 0.0;
    for k in 0..20_000u32 {
        let x = f64::from(k) * 1e-3;
        let inp = HydraulicsInput {
            lcsv_current_a: 0.45 + 0.45 * (5.0 * x).sin(),
            input_speed_rad_s: 100.0 * (1.0 + (2.0 * x).cos()),
            eop_speed_cmd_rad_s: if k % 4000 < 2000 { 200.0 } else { 0.0 },
        };
        acc += h.step(&inp, 1e-3).line_pressure_pa;
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "Hydraulics::step allocated");
}
