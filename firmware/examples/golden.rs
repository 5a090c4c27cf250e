//! The golden scenario's generator and host replayer.
//!
//! ```sh
//! cargo run -p firmware --example golden -- gen    # rewrites firmware/golden/{inputs.bin,expected.txt}
//! cargo run -p firmware --example golden -- hash   # replays the committed blob, prints ticks= hash=
//! ```
//!
//! The scenario (400 ticks at 1 kHz) is written to exercise every path of the tick once:
//! start in the safe state with one arm silent, join, ramp in; camera frames of six experts
//! at 30 Hz around the moving end effector (one of them with the other quaternion sign), a
//! removal, an invalid (not SPD) expert, a gap without frames so the experts fade, a clear
//! followed by a frame of twelve; a non-finite joint state (rejected), a dropout of the remote
//! arm long enough for the watchdog (safe state, recovery ramp); and a burst of large
//! coupling offsets that saturates the wrenches, clamps torques and hits the rate limit.
//! The trajectory table has 32 samples along a path the end effector passes, turning by
//! 0.5 rad on the way.
//!
//! Regenerate only when the inputs or the controller's numerics are meant to change; the
//! hash in `expected.txt` is what the host test and the Cortex-M image check against.

use std::path::PathBuf;

use firmware::golden::{self, FORMAT, Header, MAGIC, MAX_VISION_PER_TICK, TickRecord};
use firmware::{Config, JointState, VisionInput};
use nalgebra::{Matrix6, UnitQuaternion, Vector3};
use shared::Pose;
use shared::kinematics::ArmModel;
use shared::wire::cov::pack6;
use shared::wire::table::TrajectorySample;

const TICKS: u32 = 400;

fn joints(k: u32) -> [f32; 7] {
    let t = k as f32 * 1e-3;
    let s = |f: f32, a: f32| a * libm::sinf(f * t);
    [
        s(1.5, 0.3),
        0.6 + s(2.1, 0.1),
        s(0.9, 0.2),
        -1.2 + s(1.2, 0.15),
        s(2.7, 0.3),
        1.0 + s(1.8, 0.2),
        s(2.4, 0.5),
    ]
}

fn state(k: u32, offset: f32) -> JointState {
    let q0 = joints(k);
    let q1 = joints(k + 1);
    let q = core::array::from_fn(|i| q0[i] + offset * (i as f32 - 3.0) / 3.0);
    let dq = core::array::from_fn(|i| (q1[i] - q0[i]) * 1e3);
    JointState { q, dq }
}

fn cov(scale: f32) -> Matrix6<f32> {
    let sd = [1.5e-3, 1.5e-3, 3e-3, 1.5e-2, 1.5e-2, 3e-2];
    Matrix6::from_fn(|i, j| {
        let rho = if i == j {
            1.0
        } else if (i < 3) == (j < 3) {
            0.25
        } else {
            0.05
        };
        rho * sd[i] * sd[j] * scale
    })
}

fn frame(model: &ArmModel<f32>, k: u32, n: u16, out: &mut Vec<VisionInput>) {
    let x_ee = model.fk(&joints(k));
    for m in 0..n {
        let a = f32::from(m) * 2.399 + k as f32 * 1e-3;
        let r = 0.006 * (f32::from(m) + 1.0).sqrt();
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(
            0.05 * (a.sin()),
            0.05 * (a.cos()),
            if m.is_multiple_of(3) { 0.3 } else { -0.1 },
        ));
        let p = Pose::new(
            x_ee.position + Vector3::new(r * a.cos(), r * a.sin(), -0.012),
            rot * x_ee.orientation,
        );
        let mut mean = p.to_array();
        if m == 2 {
            for c in &mut mean[3..] {
                *c = -*c;
            }
        }
        out.push(VisionInput::Upsert {
            id: m,
            mean,
            cov_upper: pack6(&cov(1.0 + 0.1 * f32::from(m))),
        });
    }
}

