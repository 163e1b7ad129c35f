//! Ctrl-C and SIGTERM ask a run to stop after its current step, with a checkpoint; a second one
//! stops it at once.

use std::sync::atomic::{AtomicI32, Ordering};

/// The signal that asked the run to stop (0: none).
static STOP: AtomicI32 = AtomicI32::new(0);

#[cfg(unix)]
extern "C" fn on_signal(sig: libc::c_int) {
    if STOP.swap(sig, Ordering::SeqCst) != 0 {
        // SAFETY: `_exit` is async-signal-safe; the second signal means "now".
        unsafe { libc::_exit(128 + sig) }
    }
}

/// Catch SIGINT and SIGTERM from now on.
pub fn install() {
    #[cfg(unix)]
    // SAFETY: `on_signal` only touches an atomic and calls `_exit`, both async-signal-safe.
    unsafe {
        let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// The signal that asked the run to stop, if one did: its name and the exit code it stands for
/// (128 + its number, as shells report it).
pub fn requested() -> Option<(&'static str, u8)> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        #[cfg(unix)]
        libc::SIGINT => Some(("Ctrl-C (SIGINT)", 130)),
        #[cfg(unix)]
        libc::SIGTERM => Some(("SIGTERM", 143)),
        s => Some(("a signal", (128 + s).clamp(0, 255) as u8)),
    }
}
