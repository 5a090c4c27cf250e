//! Feeds bytes to the upload payload decoders: `decode_table` of trajectory and guide
//! samples and `decode_config`.
//!
//! Input: a selector byte (mod 3: 0 trajectory table, 1 guide table, 2 configuration) and
//! the payload bytes, exactly what a committed upload hands the node.
//!
//! Oracles:
//! - Ok ⇒ the value is what the protocol promises: at most the capacity of samples, every
//!   float finite, keys (`t` / `s`) non-decreasing; a configuration passes
//!   `Config::validate`;
//! - Ok ⇒ re-encoding (`encode_table` / `encode_config`) succeeds, is no longer than the
//!   input (the encoder writes canonical varints), and decodes to the same value bit for bit;
//!   re-encoding that is a fixed point (the same bytes again);
//! - Err ⇒ the output table is left empty (`decode_table`'s contract); a table of more
//!   samples than a smaller capacity is refused with `BadLength`, and the same bytes
//!   decode into the full capacity whenever they decode into the small one.
#![no_main]

use heapless::Vec;
use libfuzzer_sys::fuzz_target;
use shared::config::Config;
use shared::wire::WireError;
use shared::wire::table::{
    self, GUIDE_TABLE_MAX_LEN, GuideSample, TRAJECTORY_TABLE_MAX_LEN, TableSample,
    TrajectorySample, decode_config, decode_table, encode_config, encode_table,
};
use shared_fuzz::common::same_bits;

fn traj_bits(s: &TrajectorySample) -> std::vec::Vec<f32> {
    let mut v = vec![s.t];
    v.extend_from_slice(&s.mean);
    v.extend_from_slice(&s.cov_upper);
    v
}

fn guide_bits(s: &GuideSample) -> std::vec::Vec<f32> {
    let mut v = vec![s.s];
    v.extend_from_slice(&s.mean);
    v.extend_from_slice(&s.dmean);
    v.extend_from_slice(&s.cov_upper);
    v
}

/// The table checks shared by both sample kinds.
fn check_table<S: TableSample, const N: usize, const MAX: usize>(
    bytes: &[u8],
    bits: fn(&S) -> std::vec::Vec<f32>,
) {
    let mut t: Box<Vec<S, N>> = Box::default();
    let r = decode_table(bytes, &mut t);
    // The same bytes into a capacity of 4.
    let mut small: Vec<S, 4> = Vec::new();
    let r_small = decode_table(bytes, &mut small);
    match &r {
        Ok(()) => {
            assert!(t.len() <= N);
            for s in t.iter() {
                assert!(s.is_finite());
            }
            assert!(
                t.windows(2).all(|w| w[0].key() <= w[1].key()),
                "keys decrease"
            );
            let mut buf = vec![0u8; MAX];
            let n = encode_table(&t, &mut buf).expect("a decoded table re-encodes");
            assert!(n <= bytes.len(), "re-encoding is longer than the input");
            let mut again: Box<Vec<S, N>> = Box::default();
            decode_table(&buf[..n], &mut again).expect("a re-encoded table decodes");
            assert_eq!(t.len(), again.len());
            for (a, b) in t.iter().zip(again.iter()) {
                assert!(same_bits(&bits(a), &bits(b)), "round trip changed a sample");
            }
            let mut buf2 = vec![0u8; MAX];
            let n2 = encode_table(&again, &mut buf2).expect("re-encodes");
            assert_eq!(&buf[..n], &buf2[..n2], "encoding is not a fixed point");
            match &r_small {
                Ok(()) => assert!(t.len() <= 4),
                Err(e) => {
                    assert!(
                        t.len() > 4,
                        "small capacity refused a table that fits: {e:?}"
                    );
                    assert_eq!(*e, WireError::BadLength);
                }
            }
        }
        Err(_) => {
            assert!(t.is_empty(), "a failed decode left samples behind");
            assert!(r_small.is_err(), "decodes into 4 samples but not into {N}");
        }
    }
    if r_small.is_err() {
        assert!(small.is_empty());
    }
}

/// Every float of a configuration. Destructured without `..`: a new field does not compile
/// until it is listed here.
fn config_floats(c: &Config) -> std::vec::Vec<f32> {
    let Config {
        l_xyz,
        l_w,
        gamma,
        kappa,
        eta,
        l_dead,
        lambda,
        l_dead_init,
        init_var_pos,
        init_var_rot,
        x_targ,
        k_vs,
        free_insertion_axis: _,
        k_pb,
        k_couple,
        d_couple,
        alpha,
        reflect_vf: _,
        input_to_remote,
        remote_tool,
        input_tool,
        enable: _,
        comanipulation: _,
        guide_weighting: _,
        guide_k,
        guide_b,
        guide_j_min,
        guide_fade,
        max_vf_force,
        max_vf_moment,
        max_ee_force,
        max_ee_moment,
        max_torque,
        max_torque_rate,
        safe_damping,
        expert_max_age,
        expert_fade_tau,
        joint_timeout_ticks: _,
        recover_ramp,
        period,
        vf_slew_force,
        vf_slew_moment,
        tank_capacity,
        tank_low,
        stall_bound,
    } = *c;
    let mut v = vec![
        l_xyz,
        l_w,
        gamma,
        kappa,
        eta,
        l_dead,
        lambda,
        l_dead_init,
        init_var_pos,
        init_var_rot,
        alpha,
        guide_k,
        guide_b,
        guide_j_min,
        guide_fade,
        max_vf_force,
        max_vf_moment,
        max_ee_force,
        max_ee_moment,
        max_torque_rate,
        safe_damping,
        expert_max_age,
        expert_fade_tau,
        recover_ramp,
        period,
        vf_slew_force,
        vf_slew_moment,
        tank_capacity,
        tank_low,
        stall_bound,
    ];
    for a in [x_targ, input_to_remote, remote_tool, input_tool] {
        v.extend_from_slice(&a);
    }
    for a in [k_vs, k_pb, k_couple, d_couple] {
        v.extend_from_slice(&a);
    }
    v.extend_from_slice(&max_torque);
    v
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, bytes)) = data.split_first() else {
        return;
    };
    match sel % 3 {
        0 => {
            check_table::<TrajectorySample, { table::TRAJECTORY_CAPACITY }, TRAJECTORY_TABLE_MAX_LEN>(
                bytes, traj_bits,
            )
        }
        1 => check_table::<GuideSample, { table::GUIDE_CAPACITY }, GUIDE_TABLE_MAX_LEN>(
            bytes, guide_bits,
        ),
        _ => {
            if let Ok(cfg) = decode_config(bytes) {
                assert_eq!(cfg.validate(), Ok(()));
                assert!(config_floats(&cfg).iter().all(|x| x.is_finite()), "{cfg:?}");
                let mut buf = [0u8; table::CONFIG_MAX_LEN];
                let n = encode_config(&cfg, &mut buf).expect("a decoded configuration re-encodes");
                assert!(n <= bytes.len());
                let again = decode_config(&buf[..n]).expect("a re-encoded configuration decodes");
                let mut buf2 = [0u8; table::CONFIG_MAX_LEN];
                let n2 = encode_config(&again, &mut buf2).expect("re-encodes");
                // Postcard writes every f32 as its 4 bytes: equal encodings are equal bits.
                assert_eq!(&buf[..n], &buf2[..n2], "configuration round trip changed");
                assert_eq!(again, cfg);
            }
        }
    }
});
