//! SIGINT/SIGTERM set a flag that every wait loop checks; waits are sliced so that the flag is
//! seen within [`crate::wait::MAX_SLICE_NS`] even when no frame arrives.
//!
//! A process started to die with its parent (PR_SET_PDEATHSIG = SIGTERM, as the orchestrator
//! starts its roles) would not die while stopped: a SIGTERM stays pending in a SIGSTOPped
//! process until something continues it, and a dead parent never will. So [`install`] turns
//! that death signal into SIGCONT, which the kernel delivers to a stopped process too (and
//! continues it), and the SIGCONT handler requests shutdown when the parent is gone: the same
//! clean exit as the SIGTERM, stopped or not. A SIGCONT while the parent lives (a resumed stop)
//! changes nothing.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// The parent whose death ends this process (0: none, the process does not die with its parent).
static PARENT: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_continue(_sig: libc::c_int) {
    // Only getppid and atomics: async-signal-safe.
    let parent = PARENT.load(Ordering::SeqCst);
    // SAFETY: getppid has no preconditions and cannot fail.
    if parent != 0 && unsafe { libc::getppid() } != parent {
        SHUTDOWN.store(true, Ordering::SeqCst);
    }
}

extern "C" fn on_signal(_sig: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Install the handler for SIGINT and SIGTERM (without SA_RESTART, so a blocking wait returns
/// with EINTR at once).
pub fn install() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a valid handler and empty mask is a valid argument;
        // the handler only performs an atomic store.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
    die_with_parent_even_stopped();
}

/// When this process was started to get SIGTERM at its parent's death, get SIGCONT instead and
/// shut down from its handler once the parent is gone (see the module comment). A process with
/// no death signal (started by a shell, a launch script) or another one is left as it is.
fn die_with_parent_even_stopped() {
    if parent_death_signal() != libc::SIGTERM {
        return;
    }
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    PARENT.store(parent, Ordering::SeqCst);
    // SAFETY: as in `install`; the handler makes only getppid and atomic calls. SA_RESTART: a
    // SIGCONT must not fail a blocking read (waits are sliced and re-check the flag anyway).
    let installed = unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_continue as *const () as libc::sighandler_t;
        libc::sigemptyset(&mut sa.sa_mask);
        sa.sa_flags = libc::SA_RESTART;
        libc::sigaction(libc::SIGCONT, &sa, std::ptr::null_mut()) == 0
    };
    if !installed {
        PARENT.store(0, Ordering::SeqCst);
        return;
    }
    // SAFETY: plain prctl with a valid signal number.
    let set = unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGCONT as libc::c_ulong,
            0,
            0,
            0,
        )
    };
    if set != 0 {
        // SIGTERM stays the death signal: the process still dies with its parent when running.
        return;
    }
    // The parent may have died before the switch: its SIGTERM then already came (and set the
    // flag), or it died between getppid and prctl, which this check sees.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } != parent {
        SHUTDOWN.store(true, Ordering::SeqCst);
    }
}

/// The death signal this process gets when its parent dies (0: none).
pub fn parent_death_signal() -> libc::c_int {
    let mut sig: libc::c_int = 0;
    // SAFETY: PR_GET_PDEATHSIG writes one c_int through the pointer, which is valid.
    let got = unsafe {
        libc::prctl(
            libc::PR_GET_PDEATHSIG,
            &mut sig as *mut libc::c_int,
            0,
            0,
            0,
        )
    };
    if got == 0 {
        sig
    } else {
        0
    }
}

/// Whether SIGINT or SIGTERM arrived.
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::SeqCst)
}

/// Request shutdown from inside the process (e.g. a fatal error in another thread).
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}
