//! Tests of the simulated operator.

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Runs `op` on a handle that is also the remote TCP (identity registration) for `ticks`
/// of 1 ms: a quasi-static 2 kg-ish handle with light damping, pushed by the hand and by
/// `field(op, handle, twist)` (a force, N), stopped at connector F's top like a jam would
/// (kinematic floor 1 mm below the contact).
fn drive(
    op: &mut Operator,
    handle: &mut Pose<f64>,
    ticks: usize,
    rng: &mut ChaCha8Rng,
    mut field: impl FnMut(&Operator, &Pose<f64>, &Vector6<f64>) -> Vector3<f64>,
) {
    let dt = 1e-3;
    let floor = cubesat::connector('F').unwrap().contact().position.z - 1e-3;
    let mut v = Vector6::zeros();
    let mut guidance = Vector3::zeros();
    for k in 0..ticks {
        let o = Observation {
            t: k as f64 * dt,
            remote: *handle,
            handle: *handle,
            handle_twist: v,
            inserted: false,
            guidance,
        };
        let mut load = op.step(&o, dt, rng);
        let f = field(op, handle, &v);
        guidance = f;
        load[0] += f.x;
        load[1] += f.y;
        load[2] += f.z;
        v += (load - v * 10.0) * (dt / 2.0);
        *handle = handle.exp(&(v * dt));
        handle.position.z = handle.position.z.max(floor);
    }
}

#[test]
fn minimum_jerk_profile() {
    let s = Submovement {
        start: Pose::identity(),
        delta: Tangent::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
        t0: 1.0,
        duration: 2.0,
    };
    let (p0, v0) = s.at(1.0);
    let (pm, vm) = s.at(2.0);
    let (p1, v1) = s.at(3.0);
    assert!(p0.position.x.abs() < 1e-15 && v0.norm() < 1e-15);
    assert!((pm.position.x - 0.05).abs() < 1e-12);
    // Peak speed of a minimum-jerk reach: 1.875 D / T.
    assert!((vm[0] - 1.875 * 0.1 / 2.0).abs() < 1e-12);
    assert!((p1.position.x - 0.1).abs() < 1e-12 && v1.norm() < 1e-15);
}

/// A kinematic stand-in for the whole teleoperation loop: the handle follows the hand
/// wrench through a unit-mass damper and the remote equals the handle. Checks that the
/// operator reaches, switches target and descends onto F.
#[test]
fn operator_reaches_switches_and_descends() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let p = OperatorParams {
        p_follow_trajectory: 1.0,
        ..OperatorParams::default()
    };
    let f = cubesat::connector('F').unwrap();
    let e = cubesat::connector('E').unwrap();
    let mut handle = cubesat::start_pose();
    let mut op = Operator::new(p, Pose::identity(), f, Some(e), handle, &mut rng);
    assert_eq!(op.heading(), 'E');
    let mut min_z = f64::INFINITY;
    let mut max_speed: f64 = 0.0;
    drive(&mut op, &mut handle, 30_000, &mut rng, |_, h, v| {
        min_z = min_z.min(h.position.z);
        max_speed = max_speed.max(v.fixed_rows::<3>(0).norm());
        Vector3::zeros()
    });
    assert_eq!(op.heading(), 'F', "changed their mind");
    assert!(op.events().iter().any(|e| matches!(
        e.what,
        EventKind::Phase {
            phase: Phase::Descend
        }
    )));
    let lat = (handle.position.xy() - f.contact().position.xy()).norm();
    assert!(lat < 3e-3, "ended {lat} m from F laterally");
    assert!(min_z < f.contact().position.z, "pressed on the connector");
    // Human-like speeds: well below 1 m/s, well above a crawl.
    assert!(max_speed > 0.05 && max_speed < 1.0, "{max_speed}");
    // A blocked descent leads to retries (the floor never lets it insert).
    assert!(op.attempts() > 1);
}

/// A guidance force towards a neighbour (the trajectory fixture's pull towards E) is not
/// trusted: the operator keeps correcting towards F and descends there, instead of
/// shrinking their corrections and descending where the pull holds them (the
/// earlier model, which trusted any felt force and yielded only within 4 mm of F,
/// descended 5 mm from F here).
#[test]
fn guidance_towards_a_neighbour_is_fought() {
    let f = cubesat::connector('F').unwrap();
    let e = cubesat::connector('E').unwrap();
    for seed in 0..8 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let p = OperatorParams {
            p_follow_trajectory: 0.0,
            ..OperatorParams::default()
        };
        let mut handle = cubesat::start_pose();
        let mut op = Operator::new(p, Pose::identity(), f, Some(e), handle, &mut rng);
        let mut at_descent = None;
        drive(&mut op, &mut handle, 20_000, &mut rng, |op, h, _| {
            if at_descent.is_none() && op.phase() == Phase::Descend {
                at_descent = Some(h.position);
            }
            // The multimodal field of the seed 1009 trace, laterally: farther than 10 mm
            // from F the trajectory's 6 N pull towards E; within 10 mm F's vision expert,
            // a 600 N/m spring towards F.
            let mut to_f = f.contact().position - h.position;
            to_f.z = 0.0;
            if to_f.norm() > 0.01 {
                let mut to_e = e.contact().position - h.position;
                to_e.z = 0.0;
                to_e.normalize() * 6.0
            } else {
                to_f * 600.0
            }
        });
        let at = at_descent.expect("descended");
        let lat = (at.xy() - f.contact().position.xy()).norm();
        assert!(lat < 4e-3, "seed {seed}: descended {lat} m from F");
    }
}

