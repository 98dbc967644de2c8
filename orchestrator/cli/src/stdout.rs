//! Standard output that a closed pipe does not break: `copilot report RUN | head -1` is a
//! normal way to read one line, and `println!` panics when the reader has gone.
//!
//! Every line the CLI prints goes through [`outln!`] / [`out!`]. On the first "broken pipe" the
//! output is marked closed and later writes are dropped, but the command goes on: a run, a
//! training or a study whose reader left still finishes and writes its files (and exits 0 when
//! it succeeds). Any other write error is logged once and treated the same way.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

static CLOSED: AtomicBool = AtomicBool::new(false);

/// Write `args` to stdout unless it is closed; close it on the first error.
pub fn write(args: std::fmt::Arguments<'_>) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout.write_fmt(args).and_then(|()| stdout.flush()) {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            tracing::warn!(error = %e, "writing to stdout failed: the rest of the output is dropped");
        }
    }
}

/// `println!` for the CLI's output (see the module).
macro_rules! outln {
    () => {
        $crate::stdout::write(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` for the CLI's output (see the module).
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!($($arg)*))
    };
}
