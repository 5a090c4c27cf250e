//! SocketCAN on a real `vcan0`: two sockets exchange classic and FD frames, and — when
//! can-utils' `candump` is installed — `candump -L` on the same interface sees exactly the
//! frames sent, parsed back with our candump parser.
//!
//! Where there is no `vcan0` (no SocketCAN in the kernel, as on the development machines)
//! the test prints `SKIPPED: no vcan0 (…)` and passes, unless vcan is required: then a
//! missing `vcan0` or a missing `candump` fails it, so CI cannot pass by skipping. Required
//! means `VF_TEST_CAN=vcan0` (the tests crate's switch to SocketCAN, which
//! `scripts/vcan-inside.sh` sets inside the VM) or `VFBUS_REQUIRE_VCAN` set. `.ci/run` runs
//! it inside the VM; by hand:
//!
//! ```text
//! cargo test -p shared-host --test socketcan --no-run   # prints the binary path
//! ../shared/vcan-vm/vcan-vm.sh --share "$PWD" --env VF_TEST_CAN=vcan0 -- \
//!     target/debug/deps/socketcan-<hash> --nocapture socketcan
//! ```
#![cfg(target_os = "linux")]

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use shared::bus::{BusHealth, CanBus};
use shared::frame::Frame;
use shared_host::candump::parse_log;
use shared_host::socketcan::SocketCanBus;

const IFACE: &str = "vcan0";

/// Whether this run must not skip: inside the vcan VM, where a skip would hide a broken
/// backend. `VF_TEST_CAN` naming another interface is a mistake, not a request to skip.
fn vcan_required() -> bool {
    match std::env::var("VF_TEST_CAN") {
        Ok(i) if !i.is_empty() => {
            assert_eq!(i, IFACE, "VF_TEST_CAN={i}: this test only runs on {IFACE}");
            true
        }
        _ => std::env::var_os("VFBUS_REQUIRE_VCAN").is_some(),
    }
}

/// Both sockets, or `None` after printing why the test is skipped.
fn open_pair() -> Option<(SocketCanBus, SocketCanBus)> {
    match SocketCanBus::open(IFACE).and_then(|a| Ok((a, SocketCanBus::open(IFACE)?))) {
        Ok(pair) => Some(pair),
        Err(e) => {
            assert!(
                !vcan_required(),
                "vcan is required (VF_TEST_CAN / VFBUS_REQUIRE_VCAN) but {IFACE} cannot be \
                 opened: {e}"
            );
            println!("SKIPPED: no {IFACE} ({e})");
            None
        }
    }
}

fn test_frames() -> Vec<Frame> {
    vec![
        Frame::fd(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(), // FD + BRS
        Frame::new(0x124, false, true, false, &[0x11; 12]).unwrap(), // FD, no BRS
        Frame::classic(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        Frame::new(0x1234_5678, true, false, false, &[0xAB]).unwrap(), // classic, extended
        Frame::new(0x1FFF_FFFF, true, true, true, &[0x5A; 64]).unwrap(), // FD 64, extended
        Frame::classic(0x000, &[]).unwrap(),
    ]
}

/// CAN receivers registered on the interface (`/proc/net/can/rcvlist_all`), to know when a
/// spawned `candump` is listening.
fn receivers_on_iface() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/net/can/rcvlist_all").ok()?;
    Some(
        text.lines()
            .filter(|l| l.trim_start().starts_with(IFACE))
            .count(),
    )
}

#[test]
fn socketcan_vcan0_fd_and_classic_between_two_sockets() {
    let Some((mut a, mut b)) = open_pair() else {
        return;
    };
    let before = receivers_on_iface();
    let candump = Command::new("candump")
        .args(["-L", IFACE])
        .stdout(Stdio::piped())
        .spawn()
        .ok();
    if let Some(c) = &candump {
        // Wait until candump's socket is registered (or, without /proc, give it a second).
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            match (before, receivers_on_iface()) {
                (Some(b0), Some(now)) if now > b0 => break,
                (None, _) | (_, None) if t.elapsed() > Duration::from_secs(1) => break,
                _ => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        println!("candump running (pid {})", c.id());
    } else {
        assert!(
            !vcan_required(),
            "vcan is required but candump (can-utils) cannot be started: the cross-check \
             would be skipped"
        );
        println!("candump not installed: no cross-check with can-utils");
    }

    let frames = test_frames();
    for f in &frames[..5] {
        a.send(f).unwrap();
        let got = b.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(got, Some(*f), "b received");
    }
    // The sender does not get its own frames back (default socket options).
    assert_eq!(a.recv_timeout(Duration::from_millis(100)).unwrap(), None);
    // And the other way round.
    b.send(&frames[5]).unwrap();
    assert_eq!(
        a.recv_timeout(Duration::from_secs(5)).unwrap(),
        Some(frames[5])
    );
    assert_eq!(b.recv().unwrap(), None);
    println!(
        "two SocketCAN sockets on {IFACE}: {} frames exchanged",
        frames.len()
    );

    if let Some(mut c) = candump {
        std::thread::sleep(Duration::from_millis(200));
        // SIGTERM lets candump flush its buffered stdout (SIGKILL would not).
        let _ = Command::new("kill")
            .args(["-TERM", &c.id().to_string()])
            .status();
        let mut out = String::new();
        c.stdout.take().unwrap().read_to_string(&mut out).unwrap();
        let _ = c.wait();
        println!("candump -L {IFACE} saw:\n{out}");
        let seen: Vec<Frame> = parse_log(&out)
            .expect("candump output parses")
            .into_iter()
            .map(|e| {
                assert_eq!(e.interface, IFACE);
                e.frame
            })
            .collect();
        assert_eq!(
            seen, frames,
            "candump saw exactly the frames sent, in order"
        );
        println!("candump cross-check: {} frames, all equal", seen.len());
    }
}

/// Runs `ip link set IFACE up|down`; panics when it fails (only inside the VM, as root).
fn set_link(up: bool) {
    let state = if up { "up" } else { "down" };
    let st = Command::new("ip")
        .args(["link", "set", IFACE, state])
        .status()
        .unwrap_or_else(|e| panic!("running `ip link set {IFACE} {state}`: {e}"));
    assert!(st.success(), "`ip link set {IFACE} {state}`: {st}");
}

/// Brings the link back up however the test ends, so a failure does not take the later
/// tests' interface with it.
struct LinkUpOnDrop;

impl Drop for LinkUpOnDrop {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "set", IFACE, "up"])
            .status();
    }
}

