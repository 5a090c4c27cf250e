//! The R¹×R³×S³ EM and GMR checked against identities (issue 6 acceptance):
//! a tiny quaternion spread reproduces the Euclidean tangent-space result, and rotating all
//! data by a fixed rotation rotates the model. Plus determinism and the table's trip to the
//! firmware's decoder.

use host_sim::learning::cubesat::demos::{DemoConfig, generate};
use host_sim::learning::cubesat::{pose_em_options, train_poses, trajectory_table};
use host_sim::learning::dtw::DtwOptions;
use host_sim::learning::em::{EmOptions, Init, fit};
use host_sim::learning::gmr::{self, condition, predict_time};
use host_sim::learning::manifold::{Euclidean, TimePose, pose_of};
use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shared::manifold::s3;

/// Time-pose samples with a rotational spread of ~`rot` radians about `q0`.
fn tiny_spread_data(n: usize, rot: f64, q0: UnitQuaternion<f64>) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut out = Vec::with_capacity(n * 8);
    for i in 0..n {
        let t = i as f64 / (n - 1) as f64;
        let p = Vector3::new(0.4 + 0.1 * t, 0.05 * (3.0 * t).sin(), 0.45 - 0.25 * t * t)
            + Vector3::from_fn(|_, _| 2e-3 * noise.sample(&mut rng));
        let w = Vector3::new((3.0 * t).sin(), (2.0 * t).cos(), t) * rot
            + Vector3::from_fn(|_, _| 0.3 * rot * noise.sample(&mut rng));
        let q = s3::exp_identity(&w) * q0;
        out.push(t);
        out.extend_from_slice(&[p.x, p.y, p.z, q.w, q.i, q.j, q.k]);
    }
    out
}

#[test]
fn tiny_quaternion_spread_agrees_with_the_euclidean_tangent_space() {
    let q0 = UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0);
    let rot = 1e-5;
    let pose_data = tiny_spread_data(3000, rot, q0);
    // The same data as Euclidean 7-vectors [t, p, log_q0(q)].
    let mut euc = Vec::with_capacity(3000 * 7);
    for x in pose_data.chunks_exact(8) {
        let q = pose_of(&x[1..8]).orientation;
        let w = s3::log(&q0, &q);
        euc.extend_from_slice(&[x[0], x[1], x[2], x[3], w.x, w.y, w.z]);
    }
    let opts = EmOptions {
        max_iter: 40,
        tol: 0.0,
        init: Init::TimeBins { coordinate: 0 },
        ..EmOptions::new(5, 1e-16)
    };
    let (gp, _) = fit(&TimePose, &pose_data, &opts, |_, _| {}).unwrap();
    let (ge, _) = fit(&Euclidean { dim: 7 }, &euc, &opts, |_, _| {}).unwrap();
    for k in 0..5 {
        assert!((gp.priors()[k] - ge.priors()[k]).abs() < 1e-9, "prior {k}");
        let mp = &gp.means()[k];
        let me = &ge.means()[k];
        for i in 0..4 {
            assert!((mp[i] - me[i]).abs() < 1e-10, "mean {k} coordinate {i}");
        }
        let w = s3::log(&q0, &pose_of(&mp[1..8]).orientation);
        // The spread is 1e-5 rad: second-order terms are ~1e-10 rad.
        assert!(
            (w - Vector3::new(me[4], me[5], me[6])).norm() < 1e-9,
            "rotation of mean {k}"
        );
        let (cp, ce) = (&gp.covariances()[k], &ge.covariances()[k]);
        // Block by block, relative to each block's size.
        for (r, c) in [((0, 4), (0, 4)), ((4, 3), (4, 3)), ((0, 4), (4, 3))] {
            let a = cp.view((r.0, c.0), (r.1, c.1));
            let b = ce.view((r.0, c.0), (r.1, c.1));
            let d = (a - b).norm() / b.norm();
            assert!(d < 1e-4, "component {k} block {r:?}x{c:?} differs by {d:e}");
        }
    }
    // GMR (eq. 13–14): the on-manifold moment matching agrees with the Euclidean one.
    for &t in &[0.05, 0.3, 0.5, 0.77, 0.95] {
        let g = predict_time(&gp, t).unwrap();
        let (mu, sigma) = condition(&ge, &[0], &[t]).unwrap().moment_matched();
        assert!((g.mean().position - Vector3::new(mu[0], mu[1], mu[2])).norm() < 1e-9);
        let w = s3::log(&q0, &g.mean().orientation);
        assert!(
            (w - Vector3::new(mu[3], mu[4], mu[5])).norm() < 1e-10,
            "t = {t}"
        );
        let c = DMatrix::from_fn(6, 6, |i, j| g.cov()[(i, j)]);
        for (r0, n) in [(0, 3), (3, 3)] {
            let a = c.view((r0, r0), (n, n));
            let b = sigma.view((r0, r0), (n, n));
            let d = (a - b).norm() / b.norm();
            assert!(d < 1e-4, "GMR covariance block {r0} at t = {t}: {d:e}");
        }
    }
}

