//! `hil`: the command line of the quadrotor HIL framework.

/// Counts the allocations of the real-time loops (they report it; the answer must be 0).
#[global_allocator]
static ALLOC: hil_loop::alloc_count::CountingAllocator = hil_loop::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    hil::cli::main()
}