fn generate() -> (Header, Vec<TickRecord>) {
    let model = ArmModel::<f32>::lwr4();
    let x0 = model.fk(&joints(0));
    let cfg = Config {
        x_targ: Pose::new(
            x0.position + Vector3::new(0.03, -0.02, -0.05),
            x0.orientation,
        )
        .to_array(),
        expert_max_age: 0.05,
        expert_fade_tau: 0.02,
        recover_ramp: 0.05,
        // Low enough that the coupling plus the fixture reach it: the saturation path runs.
        max_ee_force: 20.0,
        ..Config::default()
    };
    // 32 samples from 5 cm before to 15 cm past the start pose, turning by 0.5 rad.
    let axis = Vector3::new(0.3, -1.0, 0.2).normalize();
    let table = (0..32)
        .map(|d| {
            let u = d as f32 / 31.0;
            let p = Pose::new(
                x0.position + Vector3::new(0.1, 0.05, -0.15) * u - Vector3::new(0.0, 0.0, -0.05),
                UnitQuaternion::from_scaled_axis(axis * (0.5 * u)) * x0.orientation,
            );
            TrajectorySample {
                t: u,
                mean: p.to_array(),
                cov_upper: pack6(&(cov(100.0) * (1.0 + u))),
            }
        })
        .collect();
    let header = Header {
        magic: MAGIC,
        format: FORMAT,
        config: cfg,
        table,
        ticks: TICKS,
    };
    let mut ticks = Vec::new();
    for k in 0..TICKS {
        let mut vision = Vec::new();
        if k % 33 == 5 && !(190..250).contains(&k) {
            frame(&model, k, if k >= 250 { 12 } else { 6 }, &mut vision);
        }
        if k == 138 {
            vision.push(VisionInput::Remove { id: 3 });
            let mut bad = cov(1.0);
            bad[(0, 0)] = -1.0;
            vision.push(VisionInput::Upsert {
                id: 9,
                mean: x0.to_array(),
                cov_upper: pack6(&bad),
            });
        }
        if k == 250 {
            vision.insert(0, VisionInput::Clear);
        }
        assert!(vision.len() <= MAX_VISION_PER_TICK);
        let offset = if (350..372).contains(&k) { 0.25 } else { 0.005 };
        let mut remote = Some(state(k, 0.0));
        let input = if k < 5 { None } else { Some(state(k, offset)) };
        if k == 300 {
            remote = Some(JointState {
                q: [f32::NAN; 7],
                dq: [0.0; 7],
            });
        }
        if (310..324).contains(&k) {
            remote = None;
        }
        ticks.push(TickRecord {
            now_us: u64::from(k) * 1000,
            remote,
            input,
            vision: heapless::Vec::from_slice(&vision).expect("capacity checked above"),
        });
    }
    (header, ticks)
}

fn encode(header: &Header, ticks: &[TickRecord]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = vec![0u8; 64 * 1024];
    out.extend_from_slice(postcard::to_slice(header, &mut buf).expect("header fits"));
    for t in ticks {
        out.extend_from_slice(postcard::to_slice(t, &mut buf).expect("record fits"));
    }
    out
}

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden")
}

fn line(s: &golden::Summary) -> String {
    format!("ticks={} hash={:#018x}", s.ticks, s.hash)
}

fn main() {
    let cmd = std::env::args().nth(1).unwrap_or_else(|| "hash".into());
    match cmd.as_str() {
        "gen" => {
            let (h, t) = generate();
            let blob = encode(&h, &t);
            let s = golden::replay(&blob).expect("the generated blob replays");
            std::fs::create_dir_all(dir()).expect("create firmware/golden");
            std::fs::write(dir().join("inputs.bin"), &blob).expect("write inputs.bin");
            let text = format!(
                "# FNV-1a 64 of every output bit of the golden scenario (firmware/src/golden.rs).\n\
                 # Written by `cargo run -p firmware --example golden -- gen`; checked by the host\n\
                 # test firmware/tests/golden.rs and by the Cortex-M image under QEMU.\n{}\n",
                line(&s)
            );
            std::fs::write(dir().join("expected.txt"), text).expect("write expected.txt");
            println!(
                "{} bytes={} flags_seen={:#x} running_ticks={}",
                line(&s),
                blob.len(),
                s.flags_seen,
                s.running_ticks
            );
        }
        "hash" => {
            let path = std::env::args()
                .nth(2)
                .map(PathBuf::from)
                .unwrap_or_else(|| dir().join("inputs.bin"));
            let blob = std::fs::read(&path).expect("read the blob");
            match golden::replay(&blob) {
                Ok(s) => println!("{}", line(&s)),
                Err(e) => {
                    eprintln!("golden: {e:?}");
                    std::process::exit(1)
                }
            }
        }
        other => {
            eprintln!("usage: golden [gen|hash [FILE]] (got {other:?})");
            std::process::exit(2)
        }
    }
}
