//! Feeds text to the candump log parser (`shared_host::candump::parse_line` and
//! `parse_log`), the reader of `out/bus.log` and of logs taken with `candump -L`.
//!
//! Input: bytes taken as UTF-8 (lossily: the reader of a file would refuse other bytes
//! before the parser sees them); the first line goes to `parse_line`, the whole text to
//! `parse_log`.
//!
//! Oracles:
//! - nothing panics; errors are typed (`ParseErrorKind`, with the 1-based line for a log);
//! - an entry parsed from a line, written back with the candump `Writer`, parses again to
//!   the same entry — with its timestamp truncated to whole microseconds, the resolution
//!   candump and the `Writer` use (canplayer reads the fraction as microseconds, so the
//!   writer must not print more digits) — and writing that entry again gives the same text;
//! - a parsed log written back entry by entry parses to the same entries (same truncation),
//!   and has as many entries as the log has non-blank lines.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use shared_host::candump::{LogEntry, Writer, parse_line, parse_log};

fn micros(e: &LogEntry) -> LogEntry {
    let mut e = e.clone();
    e.timestamp = Duration::new(e.timestamp.as_secs(), e.timestamp.subsec_micros() * 1000);
    e
}

fn write(entries: &[LogEntry]) -> String {
    let mut w = Writer::new(Vec::new());
    for e in entries {
        w.write_entry(e).expect("writing to a Vec");
    }
    String::from_utf8(w.into_inner()).expect("the writer writes UTF-8")
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let first = text.lines().next().unwrap_or("");
    if let Ok(e) = parse_line(first) {
        let line = write(std::slice::from_ref(&e));
        let again = parse_line(line.trim_end_matches('\n'))
            .unwrap_or_else(|err| panic!("written entry {line:?} does not parse: {err}"));
        assert_eq!(again, micros(&e), "written as {line:?}");
        assert_eq!(
            write(std::slice::from_ref(&again)),
            line,
            "writing is not a fixed point"
        );
    }
    if let Ok(entries) = parse_log(&text) {
        let nonblank = text.split('\n').filter(|l| !l.trim().is_empty()).count();
        assert_eq!(entries.len(), nonblank);
        let written = write(&entries);
        let again = parse_log(&written).expect("a written log parses");
        let want: Vec<LogEntry> = entries.iter().map(micros).collect();
        assert_eq!(again, want);
    }
});
