//! BatchEnv::step allocates no memory of its own once warmed up (counted by a global allocator).
//!
//! rapier 0.36.1's pipeline step itself makes a few small allocations every step, independent of
//! the number of steps: a solver cursor vector (1) and its modified-body list, rebuilt from empty
//! (1 + log2(N/4) growths): 2 for N <= 4, 4 for N = 16, 6 for N = 64, 8 for N = 256. Those are the
//! only ones allowed here.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use gdgr_core::{EnvConfig, Maze};
use gdgr_sim::BatchEnv;

// Counted per thread: the test harness's own threads allocate at times of their own (seen as 4
// extra in a loaded full-suite run), and only the stepping thread's allocations are the claim.
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: during thread teardown the slot may be gone; such allocations are not ours.
    let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
}

fn allocs() -> usize {
    ALLOCS.with(Cell::get)
}

struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn batch_step_does_not_allocate() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let cfg = EnvConfig {
        max_episode_steps: 50,
        ..Default::default()
    };
    let mut env = BatchEnv::new(&maze, cfg, 16, 3).unwrap();
    let mut actions = vec![[1.0f32, -1.0]; 16];
    // Warm up: let every buffer reach its working size (auto-resets included).
    for k in 0..200 {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = if (k / 7 + i) % 2 == 0 {
                [1.0, -0.5]
            } else {
                [-1.0, 0.8]
            };
        }
        env.step(&actions).unwrap();
    }
    let before = allocs();
    for k in 0..1000 {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = if (k / 7 + i) % 2 == 0 {
                [1.0, -0.5]
            } else {
                [-1.0, 0.8]
            };
        }
        env.step(&actions).unwrap();
    }
    let n = allocs() - before;
    // 16 worlds: rapier's own 4 per pipeline step, nothing from this crate (resets included).
    assert!(
        n <= 4 * 1000,
        "{n} allocations in 1000 batch steps of 16 worlds (rapier alone makes 4 per step)"
    );
}
