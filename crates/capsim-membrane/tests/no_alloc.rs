//! The force evaluation and the volume correction allocate nothing (counted by a global
//! allocator wrapper installed for this test binary only).
//!
//! The count is per thread: the test harness's own threads may allocate while the body runs
//! (seen once in a loaded workspace run, session 8), and the membrane code is serial, so
//! only the calling thread's allocations belong to the hot path.

use capsim_membrane::{BendingParams, ElasticParams, Law, Membrane, MembraneParams, Vec3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // `const` initialization: no lazy allocation when the allocator first touches it.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn allocs() -> usize {
    ALLOCS.with(|a| a.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|a| a.set(a.get() + 1));
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn hot_path_allocates_nothing() {
    let params = MembraneParams {
        elastic: ElasticParams {
            gs: 1e-3,
            law: Law::Skalak { c: 100.0 },
        },
        bending: BendingParams::from_kc(2e-3),
        volume_penalty: 1.0,
    };
    let m = Membrane::icosphere(3, 8.0, params).unwrap();
    let mut x = m.initial_positions(Vec3::new(20.0, 20.0, 20.0));
    capsim_membrane::rng::perturb(&mut x, 0.05, 9);
    let mut f = vec![Vec3::ZERO; m.n_nodes()];
    let mut ws = m.workspace();
    let before = allocs();
    let e = m.forces(&mut f, &x).unwrap();
    let c = m.correct_volume(&mut x, &mut ws, true).unwrap();
    let after = allocs();
    // Exact count on this thread: zero allocations.
    assert_eq!(after - before, 0, "allocations in the hot path");
    assert!(e.total() > 0.0 && c.relative_error_after.abs() < 1e-12);
}
