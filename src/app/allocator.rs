//! The process's memory allocator settings (glibc).
//!
//! A solver step allocates its per-MP arrays afresh (advected positions, the updated MP state,
//! the stage results): at 1e5 MPs those are 1-20 MB each. glibc serves blocks above its mmap
//! threshold (128 kB at start, raised dynamically only up to the largest block freed so far)
//! with fresh `mmap`s and returns freed heap tops to the kernel, so every step paid page faults
//! and the kernel's zeroing of new pages: ~8 % of the samples of a 1e5-MP profile
//! (`do_user_addr_fault`, `post_alloc_hook`, `_int_malloc`, `realloc`). Keeping blocks up to
//! 32 MiB (the largest threshold glibc accepts on 64-bit) in the heap and not trimming it lets
//! the next step reuse the same pages: the 1e5-MP ball (`benches/ros_1e5.yaml`) steps 1.15-1.2x
//! faster (measured with `cargo run --release --example scene_profile -- benches/ros_1e5.yaml`). The cost is that the process keeps its
//! peak heap instead of giving it back between steps, which a long-running node does anyway.
#![allow(unsafe_code)] // mallopt

/// Sets the allocator up for the solver's step pattern (see the module doc). Call it once, at the
/// start of `main`, before threads start; harmless (and without effect) elsewhere than glibc.
pub fn tune() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before any other thread exists.
    unsafe {
        // Both return 1 on success; a refused setting leaves glibc's default, which is correct,
        // only slower, so the result is not an error.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
