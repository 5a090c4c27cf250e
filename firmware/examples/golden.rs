//! The golden scenario's generator and host replayer.
//!
//! ```sh
//! cargo run -p firmware --example golden -- gen    # rewrites firmware/golden/{inputs.bin,expected.txt}
//! cargo run -p firmware --example golden -- hash   # replays the committed blob, prints ticks= hash=
//! ```
//!
//! The scenario (blob format 3, `firmware/src/golden.rs`) is three segments at 1 kHz, each on
//! the state of a new controller with its own configuration, trajectory table and guides:
//!
//! **(a) Teleoperation, seed 000 (400 ticks)**, written to exercise every path of seed 000's
//! tick once: start in the safe state with one arm silent, join, ramp in; camera frames of six
//! experts at 30 Hz around the moving end effector (one of them with the other quaternion
//! sign), a removal, an invalid (not SPD) expert, a gap without frames so the experts fade, a
//! clear followed by a frame of twelve; a non-finite joint state (rejected), a dropout of the
//! remote arm long enough for the watchdog (safe state, recovery ramp); and a burst of large
//! coupling offsets that saturates the wrenches, clamps torques and hits the rate limit.
//! The trajectory table has 32 samples along a path the end effector passes, turning by
//! 0.5 rad on the way. No guides.
//!
//! **(b) Teleoperation with the library of guides, hard weighting (500 ticks)**: the
//! trajectory fixture and seed 001's guides (eq. (6)–(7), (20)–(21)). Four guides at the
//! start, in slots 0, 1, 2 and 5: a rail of all 64 samples (`GUIDE_CAPACITY`) 3 mm beside the
//! path the end effector travels (it moves along it: phase dynamics), a parallel one 12 mm
//! off (the responsibilities share between the two), a straight rail crossing the path and a
//! short one 15 cm away; all fade in. Slot 1 is removed at tick 150 (its fade-out is hashed
//! until the slot frees), slot 2 is replaced by another crossing rail at tick 260 (a
//! replacement keeps its presence, the phase is projected anew), a new guide goes into slot 1
//! at tick 300 (fade-in), and the remote arm drops out at ticks 330–343 (the library's gain
//! fades, the phases freeze, the watchdog's safe state, then the re-projection of every
//! guide on recovery).
//!
//! **(c) Co-manipulation, soft weighting (400 ticks)**: `Config::comanipulation` with the
//! guides alone (seed 001 §2, §7: no input device, the guides' force is the remote arm's only
//! wrench, eq. (22)–(23)). Three guides at the start (slots 0, 3, 6: a rail 2 mm beside the
//! path, one 8 mm above a part of it, a straight one far off, whose soft weight vanishes); an
//! input-device state arrives at ticks 100–119 and must be ignored; slot 0 is removed at tick
//! 200 and uploaded again at tick 320; the remote arm drops out at ticks 350–363 (watchdog,
//! safe state, recovery).
//!
//! Every tick of every segment is hashed. Regenerate only when the inputs or the
//! controller's numerics are meant to change; the hash in `expected.txt` is what the host
//! test and the Cortex-M image check against.

use std::path::PathBuf;

use firmware::golden::{
    self, FORMAT, GuideUpload, Header, MAGIC, MAX_VISION_PER_RECORD, SegmentHeader, TickRecord,
};
use firmware::{Config, JointState, VisionInput};
use firmware::{FixtureEnable, GuideWeighting};
use nalgebra::{Matrix6, UnitQuaternion, Vector3};
use shared::Pose;
use shared::kinematics::ArmModel;
use shared::wire::cov::{pack3, pack6};
use shared::wire::table::{GuideSample, TrajectorySample};

const TICKS: u32 = 400;

fn joints(k: u32) -> [f32; 7] {
    joints_at(k as f32 * 1e-3)
}

/// The remote arm's joints at time `t` (s).
fn joints_at(t: f32) -> [f32; 7] {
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

fn segment_a() -> Segment {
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
        .collect::<Vec<_>>();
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
        assert!(vision.len() <= MAX_VISION_PER_RECORD);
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
        ticks.push(Tick {
            now_us: u64::from(k) * 1000,
            remote,
            input,
            vision,
            ..Tick::default()
        });
    }
    Segment {
        config: cfg,
        table,
        guides: Vec::new(),
        ticks,
    }
}

