//! Writes the seed corpora `fuzz/corpus/<target>/seed-*`: a handful of small valid inputs
//! per target, so every run starts from inputs that reach deep into the code (a committed
//! configuration, an acknowledged upload, a detection on a rendered image) instead of
//! searching for them from nothing.
//!
//! ```sh
//! cd fuzz && cargo run --example gen_corpus          # rewrites corpus/*/seed-* (not frame_decoder)
//! ```
//!
//! The structured targets' seeds are typed values of their input types (`shared_fuzz::inputs`)
//! written in `arbitrary`'s byte format (`shared_fuzz::seed`) and checked to decode back to the
//! same value. `frame_decoder`'s seeds come from the wire tests
//! (`cargo test -p shared --test wire write_fuzz_corpus -- --ignored`) and are left alone.
//! Deterministic: the same files on every run.

use std::fs;
use std::path::{Path, PathBuf};

use host_sim::fuzzing::{ModelFile, guide_file_json, index_json, parse_camera, parse_guide_file};
use host_sim::perception::camera::DEFAULT_CAMERA_TOML;
use host_sim::perception::{RenderSettings, render};
use image::ImageEncoder;
use rand::SeedableRng;
use serde::Serialize;
use shared::frame::Frame;
use shared::wire::messages::TableKind;
use shared_fuzz::common::{F, Kind, config_bytes};
use shared_fuzz::inputs::{guide_table as gt, node as nd, table_receiver as tr};
use shared_fuzz::seed;

fn dir(target: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    fs::create_dir_all(&d).expect("corpus folder");
    // Only the generator's own files are replaced; inputs added by hand stay.
    for e in fs::read_dir(&d).expect("corpus folder") {
        let p = e.expect("entry").path();
        if p.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("seed-"))
        {
            fs::remove_file(p).expect("remove old seed");
        }
    }
    d
}

fn write(d: &Path, name: &str, bytes: &[u8]) {
    fs::write(d.join(format!("seed-{name}")), bytes).expect("write seed");
}