/// Tests that change the interface's state run only where vcan is required (inside the VM,
/// as root); elsewhere they would take a developer's vcan0 down.
fn may_change_link() -> bool {
    if !vcan_required() {
        println!("SKIPPED: sets {IFACE} down and up: only where vcan is required (the VM)");
    }
    vcan_required()
}

#[test]
fn socketcan_link_down_is_health_not_a_failure() {
    let Some((mut a, mut b)) = open_pair() else {
        return;
    };
    if !may_change_link() {
        return;
    }
    let _up = LinkUpOnDrop;
    let f = Frame::fd(0x321, &[1, 2, 3]).unwrap();
    assert_eq!(
        (a.health(), b.health()),
        (BusHealth::Active, BusHealth::Active)
    );
    set_link(false);
    // A send fails and says why; the health says Down.
    let e = a.send(&f).unwrap_err();
    assert_eq!(e.raw_os_error(), None, "{e}");
    assert!(e.to_string().contains("interface down"), "{e}");
    assert_eq!(a.health(), BusHealth::Down);
    // A receive reports the link going down through the health, not as an error, and
    // waits it out like silence.
    assert_eq!(b.recv().unwrap(), None);
    assert_eq!(b.health(), BusHealth::Down);
    assert_eq!(b.recv_timeout(Duration::from_millis(50)).unwrap(), None);
    assert!(a.send(&f).is_err());
    println!("{IFACE} down: send fails ({e}), receive returns nothing, health Down");

    set_link(true);
    // The first send that goes out is Active again, and traffic flows both ways.
    a.send(&f).unwrap();
    assert_eq!(a.health(), BusHealth::Active);
    assert_eq!(b.recv_timeout(Duration::from_secs(5)).unwrap(), Some(f));
    // Receiving alone does not clear Down (frames queued before the link went down are
    // delivered after the error); b's own first send does.
    assert_eq!(b.health(), BusHealth::Down);
    b.send(&f).unwrap();
    assert_eq!(b.health(), BusHealth::Active);
    assert_eq!(a.recv_timeout(Duration::from_secs(5)).unwrap(), Some(f));
    println!("{IFACE} up again: both sockets Active, frames flow");
}

#[test]
fn socketcan_error_frames_set_health_and_are_not_data() {
    use socketcan::errors::{CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL, CAN_ERR_RESTARTED};
    use socketcan::{CanDataFrame, CanErrorFrame, CanSocket, EmbeddedFrame, Socket, StandardId};
    let Some((_, mut b)) = open_pair() else {
        return;
    };
    // A vcan has no controller to report errors; a raw socket writes the driver's part.
    let driver = CanSocket::open(IFACE).expect("a second raw socket on vcan0");
    let passive = libc::CAN_ERR_CRTL_TX_PASSIVE as u8;
    let steps = [
        (
            CAN_ERR_CRTL | CAN_ERR_CNT,
            [0, passive, 0, 0, 0, 0, 128, 0],
            BusHealth::Passive,
        ),
        (CAN_ERR_BUSOFF, [0; 8], BusHealth::BusOff),
        (CAN_ERR_RESTARTED, [0; 8], BusHealth::Active),
    ];
    let data = Frame::classic(0x55, &[5]).unwrap();
    for (i, (bits, bytes, want)) in steps.into_iter().enumerate() {
        let skipped = b.skipped();
        driver
            .write_frame(&CanErrorFrame::new_error(bits, &bytes).unwrap())
            .expect("writing an error frame on vcan0");
        // A data frame behind it: what b receives is that frame, the error frame is not
        // passed up.
        driver
            .write_frame(&CanDataFrame::new(StandardId::new(0x55).unwrap(), &[5]).unwrap())
            .unwrap();
        assert_eq!(
            b.recv_timeout(Duration::from_secs(5)).unwrap(),
            Some(data),
            "step {i}"
        );
        assert_eq!(
            b.skipped(),
            skipped + 1,
            "step {i}: the error frame was skipped"
        );
        assert_eq!(b.health(), want, "step {i}");
    }
    println!("error frames on {IFACE}: Passive, BusOff, Active (restarted); none passed up");
}

#[test]
fn socketcan_open_error_is_clear() {
    match SocketCanBus::open("vfbusnosuch0") {
        Ok(_) => panic!("an interface named vfbusnosuch0 exists?"),
        Err(e) => {
            println!("opening a missing interface: {e}");
            let text = e.to_string();
            if SocketCanBus::available() {
                assert!(
                    text.contains("vfbusnosuch0") && text.contains("not found"),
                    "{text}"
                );
            } else {
                assert_eq!(
                    text,
                    "SocketCAN not available on this kernel (AF_CAN unsupported): use the \
                     userspace bus or run inside vcan-vm"
                );
            }
        }
    }
}