#[test]
fn rotating_all_data_rotates_the_model() {
    let demos = generate(&DemoConfig {
        count: 12,
        rate_hz: 10.0,
        ..DemoConfig::default()
    })
    .unwrap();
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.5, 0.8).normalize() * 0.7);
    let rm: Matrix3<f64> = r.to_rotation_matrix().into_inner();
    let rotated: Vec<_> = demos
        .iter()
        .map(|d| {
            let mut d = d.clone();
            for p in &mut d.poses {
                p.position = rm * p.position;
                p.orientation = r * p.orientation;
            }
            d
        })
        .collect();
    let opts = EmOptions {
        max_iter: 30,
        tol: 0.0,
        ..pose_em_options(4, 0)
    };
    let (g, _, _) = train_poses(&demos, &opts, &DtwOptions::default(), |_, _| {}).unwrap();
    let (gr, _, _) = train_poses(&rotated, &opts, &DtwOptions::default(), |_, _| {}).unwrap();
    let mut b = DMatrix::identity(7, 7);
    b.view_mut((1, 1), (3, 3)).copy_from(&rm);
    b.view_mut((4, 4), (3, 3)).copy_from(&rm);
    for k in 0..4 {
        assert!((g.priors()[k] - gr.priors()[k]).abs() < 1e-9);
        let (m, mr) = (pose_of(&g.means()[k][1..8]), pose_of(&gr.means()[k][1..8]));
        assert!(
            (rm * m.position - mr.position).norm() < 1e-9,
            "position of mean {k}"
        );
        assert!(s3::log(&(r * m.orientation), &mr.orientation).norm() < 1e-9);
        let want = &b * &g.covariances()[k] * b.transpose();
        let d = (&gr.covariances()[k] - &want).norm() / want.norm();
        assert!(d < 1e-7, "covariance {k} differs by {d:e}");
    }
    // …and so does the GMR table.
    let (t, tr) = (
        gmr::trajectory_table(&g, 16).unwrap(),
        gmr::trajectory_table(&gr, 16).unwrap(),
    );
    for (a, b) in t.iter().zip(&tr) {
        let (pa, pb) = (gmr::sample_pose(a).unwrap(), gmr::sample_pose(b).unwrap());
        assert!((rm * pa.position - pb.position).norm() < 1e-5);
        assert!(s3::log(&(r * pa.orientation), &pb.orientation).norm() < 1e-5);
    }
}

