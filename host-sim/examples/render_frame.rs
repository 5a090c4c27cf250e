//! Renders in-hand camera frames for profiling `perception::render` (docs/perception.md):
//! the camera `HEIGHT` m above the connector tops over the board centre, yawed 0.3 rad (the
//! bench's pose at 0.2 m), `FRAMES` frames with fresh noise.
//!
//! ```sh
//! cargo build --release -p host-sim --example render_frame
//! # Instructions per frame: (Ir with FRAMES = n) − (Ir with FRAMES = 0), divided by n.
//! RAYON_NUM_THREADS=1 valgrind --tool=callgrind target/release/examples/render_frame 0.2 4
//! ```
//!
//! Prints the wall time per frame and a hash of the last image (equal hashes: equal images).

use std::hash::{DefaultHasher, Hash, Hasher};
use std::time::Instant;

use host_sim::perception::eval::tcp_for_camera;
use host_sim::perception::{PerceptionConfig, render};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut args = std::env::args().skip(1);
    let height: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0.2);
    let frames: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let cfg = PerceptionConfig::default();
    // Connector tops are 0.206 m above the base.
    let x_ee = tcp_for_camera(
        &cfg,
        Vector3::new(0.55, 0.0, 0.206 + height),
        0.3,
        [0.0, 0.0],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut hash = DefaultHasher::new();
    let t0 = Instant::now();
    for n in 0..frames {
        let (img, _) = render(&cfg.camera, &cfg.render, &x_ee, n as f64 / 30.0, &mut rng);
        if n + 1 == frames {
            img.as_raw().hash(&mut hash);
        }
    }
    let ms = t0.elapsed().as_secs_f64() * 1e3 / frames.max(1) as f64;
    println!(
        "height {height} m, {frames} frames: {ms:.2} ms per frame, image hash {:016x}",
        hash.finish()
    );
}
