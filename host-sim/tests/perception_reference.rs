//! Cross-check of the min-area rectangles against OpenCV (independent implementation).
//!
//! The images and OpenCV's `findContours` + `minAreaRect` results come from
//! `tests/reference/opencv_min_area_rect.py` (rerun instructions there). Here the same
//! pixels go through `imageproc`'s contours and `min_area_rect` as Algorithm 1 uses them
//! (`host_sim::perception::detect::rect_of_points`).

use host_sim::perception::detect::{rect_of_points, wrap_half_turn};
use imageproc::contours::{BorderType, find_contours_with_threshold};

#[test]
fn min_area_rect_matches_opencv() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/min_area_rect");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("opencv.json")).unwrap()).unwrap();
    let (mut dc, mut ds, mut da) = (0.0f64, 0.0f64, 0.0f64);
    let cases = meta["cases"].as_array().unwrap();
    for c in cases {
        let img = image::open(dir.join(c["image"].as_str().unwrap()))
            .unwrap()
            .into_luma8();
        let contours = find_contours_with_threshold::<i32>(&img, 127);
        let outer = contours
            .iter()
            .filter(|k| k.border_type == BorderType::Outer)
            .max_by_key(|k| k.points.len())
            .unwrap();
        let r = rect_of_points(&outer.points).unwrap();
        let cv = &c["opencv"];
        let f = |v: &serde_json::Value, i: usize| v.as_array().unwrap()[i].as_f64().unwrap();
        let e_c = ((r.center[0] - f(&cv["center"], 0)).powi(2)
            + (r.center[1] - f(&cv["center"], 1)).powi(2))
        .sqrt();
        let e_s = (r.size[0] - f(&cv["size"], 0))
            .abs()
            .max((r.size[1] - f(&cv["size"], 1)).abs());
        let e_a = wrap_half_turn(r.angle - cv["angle_deg"].as_f64().unwrap().to_radians())
            .abs()
            .to_degrees();
        dc = dc.max(e_c);
        ds = ds.max(e_s);
        da = da.max(e_a);
        assert!(
            e_c <= 0.75 && e_s <= 1.5 && e_a <= 1.5,
            "{}: centre {e_c} px, size {e_s} px, angle {e_a}°",
            c["image"]
        );
    }
    println!(
        "{} cases vs OpenCV {}: max centre diff {dc:.3} px, max side diff {ds:.3} px, max angle diff {da:.3}°",
        cases.len(),
        meta["opencv"]
    );
}

/// The bounding-box shortcut of `extract_all` gives exactly the rectangles of tracing every
/// threshold on the whole image (`extract_all_full`), on renders from near, far, tilted and
/// with connectors cut by the image border.
#[test]
fn roi_extraction_equals_full_image_extraction() {
    use host_sim::perception::PerceptionConfig;
    use host_sim::perception::detect::{extract_all, extract_all_full};
    use host_sim::perception::eval::tcp_for_camera;
    use rand::SeedableRng;
    let cfg = PerceptionConfig::default();
    let th = cfg.detector.threshold_list().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let key = |v: &mut Vec<host_sim::perception::detect::ThresholdRect>| {
        v.sort_by(|a, b| {
            a.threshold
                .cmp(&b.threshold)
                .then(a.rect.center[0].total_cmp(&b.rect.center[0]))
                .then(a.rect.center[1].total_cmp(&b.rect.center[1]))
        })
    };
    let mut total = 0;
    for (x, y, h, yaw, tilt) in [
        (0.55, 0.0, 0.20, 0.3, [0.0, 0.0]),
        (0.53, 0.02, 0.09, 1.0, [0.03, -0.02]),
        (0.60, -0.03, 0.30, -2.0, [0.0, 0.05]),
        (0.50, 0.04, 0.12, 0.0, [0.0, 0.0]),
    ] {
        let x_ee = tcp_for_camera(&cfg, nalgebra::Vector3::new(x, y, 0.206 + h), yaw, tilt);
        let (img, _) = host_sim::perception::render(&cfg.camera, &cfg.render, &x_ee, 0.0, &mut rng);
        let mut a = extract_all(&img, &th, &cfg.detector);
        let mut b = extract_all_full(&img, &th, &cfg.detector);
        key(&mut a);
        key(&mut b);
        assert_eq!(a, b);
        total += a.len();
    }
    assert!(total > 50, "{total}");
}

/// `rect_of_points` hands `imageproc` only the points extreme in their row and column: the rectangle must be
/// bit-identical to `imageproc::geometry::min_area_rect` of all points, on every contour of
/// rendered images (all thresholds, outer and hole borders) and on random point clouds.
#[test]
fn hull_candidates_keep_the_rectangle() {
    use host_sim::perception::PerceptionConfig;
    use host_sim::perception::detect::{RotatedRect, hull_candidates};
    use host_sim::perception::eval::tcp_for_camera;
    use imageproc::geometry::min_area_rect;
    use imageproc::point::Point;
    use rand::{Rng, SeedableRng};
    let full = |pts: &[Point<i32>]| {
        let c = min_area_rect(pts).map(|p| nalgebra::Vector2::new(p.x as f64, p.y as f64));
        RotatedRect::from_corners(&c).ok()
    };
    let cfg = PerceptionConfig::default();
    let th = cfg.detector.threshold_list().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut compared = 0;
    for (x, y, h, yaw, tilt) in [
        (0.55, 0.0, 0.20, 0.3, [0.0, 0.0]),
        (0.53, 0.02, 0.09, 1.0, [0.03, -0.02]),
        (0.60, -0.03, 0.30, -2.0, [0.0, 0.05]),
    ] {
        let x_ee = tcp_for_camera(&cfg, nalgebra::Vector3::new(x, y, 0.206 + h), yaw, tilt);
        let (img, _) = host_sim::perception::render(&cfg.camera, &cfg.render, &x_ee, 0.0, &mut rng);
        for &t in &th {
            for c in find_contours_with_threshold::<i32>(&img, t) {
                if c.points.len() < 3 {
                    continue;
                }
                assert_eq!(rect_of_points(&c.points), full(&c.points), "threshold {t}");
                compared += 1;
            }
        }
    }
    for n in [3usize, 4, 7, 20, 100, 500] {
        for _ in 0..200 {
            let pts: Vec<Point<i32>> = (0..n)
                .map(|_| Point::new(rng.gen_range(-30..30), rng.gen_range(-12..12)))
                .collect();
            let reduced = hull_candidates(&pts);
            assert!(reduced.len() <= pts.len());
            assert_eq!(rect_of_points(&pts), full(&pts), "{pts:?}");
            compared += 1;
        }
    }
    assert!(compared > 1300, "{compared}");
}
