//! Unit tests of Alg. 1's parts.

use image::GrayImage;
use imageproc::point::Point;
use nalgebra::{Vector2, Vector3};
use shared::Pose;

use super::*;
use crate::scenario::cubesat::CONNECTOR_SIZE;

#[test]
fn rect_from_corners_any_order() {
    let c = [
        Vector2::new(10.0, 5.0),
        Vector2::new(30.0, 5.0),
        Vector2::new(10.0, 11.0),
        Vector2::new(30.0, 11.0),
    ];
    let r = RotatedRect::from_corners(&c).unwrap();
    assert_eq!(r.center, [20.0, 8.0]);
    assert!((r.size[0] - 20.0).abs() < 1e-12 && (r.size[1] - 6.0).abs() < 1e-12);
    assert!(r.angle.abs() < 1e-12);
    let deg = [Vector2::new(1.0, 1.0); 4];
    assert!(matches!(
        RotatedRect::from_corners(&deg),
        Err(PerceptionError::DegenerateRect(_))
    ));
}

#[test]
fn wrap() {
    use core::f64::consts::PI;
    assert!((wrap_half_turn(PI) - 0.0).abs() < 1e-12);
    assert!((wrap_half_turn(0.75 * PI) + 0.25 * PI).abs() < 1e-12);
    assert!((wrap_half_turn(PI / 2.0) - PI / 2.0).abs() < 1e-12);
    assert!((wrap_half_turn(-PI / 2.0) - PI / 2.0).abs() < 1e-12);
}

#[test]
fn foreground_regions_hold_every_blob() {
    let mut img = GrayImage::new(100, 70);
    // Two blobs far apart, one touching the right border, one a single pixel.
    for (x0, y0, x1, y1) in [(5, 5, 20, 9), (60, 40, 99, 50), (40, 66, 40, 66)] {
        for y in y0..=y1 {
            for x in x0..=x1 {
                img.put_pixel(x, y, image::Luma([200]));
            }
        }
    }
    let r = foreground_regions(&img, 150);
    assert_eq!(r, vec![[0, 0, 31, 15], [32, 32, 99, 69]]);
    assert!(
        foreground_regions(&img, 200).is_empty(),
        "nothing above 200"
    );
    assert_eq!(
        foreground_regions(&GrayImage::new(0, 0), 0),
        Vec::<[u32; 4]>::new()
    );
}

#[test]
fn board_normal_prior_replaces_the_camera_tilt() {
    use crate::scenario::cubesat::{start_pose, tcp_down};
    let cam = Camera::default();
    // The TCP (and the camera on it) tilted by 10° about world x.
    let tilt = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians());
    let mut x_ee = start_pose();
    x_ee.orientation = tilt * tcp_down();
    let cp = cam.world_pose(&x_ee);
    let r = RotatedRect {
        center: [cam.intrinsics.cx + 20.0, cam.intrinsics.cy - 10.0],
        size: [60.0, 18.0],
        angle: 0.3,
    };
    let try_conv = |n: Option<&Vector3<f64>>| {
        convert_to_6d(
            &r,
            &cam.intrinsics,
            &cp,
            CONNECTOR_SIZE,
            DepthMode::LongSide,
            0.0,
            n,
        )
    };
    let conv = |n: Option<&Vector3<f64>>| try_conv(n).unwrap();
    let down = -Vector3::z();
    let z_of = |p: &Pose<f64>| p.orientation * Vector3::z();
    // Fronto-parallel: the detection's TCP z is the camera's (tilted) optical axis.
    let free = conv(None);
    let angle = z_of(&free).angle(&down).to_degrees();
    assert!((angle - 10.0).abs() < 0.5, "{angle}");
    // With the level-board prior: exactly down, same position, yaw from the image kept.
    let level = conv(Some(&down));
    assert!(z_of(&level).angle(&down) < 1e-12);
    assert_eq!(level.position, free.position);
    let x_free = free.orientation * Vector3::x();
    let x_level = level.orientation * Vector3::x();
    let proj = (x_free - down * x_free.dot(&down)).normalize();
    assert!(x_level.angle(&proj) < 1e-12);
    // A normal of zero length is a configuration error, not a panic.
    assert!(matches!(
        try_conv(Some(&Vector3::zeros())),
        Err(PerceptionError::InvalidConfig(_))
    ));
}

#[test]
fn degenerate_rect_is_an_error_not_a_panic() {
    let cam = Camera::default();
    let cp = cam.world_pose(&crate::scenario::cubesat::start_pose());
    let conv = |r: &RotatedRect, mode: DepthMode, bias: f64| {
        convert_to_6d(r, &cam.intrinsics, &cp, [0.02, 0.006], mode, bias, None)
    };
    for r in [
        RotatedRect {
            center: [1.0, 1.0],
            size: [0.0, 1.0],
            angle: 0.0,
        },
        RotatedRect {
            center: [f64::NAN, 1.0],
            size: [3.0, 1.0],
            angle: 0.0,
        },
        RotatedRect {
            center: [1.0, 1.0],
            size: [3.0, 1.0],
            angle: f64::INFINITY,
        },
    ] {
        assert!(matches!(
            conv(&r, DepthMode::LongSide, 0.0),
            Err(PerceptionError::DegenerateRect(_))
        ));
    }
    // A negative bias that eats the whole side leaves no depth.
    let r = RotatedRect {
        center: [1.0, 1.0],
        size: [3.0, 1.0],
        angle: 0.0,
    };
    assert!(conv(&r, DepthMode::LongSide, -3.0).is_err());
    // A square rectangle has no side difference.
    let sq = RotatedRect {
        center: [1.0, 1.0],
        size: [3.0, 3.0],
        angle: 0.0,
    };
    assert!(conv(&sq, DepthMode::SideDifference, 0.0).is_err());
    assert!(rect_of_points(&[Point::new(1, 1), Point::new(2, 2)]).is_none());
    assert!(rect_of_points(&[Point::new(1, 1), Point::new(2, 2), Point::new(3, 3)]).is_none());
}

#[test]
fn group_by_xy_one_rect_per_threshold() {
    let r = |t: u8, u: f64| ThresholdRect {
        threshold: t,
        rect: RotatedRect {
            center: [u, 50.0],
            size: [40.0, 12.0],
            angle: 0.0,
        },
    };
    // Two connectors 100 px apart; threshold 120 also has a duplicate near the first.
    let rects = vec![
        r(100, 10.0),
        r(120, 10.5),
        r(120, 11.0),
        r(140, 10.2),
        r(100, 110.0),
        r(120, 110.0),
        r(140, 110.3),
    ];
    let g = group_by_xy(&rects, 120.0, 0.5, 0.15, 2);
    let sizes: Vec<usize> = g.iter().map(|g| g.len()).collect();
    assert_eq!(sizes.iter().sum::<usize>(), 6, "{g:?}");
    for grp in &g {
        let mut t: Vec<u8> = grp.iter().map(|r| r.threshold).collect();
        t.dedup();
        assert_eq!(t.len(), grp.len(), "one rect per threshold");
    }
}
