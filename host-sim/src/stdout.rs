//! Printing a command's results to stdout without panicking when the reader goes away
//! (`host-sim guides list | head -1`): `println!` panics on a closed pipe, [`outln!`] returns
//! the error, and `main` ends quietly with success on a broken pipe, as `ls | head` does.

use std::io::{self, Write};

/// Writes one line to stdout.
///
/// # Errors
/// The write failed (a closed pipe gives [`io::ErrorKind::BrokenPipe`]).
pub(crate) fn line(args: std::fmt::Arguments<'_>) -> io::Result<()> {
    let mut out = io::stdout().lock();
    out.write_fmt(args)?;
    out.write_all(b"\n")
}

/// Whether `e` is, at its root, a closed stdout.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<io::Error>()
            .is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe)
    })
}

/// `println!` that returns an `io::Result` instead of panicking.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::stdout::line(format_args!($($arg)*))
    };
}
