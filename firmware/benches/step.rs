//! Criterion benchmark of one controller tick for 1 / 4 / 16 / 32 vision experts, and for 16
//! experts plus 8 guides of seed 001 (`16+8g`).
//! `cargo bench -p firmware --bench step`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

mod scenario;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    for (n, guides) in [(1usize, 0usize), (4, 0), (16, 0), (32, 0), (16, 8)] {
        let (mut ctl, vision) = scenario::setup(n);
        scenario::add_guides(&mut ctl, guides);
        let id = if guides > 0 {
            format!("{n}+{guides}g")
        } else {
            n.to_string()
        };
        // Warm up into the running state (ramp finished), experts loaded.
        scenario::run(&mut ctl, &vision, 0, 600, |c, now, i| {
            c.step(now, i);
        });
        let mut k = 600u32;
        g.bench_with_input(BenchmarkId::from_parameter(id), &n, |b, _| {
            b.iter(|| {
                k += 1;
                let js = scenario::joints(k);
                let now = k as u64 * 1000;
                let out = ctl.step(
                    now,
                    &firmware::Inputs {
                        remote: Some(js),
                        input: Some(js),
                        vision: &[],
                        hold: 0,
                    },
                );
                black_box(out.tau_remote)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