/// A typed seed: written in arbitrary's format and checked to decode to itself.
fn typed<T>(d: &Path, name: &str, value: &T, enums: &[(&'static str, u32)])
where
    T: Serialize + for<'a> arbitrary::Arbitrary<'a> + std::fmt::Debug,
{
    let bytes = seed::to_bytes(value, enums).expect("seed serialises");
    seed::check(value, &bytes);
    write(d, name, &bytes);
}

/// `sel` followed by `bytes` (the selector of the multiplexed targets).
fn sel(s: u8, bytes: &[u8]) -> Vec<u8> {
    let mut v = vec![s];
    v.extend_from_slice(bytes);
    v
}

fn kind(k: TableKind) -> Kind {
    match k {
        TableKind::Trajectory => Kind { sel: 0, guide: 0 },
        TableKind::Guide(i) => Kind { sel: 1, guide: i },
        TableKind::Config => Kind { sel: 2, guide: 0 },
    }
}

fn table_receiver() {
    use tr::{Announce, Bytes, Input, Op, Payload, Seq};
    let d = dir("table_receiver");
    let e = tr::ENUMS;
    let cfg = kind(TableKind::Config);
    typed(
        &d,
        "config-upload",
        &Input {
            payload: Payload::Config(vec![]),
            ops: vec![Op::Upload {
                kind: cfg,
                version: 1,
                config: true,
            }],
        },
        e,
    );
    let mut ops = vec![Op::Begin {
        kind: cfg,
        version: 2,
        len: Announce::Payload,
        crc: Announce::Payload,
    }];
    for _ in 0..7 {
        ops.push(Op::Chunk {
            version: None,
            seq: Seq::Next,
            bytes: Bytes::NextSlice,
        });
        // Every chunk arrives twice (a retransmission after a lost ack).
        ops.push(Op::Chunk {
            version: None,
            seq: Seq::Prev,
            bytes: Bytes::Slice(0),
        });
    }
    ops.push(Op::CommitConfig { version: None });
    typed(
        &d,
        "config-by-chunk",
        &Input {
            payload: Payload::Config(vec![]),
            ops,
        },
        e,
    );
    let raw: Vec<u8> = (0..130u8).collect();
    typed(
        &d,
        "trajectory-twice",
        &Input {
            payload: Payload::Raw(raw.clone()),
            ops: vec![
                Op::Upload {
                    kind: kind(TableKind::Trajectory),
                    version: 3,
                    config: false,
                },
                Op::Upload {
                    kind: kind(TableKind::Guide(2)),
                    version: 3,
                    config: false,
                },
                Op::Commit { version: Some(3) },
            ],
        },
        e,
    );
    typed(
        &d,
        "nacks",
        &Input {
            payload: Payload::Raw(raw),
            ops: vec![
                Op::Begin {
                    kind: kind(TableKind::Guide(9)),
                    version: 4,
                    len: Announce::Payload,
                    crc: Announce::Payload,
                },
                Op::Begin {
                    kind: cfg,
                    version: 5,
                    len: Announce::Raw(9000),
                    crc: Announce::Payload,
                },
                Op::Begin {
                    kind: kind(TableKind::Trajectory),
                    version: 6,
                    len: Announce::Payload,
                    crc: Announce::Raw(0xDEAD_BEEF),
                },
                Op::Chunk {
                    version: None,
                    seq: Seq::Next,
                    bytes: Bytes::NextSlice,
                },
                Op::Chunk {
                    version: Some(7),
                    seq: Seq::Next,
                    bytes: Bytes::NextSlice,
                },
                Op::Chunk {
                    version: None,
                    seq: Seq::Raw(5),
                    bytes: Bytes::Raw(vec![1, 2, 3]),
                },
                Op::Commit { version: Some(6) },
                Op::Abort,
            ],
        },
        e,
    );
    // The input that found the retransmission defect (an empty chunk at the previous
    // sequence number was ignored instead of nacked OutOfOrder).
    typed(
        &d,
        "regress-empty-retransmission",
        &Input {
            payload: Payload::Raw((0..60u8).collect()),
            ops: vec![
                Op::Begin {
                    kind: kind(TableKind::Trajectory),
                    version: 2,
                    len: Announce::Payload,
                    crc: Announce::Payload,
                },
                Op::Chunk {
                    version: None,
                    seq: Seq::Next,
                    bytes: Bytes::NextSlice,
                },
                Op::Chunk {
                    version: None,
                    seq: Seq::Prev,
                    bytes: Bytes::Raw(vec![]),
                },
            ],
        },
        e,
    );
    typed(
        &d,
        "config-invalid",
        &Input {
            payload: Payload::Config(vec![(0, 0xFF), (3, 0xFF)]),
            ops: vec![Op::Upload {
                kind: cfg,
                version: 8,
                config: true,
            }],
        },
        e,
    );
}

fn table_decode() {
    let d = dir("table_decode");
    let traj = nd::encode_samples(&nd::trajectory_samples(0.0));
    write(&d, "trajectory", &sel(0, &traj));
    write(
        &d,
        "guide",
        &sel(1, &nd::encode_samples(&nd::guide_samples(0.0))),
    );
    write(&d, "empty", &sel(1, &[0]));
    for (i, p) in [
        nd::Preset::Vision,
        nd::Preset::Multimodal,
        nd::Preset::Guides,
    ]
    .into_iter()
    .enumerate()
    {
        write(
            &d,
            &format!("config-{i}"),
            &sel(2, &config_bytes(&p.config())),
        );
    }
    let mut cut = traj.clone();
    cut.truncate(200);
    write(&d, "trajectory-cut", &sel(0, &cut));
}

fn f_unit(x: f32) -> F {
    F::Unit((x * 65535.0).round() as u16)
}

fn f_milli(x: f32) -> F {
    F::Milli((x * 1000.0).round() as i16)
}

fn guide_table() {
    use gt::{Cov, Input, Probe, Sample};
    let d = dir("guide_table");
    let e = gt::ENUMS;
    let rail = |n: usize, bend: f32| -> Vec<Sample> {
        (0..n)
            .map(|i| {
                let s = i as f32 / (n - 1) as f32;
                Sample {
                    s: f_unit(s),
                    mean: [f_milli(0.4 + 0.1 * s), f_milli(bend * s * s), f_milli(0.3)],
                    dmean: [f_milli(0.1), f_milli(2.0 * bend * s), f_milli(0.0)],
                    cov: Cov::Diag([1, 2, 3]),
                }
            })
            .collect()
    };
    let probes = vec![
        Probe {
            s: f_unit(0.25),
            x: [f_milli(0.42), f_milli(0.01), f_milli(0.3)],
            j_min: F::Milli(1),
        },
        Probe {
            s: F::Milli(-500),
            x: [f_milli(1.0), f_milli(-1.0), f_milli(0.0)],
            j_min: F::Micro(1000),
        },
    ];
    typed(
        &d,
        "straight",
        &Input {
            version: 1,
            samples: rail(11, 0.0),
            probes: probes.clone(),
        },
        e,
    );
    typed(
        &d,
        "bent",
        &Input {
            version: 2,
            samples: rail(64, 0.05),
            probes,
        },
        e,
    );
    // The kind of table that found the overflow defect: a valid rail with one mean and its
    // derivative near f32's limit.
    let mut huge = rail(4, 0.0);
    huge[1].mean[2] = F::Raw(-1.3e38);
    huge[1].dmean[2] = F::Raw(-1.0e38);
    typed(
        &d,
        "regress-huge-rail",
        &Input {
            version: 4,
            samples: huge,
            probes: vec![Probe {
                s: f_unit(0.25),
                x: [f_milli(0.4), f_milli(0.0), f_milli(0.3)],
                j_min: F::Milli(1),
            }],
        },
        e,
    );
    let mut repeated = rail(5, 0.02);
    repeated.insert(2, rail(5, 0.02).remove(2));
    typed(
        &d,
        "repeated-phase",
        &Input {
            version: 3,
            samples: repeated,
            probes: vec![],
        },
        e,
    );
}

fn node() {
    use nd::{Dt, Expert, Fault, Input, Mean, Msg, Op, Payload, Preset, Setup, State};
    let d = dir("node");
    let e = nd::ENUMS;
    let cycle = |remote: bool, input: bool| Op::Cycle {
        dt: Dt::Period,
        remote: remote.then_some(State::REST),
        input: input.then_some(State::REST),
        camera: vec![],
    };
    let rest = |n: usize| -> Vec<Op> { (0..n).map(|_| cycle(true, true)).collect() };
    let camera = Op::Cycle {
        dt: Dt::Period,
        remote: Some(State::REST),
        input: Some(State::REST),
        camera: vec![Expert {
            id: 3,
            seq: 0,
            mean: Mean::Near([5, -3, 10]),
            cov: nd::Cov::Diag([10, 10, 10, 1000, 1000, 1000]),
        }],
    };
    let moving = Op::Cycle {
        dt: Dt::Period,
        remote: Some(State {
            tick_off: 0,
            q: Some([nd::J::Near(100); 7]),
            dq: Some([nd::J::Near(500); 7]),
            flags: None,
        }),
        input: Some(State::REST),
        camera: vec![],
    };

    let mut ops = rest(3);
    ops.push(Op::Upload {
        kind: kind(TableKind::Config),
        version: 1,
        payload: Payload::Config(Preset::Vision, vec![]),
        faults: vec![],
    });
    ops.extend(rest(3));
    ops.push(camera.clone());
    ops.extend(rest(3));
    typed(
        &d,
        "configure-over-bus",
        &Input {
            setup: Setup::Unconfigured,
            ops,
        },
        e,
    );

    let mut ops = rest(2);
    for _ in 0..5 {
        ops.push(camera.clone());
        ops.push(moving.clone());
    }
    ops.push(Op::Upload {
        kind: kind(TableKind::Trajectory),
        version: 2,
        payload: Payload::Trajectory(5, vec![]),
        faults: vec![Fault::Duplicate(3), Fault::Delay(5, 2)],
    });
    ops.extend(rest(2));
    typed(
        &d,
        "multimodal",
        &Input {
            setup: Setup::Uploaded(Preset::Multimodal),
            ops,
        },
        e,
    );

    let mut ops: Vec<Op> = (0..4).map(|_| cycle(true, false)).collect();
    ops.push(Op::Upload {
        kind: kind(TableKind::Guide(1)),
        version: 1,
        payload: Payload::Guide(3, vec![]),
        faults: vec![],
    });
    ops.extend((0..4).map(|_| cycle(true, false)));
    ops.push(Op::Upload {
        kind: kind(TableKind::Guide(0)),
        version: 2,
        payload: Payload::Empty,
        faults: vec![],
    });
    ops.extend((0..250).map(|_| cycle(true, false)));
    typed(
        &d,
        "guides",
        &Input {
            setup: Setup::Uploaded(Preset::Guides),
            ops,
        },
        e,
    );

    let mut ops = rest(3);
    ops.push(Op::Msg(Msg::Heartbeat {
        node: 3,
        state: 1,
        flags: 0,
        boot: 1,
    }));
    ops.push(moving.clone());
    ops.push(Op::Advance { ms: 400 });
    ops.push(Op::Tick { dt: Dt::Us(900) });
    ops.push(Op::Health(3));
    ops.extend(rest(2));
    ops.push(Op::Health(0));
    ops.push(Op::TxError);
    ops.push(Op::Overrun);
    ops.extend(rest(2));
    ops.push(Op::Shutdown);
    ops.extend(rest(2));
    typed(
        &d,
        "faults-and-shutdown",
        &Input {
            setup: Setup::Compiled(Preset::Vision),
            ops,
        },
        e,
    );

    let mut ops = rest(2);
    ops.push(Op::Msg(Msg::Begin {
        kind: kind(TableKind::Config),
        version: 9,
        total_len: 364,
        crc32: 0,
    }));
    ops.push(Op::Msg(Msg::Chunk {
        version: 9,
        seq: 0,
        bytes: vec![0; 56],
    }));
    ops.push(Op::Msg(Msg::Commit { version: 9 }));
    ops.push(Op::Msg(Msg::Sync {
        tick_off: -5,
        time_off: 0,
    }));
    ops.push(Op::Msg(Msg::Joint {
        input: false,
        state: State {
            tick_off: 1,
            q: None,
            dq: None,
            flags: Some(0x08),
        },
    }));
    ops.push(Op::Frame {
        id: 0x030,
        fd: true,
        brs: true,
        data: vec![0; 64],
    });
    ops.push(Op::Upload {
        kind: kind(TableKind::Config),
        version: 10,
        payload: Payload::Config(Preset::NoFixture, vec![(40, 0x7F)]),
        faults: vec![Fault::Drop(2)],
    });
    ops.extend(rest(3));
    typed(
        &d,
        "malformed",
        &Input {
            setup: Setup::Uploaded(Preset::NoFixture),
            ops,
        },
        e,
    );
}

fn candump() {
    let d = dir("candump");
    write(&d, "classic", b"(1700000000.123456) vcan0 123#DEADBEEF\n");
    write(&d, "extended", b"(1700000000.123457) vcan0 12345678#01 R\n");
    write(
        &d,
        "fd",
        b"(1700000000.123458) vf 020##3000102030405060708090A0B0C0D0E0F10111213\n",
    );
    write(
        &d,
        "log",
        b"(1.000001) vcan0 010##1000102030405060708090A0B0C0D0E0F\n\n(1.000002) vcan0 7FF#\n(2.5) can1 100#11.22.33 T\n",
    );
    write(&d, "rtr", b"(0.000000) vcan0 123#R\n");
}

fn userspace_datagram() {
    use shared_host::userspace::{WireHeader, encode};
    let d = dir("userspace_datagram");
    let h = WireHeader {
        sender: 7,
        seq: 42,
        sent_at_ns: 1_700_000_000_000_000_000,
    };
    let frames = [
        Frame::classic(0x123, &[1, 2, 3]).expect("frame"),
        Frame::fd(0x030, &[0xAA; 64]).expect("frame"),
        Frame::new(0x1234_5678, true, true, false, &[5; 12]).expect("frame"),
    ];
    for (i, f) in frames.iter().enumerate() {
        write(&d, &format!("{i}"), &encode(f, &h));
    }
}

fn sim_csv() {
    let d = dir("sim_csv");
    let mut demo = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for i in 0..6 {
        let t = i as f64 * 0.1;
        demo += &format!("{t},{},{},0.3,0.0,1.0,0.0,0.0\n", 0.4 + 0.01 * t, -0.02 * t);
    }
    write(&d, "pose", &sel(0, demo.as_bytes()));
    write(
        &d,
        "pose-spaces",
        &sel(
            0,
            b"t, x, y, z, qw, qx, qy, qz\n0, 1, 2, 3, 0.70710678, 0.70710678, 0, 0\n",
        ),
    );
    write(&d, "numeric", &sel(1, b"a,b,c\n1,2,3\n4.5,-6e-3,7\n"));
    write(
        &d,
        "path",
        &sel(
            2,
            b"t,x,y,z\n0,0.1,0.2,0.3\n0.5,0.15,0.2,0.3\n1.2,0.2,0.25,0.3\n",
        ),
    );
    write(
        &d,
        "path-no-t",
        &sel(2, b"x,y,z,qw\n0,0,0,1\n1,0,0,1\n2,1,0,1\n"),
    );
}

fn sim_json() {
    let d = dir("sim_json");
    let model = r#"{"format":"host-sim-gmm/1","manifold":{"kind":"euclidean","columns":["a","b"]},
"components":2,"priors":[0.4,0.6],"means":[[0.0,1.0],[2.0,3.0]],
"covariances":[[[1.0,0.1],[0.1,2.0]],[[0.5,0.0],[0.0,0.5]]],"log_likelihood":[-3.0,-2.5],
"iterations":2,"converged":true,"samples":100,
"training":{"reg_covar":1e-6,"tol":1e-4,"max_iter":100,"init":"kmeans","seed":0,"demos":1,"seconds":0.01}}"#;
    let m = ModelFile::parse(model, Path::new("model.json")).expect("seed model parses");
    m.to_gmm().expect("seed model validates");
    write(&d, "model", &sel(0, m.to_json().expect("json").as_bytes()));
    let guide = r#"{"format":1,"name":"guide-1","versions":[{"version":0,"note":"created","samples":50,
"priors":[1.0],"means":[[0.4,0.0,0.3,0.5]],
"covariances":[[0.01,0,0,0.001, 0,0.01,0,0, 0,0,0.01,0, 0.001,0,0,0.08]]}]}"#;
    let g =
        parse_guide_file(guide, Path::new("lib/guide-1.guide.json")).expect("seed guide parses");
    write(
        &d,
        "guide-file",
        &sel(1, guide_file_json(&g).expect("json").as_bytes()),
    );
    let idx = index_json(vec!["guide-1".into(), "brown_2".into()]).expect("json");
    write(&d, "index", &sel(2, idx.as_bytes()));
    let det = r#"{"frames": [{"t_s": 0.0, "experts": [
    {"id": 6, "mean": [0.52, -0.015, 0.206, 0.0, 1.0, 0.0, 0.0],
     "cov_diag": [1e-7, 1e-7, 1e-6, 1e-4, 1e-4, 1e-4]}]},
  {"t_s": 0.5, "experts": [{"id": 2, "mean": [0.5,0,0.2,0,1,0,0],
     "cov": [[1e-6,0,0,0,0,0],[0,1e-6,0,0,0,0],[0,0,1e-6,0,0,0],[0,0,0,1e-4,0,0],[0,0,0,0,1e-4,0],[0,0,0,0,0,1e-4]]}]}]}"#;
    write(&d, "detections", &sel(3, det.as_bytes()));
    let samples = nd::trajectory_samples(0.0);
    let json = serde_json::to_string(&samples[..4]).expect("json");
    write(&d, "table-json", &sel(4, json.as_bytes()));
    write(&d, "table-bin", &sel(5, &nd::encode_samples(&samples[..4])));
    let timing = shared_host::timing::TimingReport {
        mode: "lockstep".into(),
        bus: "userspace:vf".into(),
        rate_hz: 1000.0,
        ticks: 1000,
        duration_s: 1.0,
        exit_reason: "ticks".into(),
        realtime: None,
        compute_us: Default::default(),
        wake_latency_us: None,
        deadline_misses: 0,
        frames_rx: 3000,
        frames_tx: 2200,
        tx_errors: 0,
        frame_errors: 0,
        wire: Default::default(),
        node: Default::default(),
        controller: Default::default(),
        injected: None,
    };
    let json = serde_json::to_string_pretty(&timing).expect("json");
    write(&d, "timing", &sel(6, json.as_bytes()));
}

