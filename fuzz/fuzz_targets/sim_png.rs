//! Feeds bytes to the image loader of `host-sim detect` (`perception::cli::load_gray`,
//! through `decode_gray`, which it calls), and runs Algorithm 1 (`perception::detect`) on
//! the small images that load.
//!
//! Input: the file's bytes. Before decoding, the CRC-32 of every PNG chunk is recomputed, so
//! mutated chunk data reaches the decoder instead of failing its checksum (a file on disk
//! with a wrong CRC is refused by the `png` crate, as it is here when the structure is
//! broken).
//!
//! Oracles:
//! - nothing panics; a rejection is a typed `PerceptionError`;
//! - Ok ⇒ `--strict-gray` accepts exactly the images that needed no conversion, with the
//!   same pixels; the 8-bit image, written as a PNG and loaded again, is the same image;
//! - on images of at most 256 × 256 pixels, Algorithm 1 with the default detector settings
//!   and a camera of the image's size either says why it cannot run or returns detections
//!   with finite means (unit quaternions), covariances and depths.
#![no_main]

use std::path::Path;

use crc::{CRC_32_ISO_HDLC, Crc};
use host_sim::fuzzing::{Camera, decode_gray};
use host_sim::perception::{DetectorConfig, detect};
use image::ImageEncoder;
use libfuzzer_sys::fuzz_target;
use shared::Pose;

const PNG_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Rewrites every chunk's CRC after the 8-byte signature (as far as the chunk structure
/// holds).
fn fix_crcs(mut b: Vec<u8>) -> Vec<u8> {
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= b.len()) else {
            break;
        };
        let crc = PNG_CRC.checksum(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
    b
}

fuzz_target!(|data: &[u8]| {
    let bytes = fix_crcs(data.to_vec());
    let path = Path::new("image.png");
    let Ok((img, converted)) = decode_gray(&bytes, path, false) else {
        return;
    };
    match decode_gray(&bytes, path, true) {
        Ok((strict, c)) => {
            assert!(!converted && !c, "strict accepted a converted image");
            assert_eq!(strict, img);
        }
        Err(e) => assert!(converted, "strict refused a gray image: {e}"),
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::L8,
        )
        .expect("an 8-bit gray image encodes");
    let (again, c) = decode_gray(&png, path, true).expect("a written PNG loads");
    assert!(!c);
    assert_eq!(again, img);

    let (w, h) = img.dimensions();
    if u64::from(w) * u64::from(h) > 256 * 256 {
        return;
    }
    let mut cam = Camera::default();
    let f = 600.0 * f64::from(w) / 640.0;
    cam.intrinsics.width = w;
    cam.intrinsics.height = h;
    cam.intrinsics.fx = f;
    cam.intrinsics.fy = f;
    cam.intrinsics.cx = (f64::from(w) - 1.0) / 2.0;
    cam.intrinsics.cy = (f64::from(h) - 1.0) / 2.0;
    // The view of docs/perception.md's example (tool z down, the board in sight).
    let x_ee = Pose::from_array([0.52, 0.0, 0.306, 0.0, 1.0, 0.0, 0.0]).expect("a unit quaternion");
    let Ok(dets) = detect(&img, &cam, &x_ee, &DetectorConfig::default()) else {
        return;
    };
    for d in &dets {
        let m = d.gaussian.mean();
        assert!(m.position.iter().all(|x| x.is_finite()), "{d:?}");
        assert!((m.orientation.norm() - 1.0).abs() < 1e-9, "{d:?}");
        assert!(d.gaussian.cov().iter().all(|x| x.is_finite()), "{d:?}");
        assert!(d.raw_cov.iter().all(|x| x.is_finite()), "{d:?}");
        assert!(d.depth.is_finite() && d.length_px.is_finite(), "{d:?}");
        assert!(d.samples >= 1);
    }
});
