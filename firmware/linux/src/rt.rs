//! What real-time treatment the machine grants: SCHED_FIFO, locked memory, CPU pinning.
//! Each is attempted and its outcome reported in plain words; none is required.

pub use shared_host::timing::RtReport;

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Tries SCHED_FIFO at `priority`, `mlockall`, and pinning to `cpu` (if given).
pub fn setup(priority: i32, cpu: Option<usize>) -> RtReport {
    let mut r = RtReport {
        sched_fifo: false,
        fifo_priority: priority,
        mlockall: false,
        cpu: None,
        notes: Vec::new(),
    };
    // SAFETY: plain syscalls on the calling thread with valid, initialised arguments.
    unsafe {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            r.sched_fifo = true;
        } else {
            r.notes.push(format!(
                "SCHED_FIFO not granted ({}): running with normal scheduling; latency figures are those of a time-shared thread",
                errno_text()
            ));
        }
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
            r.mlockall = true;
        } else {
            r.notes.push(format!(
                "mlockall not granted ({}): page faults possible",
                errno_text()
            ));
        }
        if let Some(c) = cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                r.cpu = Some(c);
            } else {
                r.notes
                    .push(format!("pinning to CPU {c} refused ({})", errno_text()));
            }
        }
    }
    r
}

/// Monotonic time in nanoseconds (CLOCK_MONOTONIC).
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (absolute-deadline sleeping:
/// no drift accumulates from the loop's own run time).
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
}
