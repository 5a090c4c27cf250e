//! Seed 000's quantitative claims about the fixtures, computed with the firmware's own code
//! (`docs/results/claims/`):
//!
//! 1. §VI-C: a trajectory fixture 3 cm off the target with a covariance four orders of
//!    magnitude larger than the vision fixture's exerts "only 0.03 N" in the product of
//!    experts (eq. (16)) at the target.
//! 2. Fig. 6(b): halfway between two connectors the gates are equal, the attractor is the
//!    midpoint and moment matching (eq. (10)) elongates the covariance, so the stiffness
//!    along the line between them (eq. (11)) vanishes.
//! 3. Fig. 6(d): a connector rotated by 180° loses against a farther one that matches the
//!    end effector's orientation.
//!
//! `cargo run -p firmware --example seed000_claims`

use firmware::config::Config;
use firmware::vision::{self, ExpertSet};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use shared::Pose;
use shared::gaussian::product::product_6d_with;
use shared::wire::cov::pack6;

fn down() -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f32::consts::PI)
}

fn pose(x: f32, y: f32, z: f32, q: UnitQuaternion<f32>) -> Pose<f32> {
    Pose::new(Vector3::new(x, y, z), q)
}

fn diag(p: f32, r: f32) -> Matrix6<f32> {
    Matrix6::from_diagonal(&Vector6::new(p, p, p, r, r, r))
}

fn set(experts: &[(u16, Pose<f32>, Matrix6<f32>)]) -> Result<ExpertSet, String> {
    let mut s = ExpertSet::new();
    for (id, p, c) in experts {
        s.upsert(*id, 0, &p.to_array(), &pack6(c))
            .map_err(|e| format!("expert {id}: {e:?}"))?;
    }
    Ok(s)
}

/// The trajectory's share `Σ̂ Σ_PB⁻¹ w_PB` of the fused wrench at the target (N), for a
/// trajectory attractor `offset` m to the side with `ratio` × the vision covariance.
fn trajectory_share(k_pb: f32, offset: f32, ratio: f32) -> Result<(f32, f32), String> {
    let sigma_vs = diag(0.5e-3 * 0.5e-3, 1f32.to_radians().powi(2));
    let sigma_pb = sigma_vs * ratio;
    let target = pose(0.5, 0.0, 0.2, down());
    let mu_pb = pose(0.5 + offset, 0.0, 0.2, down());
    // At the target the vision attractor pulls with nothing; the trajectory with K_PB Δ.
    let l = target.log(&mu_pb);
    let w_pb = Vector6::from_fn(|i, _| if i < 3 { k_pb * l[i] } else { 10.0 * l[i] });
    let w_vs = Vector6::zeros();
    let mut p_pb = None;
    let (w, sigma) = product_6d_with(&[w_vs, w_pb], &[sigma_vs, sigma_pb], |j, p| {
        if j == 1 {
            p_pb = Some(*p);
        }
    })
    .map_err(|e| format!("{e:?}"))?;
    let share = sigma * p_pb.ok_or("no precision")? * w_pb;
    Ok((share.fixed_rows::<3>(0).norm(), w.fixed_rows::<3>(0).norm()))
}

fn main() -> Result<(), String> {
    let cfg = Config::default();
    println!("1. Trajectory fixture 3 cm off the target, PoE at the target (eq. (16)).");
    println!("   vision: sigma 0.5 mm, 1 deg; trajectory: ratio x the vision covariance");
    println!("   | K_PB (N/m) | ratio | |K_PB Delta| (N) | trajectory share (N) | fused |f| (N) |");
    println!("   |---|---|---|---|---|");
    let paper_k = 1.0e4; // the stiffness at which 3 cm and 10^4 give seed 000's 0.03 N
    for (k, ratio) in [
        (cfg.k_pb[0], 1e2),
        (cfg.k_pb[0], 1e3),
        (cfg.k_pb[0], 1e4),
        (cfg.k_pb[0], 1e5),
        (paper_k, 1e4),
    ] {
        let (share, fused) = trajectory_share(k, 0.03, ratio)?;
        println!(
            "   | {k:.0} | {ratio:.0e} | {:.2} | {share:.4} | {fused:.4} |",
            k * 0.03
        );
    }
    println!(
        "   The share is |K_PB Delta| / (1 + ratio): 0.03 N needs |K_PB Delta| = 300 N at 10^4."
    );

    println!("\n2. Fig. 6(b): end effector halfway between two connectors 4 cm apart.");
    let (a, b) = (pose(0.48, 0.0, 0.2, down()), pose(0.52, 0.0, 0.2, down()));
    let c = diag(1e-6, 1e-4);
    let x_ee = pose(0.5, 0.0, 0.25, down());
    let cfg_near = Config {
        x_targ: x_ee.to_array(),
        ..Config::default()
    };
    let m = vision::moe(&x_ee, &set(&[(1, a, c), (2, b, c)])?, &x_ee, 0, &cfg_near)
        .ok_or("no mixture")?;
    let g = &m.gaussian;
    let k = vision::stiffness(&g.precision(), &cfg_near);
    println!(
        "   gates {:.4} / {:.4}; attractor ({:.4}, {:.4}, {:.4}) m; sigma_xx {:.3e} m^2 (1e-6 + 0.02^2), sigma_yy {:.3e}",
        m.weights[0],
        m.weights[1],
        g.mean().position.x,
        g.mean().position.y,
        g.mean().position.z,
        g.cov()[(0, 0)],
        g.cov()[(1, 1)]
    );
    println!(
        "   stiffness x {:.1} N/m (free to move between them), y {:.1} N/m of {:.0}",
        k[(0, 0)],
        k[(1, 1)],
        cfg_near.k_vs[1]
    );

    println!("\n3. Fig. 6(d): D is 1 cm away but rotated by 180 deg; C is 2 cm away and matches.");
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f32::consts::PI);
    let c_pose = pose(0.5, 0.02, 0.2, down());
    let d_pose = pose(0.5, -0.01, 0.2, rz * down());
    let cov = diag(1e-6, 1e-4);
    let x_ee = pose(0.5, 0.0, 0.22, down());
    let cfg_near = Config {
        x_targ: x_ee.to_array(),
        ..Config::default()
    };
    let m = vision::moe(
        &x_ee,
        &set(&[(3, c_pose, cov), (4, d_pose, cov)])?,
        &x_ee,
        0,
        &cfg_near,
    )
    .ok_or("no mixture")?;
    println!(
        "   gate C {:.6}, gate D {:.2e}; attractor {:.2} mm from C",
        m.weights[0],
        m.weights[1],
        m.gaussian.mean().log(&c_pose).fixed_rows::<3>(0).norm() * 1e3
    );
    Ok(())
}
