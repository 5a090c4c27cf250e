//! groupByXy of Alg. 1.

use super::ThresholdRect;

/// groupByXy of Alg. 1: clusters rectangles by centre, **exactly one rectangle per threshold
/// per connector** (the nearest within the gate).
///
/// Thresholds are visited from the nominal one outwards; a rectangle joins the nearest group
/// whose reference centre (its first rectangle's) is within `gate · short side`, whose long
/// side is within `size_gate` (relative) of the reference's, and that has no rectangle of
/// this threshold yet, or starts a new group. Groups with fewer than `min_samples`
/// rectangles are dropped. Each group is sorted by threshold.
pub(crate) fn group_by_xy(
    rects: &[ThresholdRect],
    t_nom: f64,
    gate: f64,
    size_gate: f64,
    min_samples: usize,
) -> Vec<Vec<ThresholdRect>> {
    let mut order: Vec<&ThresholdRect> = rects.iter().collect();
    order.sort_by(|a, b| {
        let da = (a.threshold as f64 - t_nom).abs();
        let db = (b.threshold as f64 - t_nom).abs();
        da.total_cmp(&db).then(a.threshold.cmp(&b.threshold))
    });
    let mut groups: Vec<Vec<ThresholdRect>> = Vec::new();
    // Rectangles of one threshold are assigned together, nearest pairs first, so two
    // rectangles of the same threshold never compete for one group in arrival order.
    let mut i = 0;
    while i < order.len() {
        let t = order[i].threshold;
        let mut j = i;
        while j < order.len() && order[j].threshold == t {
            j += 1;
        }
        let batch = &order[i..j];
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (bi, r) in batch.iter().enumerate() {
            for (gi, g) in groups.iter().enumerate() {
                let r0 = &g[0].rect;
                let d = dist(&r.rect.center, &r0.center);
                let size_ok = (r.rect.size[0] / r0.size[0] - 1.0).abs() <= size_gate;
                if d <= gate * r0.size[1].min(r.rect.size[1]) && size_ok {
                    pairs.push((d, bi, gi));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut used_r = vec![false; batch.len()];
        let mut used_g = vec![false; groups.len()];
        for (_, bi, gi) in pairs {
            if !used_r[bi] && !used_g[gi] {
                used_r[bi] = true;
                used_g[gi] = true;
                groups[gi].push(*batch[bi]);
            }
        }
        for (bi, r) in batch.iter().enumerate() {
            if !used_r[bi] {
                groups.push(vec![**r]);
            }
        }
        i = j;
    }
    groups.retain(|g| g.len() >= min_samples);
    for g in &mut groups {
        g.sort_by_key(|r| r.threshold);
    }
    groups
}

fn dist(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