#[test]
fn tremor_is_in_band_and_small() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let op = Operator::new(
        OperatorParams::default(),
        Pose::identity(),
        cubesat::connector('F').unwrap(),
        None,
        cubesat::start_pose(),
        &mut rng,
    );
    for (f, _, a) in op.tremor {
        assert!((8.0..=12.0).contains(&f));
        assert!((a.norm() - 0.1e-3).abs() < 1e-12);
    }
}

#[test]
fn seeded_runs_repeat() {
    let run = |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let h = cubesat::start_pose();
        let mut op = Operator::new(
            OperatorParams::default(),
            Pose::identity(),
            cubesat::connector('F').unwrap(),
            cubesat::connector('E'),
            h,
            &mut rng,
        );
        let mut out = Vec::new();
        for k in 0..500 {
            let o = Observation {
                t: k as f64 * 1e-3,
                remote: h,
                handle: h,
                handle_twist: Vector6::zeros(),
                inserted: false,
                guidance: Vector3::zeros(),
            };
            out.push(op.step(&o, 1e-3, &mut rng));
        }
        out
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11), run(12));
}

/// Common random numbers (`sim::streams`): the operator of seed `s` in two conditions. Both
/// feel no guidance until `t_guided`, after which one of them feels a pull towards F; the
/// guided one's camera draws from its own stream throughout. The hand wrenches are
/// bit-identical until the guidance starts, and the events too; then they differ. An
/// operator told about a trajectory lead they will not follow (`p_follow_trajectory = 0`)
/// is the same operator as one without a lead: the coin is drawn either way.
#[test]
fn same_seed_is_the_same_operator_until_the_guidance_differs() {
    use crate::sim::streams::{self, Stream};
    use rand::RngCore;
    let f = cubesat::connector('F').unwrap();
    let p = OperatorParams {
        p_follow_trajectory: 0.0,
        ..OperatorParams::default()
    };
    let t_guided = 4.0;
    let run = |seed: u64, lead: Option<Connector>, guided: bool| {
        let mut rng = streams::rng(seed, Stream::Operator);
        let mut camera = streams::rng(seed, Stream::Perception);
        let mut handle = cubesat::start_pose();
        let mut op = Operator::new(p, Pose::identity(), f, lead, handle, &mut rng);
        let mut wrenches = Vec::new();
        let (dt, mut v, mut guidance) = (1e-3, Vector6::zeros(), Vector3::zeros());
        for k in 0..8000 {
            let t = k as f64 * dt;
            if guided && k % 33 == 0 {
                camera.next_u64();
            }
            let o = Observation {
                t,
                remote: handle,
                handle,
                handle_twist: v,
                inserted: false,
                guidance,
            };
            let mut load = op.step(&o, dt, &mut rng);
            wrenches.push((t, load));
            if guided && t >= t_guided {
                let mut to_f = f.contact().position - handle.position;
                to_f.z = 0.0;
                guidance = to_f.normalize() * 3.0;
                load[0] += guidance.x;
                load[1] += guidance.y;
            }
            v += (load - v * 10.0) * (dt / 2.0);
            handle = handle.exp(&(v * dt));
        }
        (wrenches, op.events().to_vec())
    };
    for seed in 0..4 {
        let (a, ea) = run(seed, None, false);
        let (b, eb) = run(seed, None, true);
        let before = a.iter().take_while(|(t, _)| *t <= t_guided).count();
        assert!(before > 3000);
        assert_eq!(a[..before], b[..before], "seed {seed}");
        assert_ne!(
            a[before..],
            b[before..],
            "seed {seed}: guidance changed nothing"
        );
        let early = |e: &[OperatorEvent]| {
            e.iter()
                .filter(|e| e.t <= t_guided)
                .map(|e| format!("{e:?}"))
                .collect::<Vec<_>>()
        };
        assert!(early(&ea).len() >= 2, "seed {seed}: {ea:?}");
        assert_eq!(early(&ea), early(&eb), "seed {seed}");
        let (c, _) = run(seed, cubesat::connector('E'), false);
        assert_eq!(a, c, "seed {seed}: an unfollowed lead changed the operator");
    }
}
