//! Allocator settings for the batch commands (calibration, the study, their benchmarks).
//!
//! glibc's malloc hands memory back to the kernel as soon as more than 128 KiB sits free at the
//! top of the heap, and serves large blocks with fresh `mmap`s. The decoder's cross-validation
//! allocates and frees a few 0.4 MiB matrices per fold, so with the defaults every fold faults
//! its pages in again: 3.5 ms of the 10 ms FC cross-validation of a 288 x 22 x 750 subject
//! went to page faults. [`keep_freed_memory`] makes the allocator keep what it was given.
//! Freed blocks are reused, so the peak barely moves (measured: calibrating a 105.5 MiB Kaya-size
//! file 120.9 -> 121.3 MiB, `copilot reproduce` 81 -> 81.7 MiB); the step loop and the agent
//! processes never call it.

/// Blocks up to this size come from the heap instead of their own `mmap` (glibc's maximum).
const MMAP_THRESHOLD: i32 = 32 << 20;
/// Free memory at the top of the heap kept instead of returned to the kernel.
const TRIM_THRESHOLD: i32 = 256 << 20;

/// Keeps freed memory in the process (see the module doc). Returns whether the allocator took
/// the settings: `false` on a C library other than glibc, where nothing changes.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only stores the two parameters in glibc's malloc state; it is safe
        // to call at any time, from any thread.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_the_settings() {
        assert!(super::keep_freed_memory());
    }
}
