//! The harness's upload policy against a scripted firmware on the userspace bus: a nack that a
//! resend can cure (a CRC mismatch after a damaged chunk) is answered by resending until the
//! ack; one that no resend cures (the bytes do not decode) ends the upload at once; silence ends
//! it at the timeout, after backed-off resends.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use shared::wire::NodeRole;
use shared::wire::messages::{
    Message, NackReason, NodeState, Status, TableAck, TableKind, TableNack,
};
use shared::wire::secoc::Key;
use shared_host::harness::{Peer, UploadPolicy, UploadStats, upload};
use shared_host::userspace::{JoinOptions, UserspaceBus};

/// The key the host signs with; the stand-in announces its check value (it verifies nothing:
/// the policy, not the authentication, is under test here).
fn key() -> Key {
    Key::new([0x33; 16]).unwrap()
}

/// The controller's announcement a signing host waits for.
fn announcement() -> Message {
    Message::Status(Status {
        node: NodeRole::Controller,
        tick: 0,
        state: NodeState::SafeState,
        flags: 0,
        frames_rx: 0,
        frames_tx: 0,
        errors: 0,
        config_version: 0,
        boot: 1,
        safe_reasons: 0,
        heartbeat_lost: 0,
        epoch: 0,
        key_check: key().check(),
    })
}

fn join(base: &std::path::Path) -> UserspaceBus {
    UserspaceBus::join_with(
        "harness",
        &JoinOptions {
            base_dir: Some(base.to_path_buf()),
            ..JoinOptions::default()
        },
    )
    .unwrap()
}

/// A firmware stand-in that answers the n-th `TableCommit` with `script[n]` (`None`: no
/// answer), and stops when `done` is set. Returns how many commits it saw.
fn scripted_firmware(
    base: std::path::PathBuf,
    script: Vec<Option<Result<(), NackReason>>>,
    done: Arc<AtomicBool>,
    joined: Arc<Mutex<bool>>,
) -> thread::JoinHandle<usize> {
    thread::spawn(move || {
        let mut fw = Peer::new(join(&base));
        *joined.lock().unwrap() = true;
        let mut commits = 0;
        let mut announced = Instant::now() - Duration::from_secs(1);
        while !done.load(Ordering::Relaxed) {
            if announced.elapsed() >= Duration::from_millis(100) {
                fw.send(&announcement()).unwrap();
                announced = Instant::now();
            }
            let Some(Message::TableCommit(c)) = fw.recv(Duration::from_millis(20)).unwrap() else {
                continue;
            };
            let answer = script.get(commits).copied().flatten();
            commits += 1;
            let reply = match answer {
                Some(Ok(())) => Message::TableAck(TableAck {
                    kind: TableKind::Trajectory,
                    version: c.version,
                }),
                Some(Err(reason)) => Message::TableNack(TableNack {
                    version: c.version,
                    reason,
                }),
                None => continue,
            };
            fw.send(&reply).unwrap();
        }
        commits
    })
}

fn run(
    script: Vec<Option<Result<(), NackReason>>>,
    policy: UploadPolicy,
) -> (Result<UploadStats, String>, usize, Duration) {
    let dir = tempfile::tempdir().unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let joined = Arc::new(Mutex::new(false));
    let fw = scripted_firmware(
        dir.path().to_path_buf(),
        script,
        done.clone(),
        joined.clone(),
    );
    let mut host = Peer::with_key(join(dir.path()), &key());
    while !*joined.lock().unwrap() {
        thread::sleep(Duration::from_millis(5));
    }
    assert!(
        host.bus_mut()
            .wait_for_peers(1, Duration::from_secs(5))
            .unwrap()
    );
    host.await_controller(Duration::from_secs(5))
        .expect("the stand-in announces itself");
    let t0 = Instant::now();
    let bytes = vec![0x5Au8; 300];
    let r = upload(
        &mut host,
        TableKind::Trajectory,
        7,
        &bytes,
        &policy,
        &AtomicBool::new(false),
    )
    .map_err(|e| e.to_string());
    let took = t0.elapsed();
    done.store(true, Ordering::Relaxed);
    (r, fw.join().unwrap(), took)
}

fn policy(timeout_ms: u64) -> UploadPolicy {
    UploadPolicy {
        timeout: Duration::from_millis(timeout_ms),
        resend: Duration::from_millis(100),
        max_resend: Duration::from_millis(400),
        pace: Duration::ZERO,
    }
}

#[test]
fn a_curable_nack_is_answered_by_resending_until_the_ack() {
    let script = vec![
        Some(Err(NackReason::CrcMismatch)),
        Some(Err(NackReason::OutOfOrder)),
        Some(Ok(())),
    ];
    let (r, commits, _) = run(script, policy(5_000));
    let stats = r.unwrap();
    assert_eq!(
        (stats.attempts, stats.nacks, commits),
        (3, 2, 3),
        "{stats:?}"
    );
}

#[test]
fn a_nack_no_resend_can_cure_ends_the_upload() {
    let (r, commits, _) = run(vec![Some(Err(NackReason::DecodeFailed))], policy(5_000));
    let e = r.unwrap_err();
    assert!(e.contains("rejected") && e.contains("DecodeFailed"), "{e}");
    assert_eq!(commits, 1);
}

#[test]
fn silence_ends_at_the_timeout_after_backed_off_resends() {
    // Waits of 100, 200, 400, 400 … ms: 5 attempts within 1.5 s (at 0, 0.1, 0.3, 0.7 and 1.1 s),
    // fewer on a loaded machine; a fixed 100 ms resend would make 15.
    let (r, commits, took) = run(vec![None; 32], policy(1_500));
    let e = r.unwrap_err();
    assert!(e.contains("no answer"), "{e}");
    assert!((3..=5).contains(&commits), "{commits} attempts: {e}");
    assert!(e.contains(&format!("{commits} attempts")), "{e}");
    assert!(took >= Duration::from_millis(1_500), "{took:?}");
}
