//! SIGINT (Ctrl-C) and SIGTERM (what Slurm sends before it kills a job at its wall-time limit)
//! end a run cleanly: the handler only records the signal; the run driver sees it between two
//! steps, writes the state reached as a last frame and `summary.json` with status `interrupted`,
//! and `sph` exits with 128 + the signal's number (130, 143), as a shell reports a process
//! the signal killed. A second signal while that is written ends the process at once, unless it
//! comes within [`SAME_REQUEST`] of the first: then it is the same request delivered twice (to
//! the process and passed on by `sph exp run`, or by Slurm to every process of a job step and by
//! `pkill` to every `sph`), which must not cost the run its checkpoint.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use signal_hook::consts::{SIGINT, SIGTERM};

/// A repeat of a signal within this time of the first is the same request.
pub const SAME_REQUEST: Duration = Duration::from_secs(1);

/// The first signal received (0: none).
static RECEIVED: AtomicUsize = AtomicUsize::new(0);
/// When the first signal came: milliseconds since `START`, plus one (0: none yet).
static FIRST_AT: AtomicU64 = AtomicU64::new(0);
static START: OnceLock<Instant> = OnceLock::new();

/// Catches SIGINT and SIGTERM for the rest of the process (the `sph` command calls it; a library
/// user who handles signals does not).
pub fn install() -> std::io::Result<()> {
    let start = *START.get_or_init(Instant::now);
    for signal in [SIGINT, SIGTERM] {
        // SAFETY: the action is async-signal-safe: it reads the monotonic clock (clock_gettime),
        // touches atomics and, for a late second signal, takes the default action through
        // signal-hook's emulation, which is made to run in a handler.
        unsafe { signal_hook::low_level::register(signal, move || on_signal(signal, start)) }?;
    }
    Ok(())
}

fn on_signal(signal: i32, start: Instant) {
    let now = start.elapsed().as_millis() as u64 + 1;
    match FIRST_AT.compare_exchange(0, now, Ordering::SeqCst, Ordering::SeqCst) {
        Ok(_) => RECEIVED.store(signal as usize, Ordering::SeqCst),
        Err(first) if now - first >= SAME_REQUEST.as_millis() as u64 => {
            let _ = signal_hook::low_level::emulate_default_handler(signal);
        }
        Err(_) => {}
    }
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
