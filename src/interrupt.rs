//! SIGINT (Ctrl-C) and SIGTERM (what Slurm sends before it kills a job at its wall-time limit)
//! end a run cleanly: the handler only records the signal; the run driver sees it between two
//! steps, writes the state reached as a last frame and `summary.json` with status `interrupted`,
//! and `sph` exits with 128 + the signal's number (130, 143), as a shell reports a process
//! the signal killed. A second signal while that is written ends the process at once.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::flag;

/// The signal received last (0: none).
static RECEIVED: AtomicUsize = AtomicUsize::new(0);
/// Set by the first signal: the next one takes the signal's default action.
static ARMED: AtomicBool = AtomicBool::new(false);

/// Catches SIGINT and SIGTERM for the rest of the process (the `sph` command calls it; a library
/// user who handles signals does not).
pub fn install() -> std::io::Result<()> {
    for signal in [SIGINT, SIGTERM] {
        // Order matters: the default action is armed only after the first signal.
        flag::register_conditional_default(signal, &ARMED)?;
        flag::register_usize(signal, &RECEIVED, signal as usize)?;
        flag::register(signal, &ARMED)?;
    }
    Ok(())
}

/// The signal received since `install`, if any.
pub fn received() -> Option<Signal> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        n => Some(Signal(n as i32)),
    }
}

/// A signal that asked the run to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signal(pub i32);

impl Signal {
    pub fn name(self) -> String {
        match self.0 {
            SIGINT => "SIGINT".to_string(),
            SIGTERM => "SIGTERM".to_string(),
            n => format!("signal {n}"),
        }
    }

    /// The exit status of a process that stops for the signal: 128 + its number.
    pub fn exit_code(self) -> i32 {
        128 + self.0
    }
}