#[test]
fn em_is_deterministic_for_any_thread_count() {
    let data = tiny_spread_data(5000, 0.05, UnitQuaternion::identity());
    let opts = EmOptions {
        max_iter: 15,
        tol: 0.0,
        init: Init::KMeans,
        seed: 3,
        ..EmOptions::new(4, 1e-8)
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| fit(&TimePose, &data, &opts, |_, _| {}).unwrap())
    };
    let (a, ra) = run(1);
    let (b, rb) = run(3);
    assert_eq!(a, b, "bit-identical model");
    assert_eq!(ra, rb, "bit-identical history");
    let other = EmOptions {
        seed: 4,
        ..opts.clone()
    };
    let (c, _) = fit(&TimePose, &data, &other, |_, _| {}).unwrap();
    // A different seed draws different k-means++ centres (and usually a different optimum);
    // at least the run must still be valid.
    assert_eq!(c.len(), 4);
}

#[test]
fn cubesat_table_reaches_the_firmware_decoder() {
    use shared::wire::messages::{Message, TableKind};
    use shared::wire::table::{
        TRAJECTORY_TABLE_MAX_LEN, TableReceiver, TrajectoryTable, decode_table, upload,
    };

    let t0 = std::time::Instant::now();
    let table = trajectory_table(7, 64).unwrap();
    eprintln!(
        "trajectory_table(7, 64): {:.2} s (test profile)",
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(
        table,
        trajectory_table(7, 64).unwrap(),
        "seeded and deterministic"
    );
    assert_eq!(table.len(), 64);
    assert_eq!(table[0].t, 0.0);
    assert_eq!(table[63].t, 1.0);
    assert!(table.windows(2).all(|w| w[1].t > w[0].t));
    // Ends in the hand-over region above connector E (the demonstrations' end, see
    // `learning::cubesat::demos`), with a covariance there far above a close-range detection's;
    // starts near the start pose.
    let e = host_sim::scenario::cubesat::connector('E')
        .unwrap()
        .contact();
    let last = gmr::sample_pose(&table[63]).unwrap();
    let (lo, hi) = host_sim::learning::cubesat::demos::HANDOVER_HEIGHT;
    let height = last.position.z - e.position.z;
    assert!((lo..hi).contains(&height), "ends above E: {height}");
    assert!(
        (last.position - e.position).xy().norm() < 2e-3,
        "ends above E: {}",
        last.position - e.position
    );
    assert!(e.log(&last).fixed_rows::<3>(3).norm() < 2f64.to_radians());
    let lateral_var = table[63].cov_upper[0].min(table[63].cov_upper[6]);
    assert!(
        lateral_var > 4e-6,
        "lateral variance at the end {lateral_var} m²: the trajectory must yield to vision"
    );
    let start = host_sim::scenario::cubesat::start_pose();
    let first = gmr::sample_pose(&table[0]).unwrap();
    assert!(
        (first.position - start.position).norm() < 0.03,
        "starts near the start pose"
    );
    // Every sample is a valid f32 Gaussian for the firmware.
    for s in &table {
        let pose = shared::Pose::<f32>::from_array(s.mean).unwrap();
        let c = shared::wire::cov::unpack6::<f32>(&s.cov_upper);
        shared::Gaussian::new(pose, c).expect("SPD in f32");
    }
    // The protocol's versioned, CRC-checked upload into the controller's receiver.
    let bytes = gmr::encode(&table).unwrap();
    assert_eq!(bytes.len(), 1 + 64 * 116);
    let mut rx = TableReceiver::<TRAJECTORY_TABLE_MAX_LEN>::new();
    let mut got = None;
    for m in upload(TableKind::Trajectory, 3, &bytes).unwrap() {
        match m {
            Message::TableBegin(b) => rx.begin(&b).unwrap(),
            Message::TableChunk(c) => rx.chunk(&c).unwrap(),
            Message::TableCommit(c) => {
                let (ack, data) = rx.commit(&c).unwrap();
                assert_eq!(ack.version, 3);
                let mut out: TrajectoryTable = heapless::Vec::new();
                decode_table(data, &mut out).unwrap();
                got = Some(out.to_vec());
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(got.unwrap(), table);
    assert_eq!(gmr::decode(&bytes).unwrap(), table);
}
