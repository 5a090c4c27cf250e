//! Seed 001's pick-and-place workspace (§7.1, Fig. 10–11): six discs at a workstation and three
//! open boxes (blue, brown, black) of increasing difficulty — further away, higher walls, and
//! the black box behind the brown one so that its path must go around it. One definition for
//! the demonstrations, the default guides, the co-manipulating operator and the collision
//! detector.
//!
//! Frame: the robot base, metres, `z` up; boxes stand on the table `z = 0`.

use serde::Serialize;

/// An open box: axis-aligned walls around `centre`, `half` the outer size, open at the top.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlaceBox {
    /// Name of the box and of its default guide.
    pub name: &'static str,
    /// Centre of the box's footprint at the table, m.
    pub centre: [f64; 3],
    /// Half of the outer size (x, y) and the wall height (z), m.
    pub half: [f64; 3],
    /// Where a disc is released, inside the box, m.
    pub drop: [f64; 3],
    /// Via points between the workstation and the drop point (clear of every box).
    pub via: Vec<[f64; 3]>,
}

impl PlaceBox {
    /// True when `p` is inside the box's outer volume (a collision for the arm's tool unless
    /// it is inside the opening above `drop`: the inner volume, walls 1 cm thick).
    pub fn wall_contains(&self, p: [f64; 3]) -> bool {
        let d = [
            (p[0] - self.centre[0]).abs(),
            (p[1] - self.centre[1]).abs(),
            p[2] - self.centre[2],
        ];
        let outer =
            d[0] <= self.half[0] && d[1] <= self.half[1] && (0.0..=self.half[2]).contains(&d[2]);
        let inner = d[0] < self.half[0] - 0.01 && d[1] < self.half[1] - 0.01 && d[2] > 0.01;
        outer && !inner
    }
}

/// The study's workspace: the workstation with six discs and the three boxes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PickPlaceLayout {
    /// Common start of every demonstration (above the workstation), m.
    pub start: [f64; 3],
    /// Pick positions of the six discs, m, with the index of their box (two per box).
    pub discs: [([f64; 3], usize); 6],
    /// Blue (easiest), brown, black (hardest).
    pub boxes: [PlaceBox; 3],
}

impl Default for PickPlaceLayout {
    /// Blue: 0.35 m from the workstation, 10 cm walls, straight over. Brown: 0.55 m, 15 cm
    /// walls, to the side. Black: 0.85 m, 20 cm walls, behind the brown box, so the path
    /// swings out around it.
    fn default() -> Self {
        let start = [0.45, -0.35, 0.12];
        let discs = [
            ([0.42, -0.38, 0.02], 0),
            ([0.48, -0.38, 0.02], 0),
            ([0.42, -0.32, 0.02], 1),
            ([0.48, -0.32, 0.02], 1),
            ([0.42, -0.26, 0.02], 2),
            ([0.48, -0.26, 0.02], 2),
        ];
        let boxes = [
            PlaceBox {
                name: "blue",
                centre: [0.55, 0.0, 0.0],
                half: [0.08, 0.08, 0.10],
                drop: [0.55, 0.0, 0.05],
                via: vec![[0.47, -0.25, 0.20], [0.53, -0.08, 0.22], [0.55, 0.0, 0.18]],
            },
            PlaceBox {
                name: "brown",
                centre: [0.25, 0.15, 0.0],
                half: [0.08, 0.08, 0.15],
                drop: [0.25, 0.15, 0.07],
                via: vec![[0.40, -0.22, 0.25], [0.30, 0.02, 0.28], [0.25, 0.15, 0.24]],
            },
            PlaceBox {
                name: "black",
                centre: [-0.05, 0.40, 0.0],
                half: [0.09, 0.09, 0.20],
                drop: [-0.05, 0.40, 0.09],
                via: vec![
                    [0.40, -0.20, 0.28],
                    [0.05, 0.05, 0.32],
                    [-0.12, 0.22, 0.32],
                    [-0.05, 0.40, 0.30],
                ],
            },
        ];
        Self {
            start,
            discs,
            boxes,
        }
    }
}
