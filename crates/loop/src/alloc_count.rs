//! A global allocator that counts the allocations a thread makes while it is armed, so a process
//! can report how many times its hot loop allocated (the answer must be 0).
//!
//! Allocations made inside an iceoryx2 call are counted apart ([`in_ipc`]): iceoryx2 0.10 heap-
//! allocates a small reference count for every loaned sample (upstream issue
//! eclipse-iceoryx/iceoryx2#101), which this project cannot remove, and the report keeps the two
//! apart so that each is seen for what it is.
//!
//! The `hil` binary installs it; a library only arms and reads it:
//!
//! ```
//! use hil_loop::alloc_count;
//!
//! alloc_count::arm();
//! let sum: u64 = (0..10u64).sum(); // no allocation
//! let n = alloc_count::disarm();
//! assert_eq!(n, 0);
//! # let _ = sum;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// Counts allocations of armed threads, then defers to the system allocator.
pub struct CountingAllocator;

static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // Const-initialised and without a destructor: touching them never allocates.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static IN_IPC: Cell<bool> = const { Cell::new(false) };
    static IPC_COUNT: Cell<u64> = const { Cell::new(0) };
}

#[inline]
fn note() {
    INSTALLED.store(true, Ordering::Relaxed);
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let counter = if IN_IPC.try_with(Cell::get).unwrap_or(false) {
                &IPC_COUNT
            } else {
                &COUNT
            };
            let _ = counter.try_with(|c| c.set(c.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Starts counting this thread's allocations from 0.
pub fn arm() {
    COUNT.with(|c| c.set(0));
    IPC_COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
}

/// Stops counting; returns the allocations made since [`arm`] outside iceoryx2 calls.
pub fn disarm() -> u64 {
    ARMED.with(|a| a.set(false));
    COUNT.with(Cell::get)
}

/// The allocations made inside [`in_ipc`] since [`arm`] (read after [`disarm`]).
pub fn ipc_allocations() -> u64 {
    IPC_COUNT.with(Cell::get)
}

/// Runs `f` (an iceoryx2 call) with its allocations counted as the middleware's.
#[inline]
pub fn in_ipc<R>(f: impl FnOnce() -> R) -> R {
    IN_IPC.with(|c| c.set(true));
    let r = f();
    IN_IPC.with(|c| c.set(false));
    r
}

/// Whether [`CountingAllocator`] is the global allocator of this process (it has seen an
/// allocation), so that a count of 0 means something.
pub fn installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}