/// A guide upload of the generator: slot and samples.
type Upload = (u8, Vec<GuideSample>);

/// One tick of a segment (expanded: the blob stores the counts).
#[derive(Default)]
struct Tick {
    now_us: u64,
    remote: Option<JointState>,
    input: Option<JointState>,
    vision: Vec<VisionInput>,
    uploads: Vec<Upload>,
    remove_guides: u8,
}

/// One segment of the scenario.
struct Segment {
    config: Config,
    table: Vec<TrajectorySample>,
    guides: Vec<Upload>,
    ticks: Vec<Tick>,
}

/// An isotropic 3×3 covariance `(sd)²·I` as the wire's upper triangle.
fn cov3(sd: f32) -> [f32; 6] {
    pack3(&(nalgebra::Matrix3::identity() * (sd * sd)))
}

/// A rail along the path the remote end effector travels from `t0` to `t1` (s, at
/// `joints_at(t + t_shift)`), shifted by `offset`: `n` samples, derivatives by central
/// differences, the standard deviation growing from `sd` to `1.5 sd` along the rail.
fn path_rail(
    model: &ArmModel<f32>,
    t0: f32,
    t1: f32,
    offset: Vector3<f32>,
    n: usize,
    sd: f32,
) -> Vec<GuideSample> {
    let at = |s: f32| model.fk(&joints_at(t0 + (t1 - t0) * s)).position + offset;
    let h = 1e-3;
    (0..n)
        .map(|i| {
            let s = i as f32 / (n - 1) as f32;
            let m = at(s);
            let d = (at(s + h) - at(s - h)) / (2.0 * h);
            GuideSample {
                s,
                mean: [m.x, m.y, m.z],
                dmean: [d.x, d.y, d.z],
                cov_upper: cov3(sd * (1.0 + 0.5 * s)),
            }
        })
        .collect()
}

/// A straight rail from `a` to `b`, `n` samples, constant standard deviation `sd`.
fn line_rail(a: Vector3<f32>, b: Vector3<f32>, n: usize, sd: f32) -> Vec<GuideSample> {
    (0..n)
        .map(|i| {
            let s = i as f32 / (n - 1) as f32;
            let m = a + (b - a) * s;
            let d = b - a;
            GuideSample {
                s,
                mean: [m.x, m.y, m.z],
                dmean: [d.x, d.y, d.z],
                cov_upper: cov3(sd),
            }
        })
        .collect()
}

fn segment_b() -> Segment {
    let model = ArmModel::<f32>::lwr4();
    let (a0, table) = {
        let a = segment_a();
        (a.config, a.table)
    };
    let config = Config {
        enable: FixtureEnable {
            vision: false,
            trajectory: true,
            guides: true,
        },
        guide_weighting: GuideWeighting::Hard,
        guide_k: 3000.0,
        guide_b: 150.0,
        guide_fade: 0.05,
        recover_ramp: 0.05,
        x_targ: a0.x_targ,
        ..Config::default()
    };
    const N: u32 = 500;
    let end = N as f32 * 1e-3;
    let mid = model.fk(&joints(250)).position;
    let cross = Vector3::new(0.0, 0.05, 0.05);
    let guides = vec![
        (
            0,
            path_rail(&model, 0.0, end, Vector3::new(0.0, 0.003, 0.0), 64, 0.006),
        ),
        (
            1,
            path_rail(
                &model,
                0.0,
                end,
                Vector3::new(0.0, -0.012, 0.004),
                32,
                0.008,
            ),
        ),
        (2, line_rail(mid - cross, mid + cross, 16, 0.01)),
        (
            5,
            line_rail(
                mid + Vector3::new(0.15, 0.0, 0.0),
                mid + Vector3::new(0.15, 0.05, 0.0),
                8,
                0.01,
            ),
        ),
    ];
    let cross2 = Vector3::new(0.04, -0.04, 0.03);
    let ticks = (0..N)
        .map(|k| {
            let mut t = Tick {
                now_us: u64::from(k) * 1000,
                remote: Some(state(k, 0.0)),
                input: Some(state(k, 0.005)),
                ..Tick::default()
            };
            match k {
                150 => t.remove_guides = 1 << 1,
                260 => t
                    .uploads
                    .push((2, line_rail(mid - cross2, mid + cross2, 12, 0.008))),
                300 => t.uploads.push((
                    1,
                    path_rail(
                        &model,
                        0.25,
                        end,
                        Vector3::new(0.005, 0.0, -0.003),
                        24,
                        0.005,
                    ),
                )),
                330..344 => t.remote = None,
                _ => {}
            }
            t
        })
        .collect();
    Segment {
        config,
        table,
        guides,
        ticks,
    }
}

