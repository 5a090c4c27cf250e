//! Collisions with the box walls: the TCP and a circle of points around it (the carried
//! disc's rim, or the gripper's outline) tested against the walls' volumes.

use nalgebra::Vector3;
use serde::Serialize;

use crate::scenario::pick_place::{PickPlaceLayout, PlaceBox};

/// The TCP and 8 points on a horizontal circle of `radius` around it.
pub fn contact_points(tcp: Vector3<f64>, radius: f64) -> [Vector3<f64>; 9] {
    let mut p = [tcp; 9];
    for (i, q) in p.iter_mut().skip(1).enumerate() {
        let a = i as f64 * std::f64::consts::FRAC_PI_4;
        *q = tcp + Vector3::new(radius * a.cos(), radius * a.sin(), 0.0);
    }
    p
}

/// One detected collision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CollisionEvent {
    /// Time (s).
    pub t: f64,
    /// Box index.
    pub box_index: usize,
    /// The TCP then (m).
    pub tcp: [f64; 3],
}

/// Counts entries of the tool (or carried disc) into box walls (module doc).
#[derive(Debug, Clone)]
pub struct CollisionDetector {
    boxes: Vec<PlaceBox>,
    inside: Vec<bool>,
    /// Every collision, in order.
    pub events: Vec<CollisionEvent>,
}

impl CollisionDetector {
    /// A detector for these boxes.
    pub fn new(boxes: &[PlaceBox]) -> Self {
        Self {
            boxes: boxes.to_vec(),
            inside: vec![false; boxes.len()],
            events: Vec::new(),
        }
    }

    /// Tests the points; returns the box of a new collision, if one began.
    pub fn update(&mut self, t: f64, tcp: Vector3<f64>, points: &[Vector3<f64>]) -> Option<usize> {
        let mut new = None;
        for (bi, b) in self.boxes.iter().enumerate() {
            let hit = points.iter().any(|p| b.wall_contains([p.x, p.y, p.z]));
            if hit && !self.inside[bi] {
                self.events.push(CollisionEvent {
                    t,
                    box_index: bi,
                    tcp: tcp.into(),
                });
                new = Some(bi);
            }
            self.inside[bi] = hit;
        }
        new
    }

    /// Collisions per box.
    pub(crate) fn per_box(&self) -> Vec<u32> {
        let mut n = vec![0u32; self.boxes.len()];
        for e in &self.events {
            n[e.box_index] += 1;
        }
        n
    }
}

/// Collisions of a tool of `radius` moved along `path` (positions, m) — the detector of a
/// trial applied to a recorded path.
pub fn path_collisions(layout: &PickPlaceLayout, path: &[[f64; 3]], radius: f64) -> usize {
    let mut d = CollisionDetector::new(&layout.boxes);
    for (i, p) in path.iter().enumerate() {
        let x = Vector3::from(*p);
        d.update(i as f64, x, &contact_points(x, radius));
    }
    d.events.len()
}
