//! The Euclidean EM and GMR against scikit-learn and the `gmr` package (issue 6
//! acceptance). The reference file is written by `tests/reference/gen_learning_refs.py`
//! (see its docstring for how the starting points are matched and how to rerun it).

mod support;

use host_sim::learning::em::{EmOptions, Gmm, Init, fit};
use host_sim::learning::gmr::condition;
use host_sim::learning::manifold::Euclidean;
use nalgebra::DMatrix;
use serde_json::Value;
use support::{dmat, mat, vecf};

fn refs() -> Value {
    let s = include_str!("data/learning_refs.json");
    serde_json::from_str(s).expect("reference JSON")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn euclidean_em_matches_scikit_learn() {
    let r = refs();
    for case in r["em"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let data = mat(&case["data"]);
        let d = data[0].len();
        let flat: Vec<f64> = data.concat();
        let k = case["components"].as_u64().unwrap() as usize;
        let opts = EmOptions {
            max_iter: case["max_iter"].as_u64().unwrap() as usize,
            tol: 0.0,
            init: Init::Means(mat(&case["means_init"])),
            ..EmOptions::new(k, case["reg_covar"].as_f64().unwrap())
        };
        let (g, rep) = fit(&Euclidean { dim: d }, &flat, &opts, |_, _| {}).unwrap();
        let e = &case["expected"];
        assert_eq!(
            rep.iterations, opts.max_iter,
            "{name}: exactly max_iter iterations"
        );
        let ll = *rep.log_likelihood.last().unwrap();
        let want = e["score"].as_f64().unwrap();
        let err = rel(ll, want);
        println!("{name}: L = {ll:.15} vs scikit-learn {want:.15} (relative {err:.2e})");
        assert!(err < 1e-6, "{name}: final log-likelihood {ll} vs {want}");
        // scikit-learn's lower_bound_ is L before the last M-step: our second-to-last entry.
        let lb = rep.log_likelihood[rep.log_likelihood.len() - 2];
        assert!(
            rel(lb, e["lower_bound"].as_f64().unwrap()) < 1e-6,
            "{name}: lower bound"
        );
        for (j, w) in vecf(&e["weights"]).iter().enumerate() {
            assert!((g.priors()[j] - w).abs() < 1e-6, "{name}: prior {j}");
        }
        for (j, m) in mat(&e["means"]).iter().enumerate() {
            for (a, b) in g.means()[j].iter().zip(m) {
                assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "{name}: mean {j}");
            }
        }
        for (j, c) in e["covariances"].as_array().unwrap().iter().enumerate() {
            let c = dmat(c);
            let diff = (&g.covariances()[j] - &c).norm() / c.norm();
            assert!(diff < 1e-6, "{name}: covariance {j} differs by {diff:e}");
        }
    }
}

#[test]
fn euclidean_gmr_matches_the_gmr_package() {
    let r = refs();
    for case in r["gmr"].as_array().unwrap() {
        let means = mat(&case["means"]);
        let d = means[0].len();
        let covs: Vec<DMatrix<f64>> = case["covariances"]
            .as_array()
            .unwrap()
            .iter()
            .map(dmat)
            .collect();
        let priors = vecf(&case["priors"]);
        let g = Gmm::new(Euclidean { dim: d }, priors, means, covs).unwrap();
        let inputs: Vec<usize> = vecf(&case["inputs"]).iter().map(|&v| v as usize).collect();
        for c in case["cases"].as_array().unwrap() {
            let x = vecf(&c["x"]);
            let cond = condition(&g, &inputs, &x).unwrap();
            for (a, b) in cond.weights.iter().zip(vecf(&c["beta"])) {
                assert!((a - b).abs() < 1e-9, "beta {a} vs {b}");
            }
            for (m, want) in cond.means.iter().zip(mat(&c["means"])) {
                for (a, b) in m.iter().zip(&want) {
                    assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "component mean");
                }
            }
            let (mu, sigma) = cond.moment_matched();
            for (a, b) in mu.iter().zip(vecf(&c["mean"])) {
                assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "mean {a} vs {b}");
            }
            for (a, b) in cond.mean().iter().zip(vecf(&c["predict"])) {
                assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "predict {a} vs {b}");
            }
            let want = dmat(&c["covariance"]);
            let diff = (&sigma - &want).norm() / want.norm();
            assert!(diff < 1e-9, "covariance differs by {diff:e}");
        }
    }
}