fn sim_camera_toml() {
    let d = dir("sim_camera_toml");
    parse_camera(DEFAULT_CAMERA_TOML).expect("the shipped camera parses");
    write(&d, "default", DEFAULT_CAMERA_TOML.as_bytes());
    write(
        &d,
        "intrinsics-only",
        b"width = 160\nheight = 120\nfx = 150.0\nfy = 150.0\ncx = 79.5\ncy = 59.5\n",
    );
}

fn png(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            img.as_bytes(),
            img.width(),
            img.height(),
            img.color().into(),
        )
        .expect("png");
    out
}

fn sim_png() {
    let d = dir("sim_png");
    // The camera rendering the CubeSat board at 160 x 120 above connector F.
    let mut cam = host_sim::fuzzing::Camera::default();
    cam.intrinsics.width = 160;
    cam.intrinsics.height = 120;
    cam.intrinsics.fx = 150.0;
    cam.intrinsics.fy = 150.0;
    cam.intrinsics.cx = 79.5;
    cam.intrinsics.cy = 59.5;
    // The view of docs/perception.md's example (`--ee-pose "0.52 0 0.306 0 1 0 0"`).
    let x_ee = shared::Pose::from_array([0.52, 0.0, 0.306, 0.0, 1.0, 0.0, 0.0]).expect("pose");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (gray, _) = render(&cam, &RenderSettings::default(), &x_ee, 0.0, &mut rng);
    let dets = host_sim::perception::detect(
        &gray,
        &cam,
        &x_ee,
        &host_sim::perception::DetectorConfig::default(),
    )
    .expect("detect");
    println!("sim_png: the rendered seed holds {} detections", dets.len());
    write(
        &d,
        "render",
        &png(&image::DynamicImage::ImageLuma8(gray.clone())),
    );
    let rgb = image::DynamicImage::ImageLuma8(gray).to_rgb8();
    let small = image::imageops::thumbnail(&rgb, 40, 30);
    write(&d, "rgb", &png(&image::DynamicImage::ImageRgb8(small)));
    let mut g16 = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(8, 6);
    for (x, y, p) in g16.enumerate_pixels_mut() {
        p.0[0] = (x * 8000 + y * 500) as u16;
    }
    write(&d, "gray16", &png(&image::DynamicImage::ImageLuma16(g16)));
}

fn main() {
    table_receiver();
    table_decode();
    guide_table();
    node();
    candump();
    userspace_datagram();
    sim_csv();
    sim_json();
    sim_camera_toml();
    sim_png();
    println!("seeds written under {}/corpus", env!("CARGO_MANIFEST_DIR"));
}
