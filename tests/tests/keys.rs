//! A wrong or missing key is a clear error at start (`docs/security.md`), never a run that
//! silently gets nothing accepted: `vf-firmware` without a key or with a key file others can
//! read, `host-sim --connect` without a key, and `host-sim` with another key than the
//! firmware's.

use std::os::unix::fs::PermissionsExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use shared_host::harness::{FirmwareArgs, FirmwareProcess, LoopMode, Output};
use tests::{optimised_binary, test_bus, test_key};

fn dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vf-keys-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(cmd: &mut Command) -> (bool, String) {
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .expect("starting the program");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_firmware_refuses_to_start_without_a_private_key() {
    let fw = optimised_binary("firmware-linux", "vf-firmware");
    let (ok, err) = run(Command::new(&fw).args(["--bus", "keys-none", "--mode", "lockstep"]));
    assert!(!ok);
    assert!(err.contains("--key"), "{err}");
    let d = dir("fw");
    let (_, arg) = test_key(&d);
    let shared_host::harness::KeyArg::File(p) = arg else {
        unreachable!()
    };
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
    let (ok, err) = run(Command::new(&fw)
        .args(["--bus", "keys-loose", "--key"])
        .arg(&p));
    assert!(!ok);
    assert!(err.contains("chmod 600"), "{err}");
    std::fs::write(d.join("bad.key"), "not a key\n").unwrap();
    std::fs::set_permissions(d.join("bad.key"), std::fs::Permissions::from_mode(0o600)).unwrap();
    let (ok, err) = run(Command::new(&fw)
        .args(["--bus", "keys-bad", "--key"])
        .arg(d.join("bad.key")));
    assert!(!ok);
    assert!(err.contains("32 hexadecimal digits"), "{err}");
}

#[test]
fn the_simulator_fails_at_start_with_another_key_or_none() {
    let sim = optimised_binary("host-sim", "host-sim");
    let (ok, err) =
        run(Command::new(&sim).args(["run", "--connect", "--bus", "keys-x", "--quiet"]));
    assert!(!ok);
    assert!(err.contains("--connect needs"), "{err}");

    // A firmware with one key, the simulator with another.
    let spec = test_bus("keys");
    let shared_host::any::BusSpec::Userspace(name) = &spec else {
        return; // inside the vcan VM the userspace variant is enough: this is about keys
    };
    let d = dir("sim");
    let (_, fw_key) = test_key(&d);
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    let (_, sim_key) = test_key(&other);
    let shared_host::harness::KeyArg::File(sim_key) = sim_key else {
        unreachable!()
    };
    let mut args = FirmwareArgs::new(spec.clone(), LoopMode::Lockstep, fw_key);
    args.idle_timeout_s = Some(30.0);
    let mut fw = FirmwareProcess::spawn(
        &optimised_binary("firmware-linux", "vf-firmware"),
        &args,
        &Output::File(d.join("firmware.out")),
    )
    .unwrap();
    let t0 = Instant::now();
    let (ok, err) = run(Command::new(&sim)
        .args(["run", "--connect", "--bus", name, "--quiet", "--out"])
        .arg(d.join("out"))
        .arg("--key")
        .arg(&sim_key));
    let took = t0.elapsed();
    let _ = fw.stop(Duration::from_secs(5));
    assert!(!ok);
    assert!(err.contains("another key"), "{err}");
    assert!(took < Duration::from_secs(20), "the error took {took:?}");
    let _ = std::fs::remove_dir_all(&d);
}
