//! Feeds text to the camera file parser (`--camera FILE` of `host-sim detect`, `render`
//! and `run`), through the parser `Camera::from_file` calls (`host_sim::fuzzing`).
//!
//! Input: the file's bytes (UTF-8 only, as `read_to_string` requires).
//!
//! Oracles: nothing panics; a rejection is a typed `PerceptionError`; Ok ⇒ a usable pinhole
//! camera (sensor 1 px … 32768 px per side, finite positive focal lengths, principal point on
//! the sensor, a finite mount pose with a unit quaternion); the camera written back as a
//! camera file parses to the same camera (intrinsics exactly, the mount to 1e-12: the parser
//! renormalises its quaternion).
#![no_main]

use host_sim::fuzzing::{camera_to_toml, parse_camera};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cam) = parse_camera(text) else { return };
    let k = &cam.intrinsics;
    assert!((1..=1 << 15).contains(&k.width) && (1..=1 << 15).contains(&k.height));
    assert!(k.fx.is_finite() && k.fx > 0.0 && k.fy.is_finite() && k.fy > 0.0);
    assert!((-0.5..=f64::from(k.width) - 0.5).contains(&k.cx));
    assert!((-0.5..=f64::from(k.height) - 0.5).contains(&k.cy));
    let m = cam.mount.to_array();
    assert!(m.iter().all(|x| x.is_finite()));
    assert!((cam.mount.orientation.norm() - 1.0).abs() < 1e-12);
    let toml = camera_to_toml(&cam).expect("a parsed camera serialises");
    let again = parse_camera(&toml).unwrap_or_else(|e| panic!("{toml:?} does not parse: {e}"));
    assert_eq!(again.intrinsics, cam.intrinsics);
    let a = again.mount.to_array();
    assert!(
        a.iter().zip(&m).all(|(x, y)| (x - y).abs() <= 1e-12),
        "{a:?} vs {m:?}"
    );
});