fn segment_c() -> Segment {
    let model = ArmModel::<f32>::lwr4();
    let config = Config {
        enable: FixtureEnable::GUIDES,
        comanipulation: true,
        guide_weighting: GuideWeighting::Soft,
        guide_k: 5000.0,
        guide_b: 200.0,
        guide_fade: 0.03,
        recover_ramp: 0.05,
        ..Config::default()
    };
    const N: u32 = 400;
    // The operator pushes the arm along a later part of the same motion.
    const SHIFT: u32 = 700;
    let (t0, t1) = (SHIFT as f32 * 1e-3, (SHIFT + N) as f32 * 1e-3);
    let far = model.fk(&joints(SHIFT)).position + Vector3::new(-0.1, 0.1, 0.1);
    let beside = || path_rail(&model, t0, t1, Vector3::new(0.002, 0.0, 0.0), 40, 0.004);
    let guides = vec![
        (0, beside()),
        (
            3,
            path_rail(
                &model,
                t0 + 0.1,
                t0 + 0.3,
                Vector3::new(0.0, 0.0, 0.008),
                20,
                0.004,
            ),
        ),
        (
            6,
            line_rail(far, far + Vector3::new(0.0, 0.0, 0.1), 10, 0.005),
        ),
    ];
    let ticks = (0..N)
        .map(|k| {
            let mut t = Tick {
                now_us: u64::from(k) * 1000,
                remote: Some(state(k + SHIFT, 0.0)),
                // Co-manipulation ignores the input channel: a state arriving anyway.
                input: (100..120).contains(&k).then(|| state(k + SHIFT, 0.01)),
                ..Tick::default()
            };
            match k {
                200 => t.remove_guides = 1 << 0,
                320 => t.uploads.push((0, beside())),
                350..364 => t.remote = None,
                _ => {}
            }
            t
        })
        .collect();
    Segment {
        config,
        table: Vec::new(),
        guides,
        ticks,
    }
}

fn generate() -> Vec<Segment> {
    vec![segment_a(), segment_b(), segment_c()]
}

fn encode(segments: &[Segment]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = vec![0u8; 4096];
    // Every item on its own, as the replay decodes them.
    macro_rules! item {
        ($v:expr) => {
            out.extend_from_slice(postcard::to_slice(&$v, &mut buf).expect("item fits"))
        };
    }
    let count = |n: usize| u32::try_from(n).expect("count fits u32");
    item!(Header {
        magic: MAGIC,
        format: FORMAT,
        segments: count(segments.len()),
    });
    let upload = |(slot, samples): &Upload| {
        (
            GuideUpload {
                slot: *slot,
                version: 1,
                samples: count(samples.len()),
            },
            samples.clone(),
        )
    };
    for seg in segments {
        item!(SegmentHeader {
            config: seg.config,
            table_rows: count(seg.table.len()),
            guides: count(seg.guides.len()),
            ticks: count(seg.ticks.len()),
        });
        for row in &seg.table {
            item!(*row);
        }
        for g in &seg.guides {
            let (head, samples) = upload(g);
            item!(head);
            for x in samples {
                item!(x);
            }
        }
        for t in &seg.ticks {
            assert!(t.vision.len() <= MAX_VISION_PER_RECORD);
            item!(TickRecord {
                now_us: t.now_us,
                remote: t.remote,
                input: t.input,
                vision: count(t.vision.len()),
                guides: count(t.uploads.len()),
                remove_guides: t.remove_guides,
            });
            for v in &t.vision {
                item!(*v);
            }
            for g in &t.uploads {
                let (head, samples) = upload(g);
                item!(head);
                for x in samples {
                    item!(x);
                }
            }
        }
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
            let segments = generate();
            let blob = encode(&segments);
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
                "{} segments={} bytes={} flags_seen={:#x} running_ticks={}",
                line(&s),
                s.segments,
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
