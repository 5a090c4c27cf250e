//! `ExpertSet` (fixed slots written in place) against the `heapless::Vec` it replaced: the
//! same results, the same experts in the same order, the same bits, for random sequences of
//! upserts (valid and invalid, tracked and new ids, past capacity), removals, clears and
//! prunes. The order matters: the moment matching sums the experts in it.
#![allow(clippy::needless_range_loop)] // index loops read like the matrix layout

use firmware::Config;
use firmware::vision::{Expert, ExpertError, ExpertSet, MAX_EXPERTS};
use heapless::Vec;
use nalgebra::Matrix6;
use proptest::prelude::*;
use shared::wire::cov::{pack6, unpack6};
use shared::{Gaussian, Pose};

/// The previous implementation, verbatim in behaviour.
#[derive(Default)]
struct Reference {
    experts: Vec<Expert, MAX_EXPERTS>,
}

impl Reference {
    fn upsert(
        &mut self,
        id: u16,
        now_us: u64,
        mean: &[f32; 7],
        cu: &[f32; 21],
    ) -> Result<(), ExpertError> {
        let pose = Pose::from_array(*mean).map_err(ExpertError::Invalid)?;
        let gaussian = Gaussian::new(pose, unpack6(cu)).map_err(ExpertError::Invalid)?;
        let e = Expert {
            id,
            received_us: now_us,
            gaussian,
        };
        if let Some(slot) = self.experts.iter_mut().find(|x| x.id == id) {
            *slot = e;
            Ok(())
        } else {
            self.experts.push(e).map_err(|_| ExpertError::Full)
        }
    }
    fn remove(&mut self, id: u16) -> bool {
        match self.experts.iter().position(|x| x.id == id) {
            Some(i) => {
                self.experts.swap_remove(i);
                true
            }
            None => false,
        }
    }
    fn prune(&mut self, now_us: u64, cfg: &Config) {
        let limit = cfg.expert_max_age + 10.0 * cfg.expert_fade_tau;
        self.experts
            .retain(|e| now_us.saturating_sub(e.received_us) as f32 * 1e-6 <= limit);
    }
}

#[derive(Debug, Clone)]
enum Op {
    Upsert {
        id: u16,
        dt: u64,
        mean: [f32; 7],
        cu: [f32; 21],
    },
    Remove(u16),
    Clear,
    Prune(u64),
}

fn cov_upper() -> impl Strategy<Value = [f32; 21]> {
    (
        prop::array::uniform6(1e-6f32..1e-2),
        any::<u8>(),
        -1e-3f32..1e-3,
    )
        .prop_map(|(d, bad, off)| {
            let mut u = pack6(&Matrix6::from_fn(
                |i, j| if i == j { d[i] } else { off * 1e-2 },
            ));
            match bad % 8 {
                0 => u[0] = -1.0,     // not positive definite
                1 => u[3] = f32::NAN, // not finite
                2 => u[5] = 1e30,     // not positive definite (huge off-diagonal)
                _ => {}
            }
            u
        })
}

fn mean() -> impl Strategy<Value = [f32; 7]> {
    (
        prop::array::uniform3(-1.0f32..1.0),
        prop::array::uniform4(-1.0f32..1.0),
        any::<u8>(),
    )
        .prop_map(|(p, q, bad)| {
            let n = q.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-3);
            let mut m = [p[0], p[1], p[2], q[0] / n, q[1] / n, q[2] / n, q[3] / n];
            if bad % 16 == 0 {
                m[1] = f32::INFINITY;
            }
            m
        })
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        8 => (0u16..40, 0u64..20_000, mean(), cov_upper())
            .prop_map(|(id, dt, mean, cu)| Op::Upsert { id, dt, mean, cu }),
        2 => (0u16..40).prop_map(Op::Remove),
        1 => Just(Op::Clear),
        2 => (0u64..3_000_000).prop_map(Op::Prune),
    ]
}

fn bits(e: &Expert) -> (u16, u64, [u32; 7], [u32; 36], u32, [u32; 36]) {
    let g = &e.gaussian;
    let mut c = [0u32; 36];
    for (o, x) in c.iter_mut().zip(g.cov().as_slice()) {
        *o = x.to_bits();
    }
    let mut p = [0u32; 36];
    for (o, x) in p.iter_mut().zip(g.precision().as_slice()) {
        *o = x.to_bits();
    }
    (
        e.id,
        e.received_us,
        g.mean().to_array().map(f32::to_bits),
        c,
        g.log_det().to_bits(),
        p,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    #[test]
    fn same_as_the_vec_it_replaced(ops in prop::collection::vec(op(), 1..120)) {
        let cfg = Config { expert_max_age: 0.05, expert_fade_tau: 0.05, ..Config::default() };
        let (mut set, mut reference) = (ExpertSet::new(), Reference::default());
        let mut now = 0u64;
        for op in &ops {
            match *op {
                Op::Upsert { id, dt, ref mean, ref cu } => {
                    now += dt;
                    prop_assert_eq!(set.upsert(id, now, mean, cu), reference.upsert(id, now, mean, cu));
                }
                Op::Remove(id) => prop_assert_eq!(set.remove(id), reference.remove(id)),
                Op::Clear => {
                    set.clear();
                    reference.experts.clear();
                }
                Op::Prune(dt) => {
                    now += dt;
                    set.prune(now, &cfg);
                    reference.prune(now, &cfg);
                }
            }
            prop_assert_eq!(set.len(), reference.experts.len());
            for (a, b) in set.as_slice().iter().zip(reference.experts.iter()) {
                prop_assert_eq!(bits(a), bits(b));
            }
        }
    }
}
