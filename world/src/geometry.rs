//! Distances and positions along a closed front, for the track task's measures.
//!
//! Both front kinds (a fixed ellipse, the envelope model's polygon) become a closed polyline;
//! a UAV is then measured by its distance to the polyline and by where along it (arc length)
//! its nearest point lies. Spacing along the front in arc length is what the repulsion term
//! evens out, so the gap ratio is measured in arc length, not in polar angle.

use firefleet_common::FrontEllipse;

/// Vertices used to sample a fixed ellipse into a polyline (spacing ≈ perimeter / 1024; the chord sags < 1 mm on the paper's ellipses).
pub const ELLIPSE_SAMPLES: usize = 1024;

/// The ellipse as a closed counter-clockwise polyline.
pub fn ellipse_polyline(el: &FrontEllipse, samples: usize) -> Vec<[f64; 2]> {
    let (s, c) = el.alpha_rad.sin_cos();
    (0..samples)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / samples as f64;
            let (u, v) = (el.e_m * t.cos(), el.f_m * t.sin());
            [el.xc_m + c * u - s * v, el.yc_m + s * u + c * v]
        })
        .collect()
}

/// Nearest point of a closed polyline to `p`: (distance, arc length from vertex 0 to it,
/// total perimeter). `None` for fewer than two vertices. Every segment is measured: the
/// definition [`FrontIndex::project`] equals bit for bit.
pub fn project_on_closed(poly: &[[f64; 2]], p: [f64; 2]) -> Option<(f64, f64, f64)> {
    if poly.len() < 2 {
        return None;
    }
    let mut best = (f64::INFINITY, 0.0);
    let mut arc = 0.0;
    for k in 0..poly.len() {
        let (d, t, len) = on_segment(poly, k, p);
        if d < best.0 {
            best = (d, arc + t * len);
        }
        arc += len;
    }
    Some((best.0, best.1, arc))
}

/// Segment k (vertex k to the next, closing the loop) and `p`: the distance to its nearest
/// point, where that point lies along it (0–1), and its length. The one formula both the
/// exhaustive and the indexed projection use, so they agree to the bit.
fn on_segment(poly: &[[f64; 2]], k: usize, p: [f64; 2]) -> (f64, f64, f64) {
    let a = poly[k];
    let b = poly[(k + 1) % poly.len()];
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a[0] + t * dx, a[1] + t * dy);
    let d = ((p[0] - qx).powi(2) + (p[1] - qy).powi(2)).sqrt();
    (d, t, len2.sqrt())
}

/// A closed polyline with a uniform grid over its segments, so that the nearest point of
/// the front to a UAV costs the segments near it instead of all of them: at 256 UAVs on the
/// paper's 1024-vertex ellipse the exhaustive projection was a quarter of the in-process
/// tick (`docs/latency.md` §6). The answer is [`project_on_closed`]'s to the bit: the
/// segments are measured by the same formula, ties go to the lowest segment as there, the
/// arc lengths are the same running sum, and the search stops only when no unvisited grid
/// cell can hold a segment as near as the best found.
#[derive(Clone, Debug)]
pub struct FrontIndex {
    poly: Vec<[f64; 2]>,
    /// Arc length from vertex 0 to vertex k (the running sum of the exhaustive loop), and
    /// the perimeter last.
    arc_m: Vec<f64>,
    origin_m: [f64; 2],
    cell_m: f64,
    cols: usize,
    rows: usize,
    /// Per grid cell (row-major), the segments whose bounding box meets it.
    cells: Vec<Vec<u32>>,
}

impl FrontIndex {
    /// Grid side limit: the index of a 10⁵-vertex front stays ≤ 65 536 cells.
    const MAX_SIDE: usize = 256;

    /// `None` for fewer than two vertices, or a front that is not finite (then the
    /// exhaustive projection is the answer).
    pub fn new(poly: &[[f64; 2]]) -> Option<FrontIndex> {
        if poly.len() < 2 || poly.iter().flatten().any(|x| !x.is_finite()) {
            return None;
        }
        let n = poly.len();
        let mut arc_m = Vec::with_capacity(n + 1);
        let mut arc = 0.0;
        for k in 0..n {
            arc_m.push(arc);
            let (dx, dy) = (
                poly[(k + 1) % n][0] - poly[k][0],
                poly[(k + 1) % n][1] - poly[k][1],
            );
            arc += (dx * dx + dy * dy).sqrt();
        }
        arc_m.push(arc);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for q in poly {
            for i in 0..2 {
                lo[i] = lo[i].min(q[i]);
                hi[i] = hi[i].max(q[i]);
            }
        }
        let side = ((n as f64).sqrt().ceil() as usize).clamp(1, Self::MAX_SIDE);
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell_m = if span > 0.0 { span / side as f64 } else { 1.0 };
        let count = |extent: f64| ((extent / cell_m).floor() as usize + 1).min(Self::MAX_SIDE);
        let (cols, rows) = (count(hi[0] - lo[0]), count(hi[1] - lo[1]));
        let mut idx = FrontIndex {
            poly: poly.to_vec(),
            arc_m,
            origin_m: lo,
            cell_m,
            cols,
            rows,
            cells: vec![Vec::new(); cols * rows],
        };
        for k in 0..n {
            let (a, b) = (poly[k], poly[(k + 1) % n]);
            let (c0, r0) = idx.cell_of([a[0].min(b[0]), a[1].min(b[1])]);
            let (c1, r1) = idx.cell_of([a[0].max(b[0]), a[1].max(b[1])]);
            for r in r0..=r1 {
                for c in c0..=c1 {
                    idx.cells[r * cols + c].push(k as u32);
                }
            }
        }
        Some(idx)
    }

    /// The grid cell holding `p`, clamped to the grid.
    fn cell_of(&self, p: [f64; 2]) -> (usize, usize) {
        let at = |v: f64, o: f64, n: usize| {
            (((v - o) / self.cell_m).floor().max(0.0) as usize).min(n - 1)
        };
        (
            at(p[0], self.origin_m[0], self.cols),
            at(p[1], self.origin_m[1], self.rows),
        )
    }

    /// [`project_on_closed`] of this polyline and `p`, to the bit.
    pub fn project(&self, p: [f64; 2]) -> (f64, f64, f64) {
        let perimeter = self.arc_m[self.arc_m.len() - 1];
        let (pc, pr) = self.cell_of(p);
        let grid_m = [
            self.origin_m[0],
            self.origin_m[1],
            self.origin_m[0] + self.cols as f64 * self.cell_m,
            self.origin_m[1] + self.rows as f64 * self.cell_m,
        ];
        // Distance from p to a rectangle (0 inside it).
        let to_rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
            let dx = (x0 - p[0]).max(p[0] - x1).max(0.0);
            let dy = (y0 - p[1]).max(p[1] - y1).max(0.0);
            (dx * dx + dy * dy).sqrt()
        };
        // Every segment lies inside the grid; after the cells c0..=c1 × r0..=r1 are visited,
        // one not yet measured lies wholly in the strips of the grid around them, so it is
        // at least as far from p as the nearest strip (p may be outside the grid).
        let unvisited_m = |c0: usize, r0: usize, c1: usize, r1: usize| {
            let bx0 = self.origin_m[0] + c0 as f64 * self.cell_m;
            let by0 = self.origin_m[1] + r0 as f64 * self.cell_m;
            let bx1 = self.origin_m[0] + (c1 + 1) as f64 * self.cell_m;
            let by1 = self.origin_m[1] + (r1 + 1) as f64 * self.cell_m;
            let [gx0, gy0, gx1, gy1] = grid_m;
            let mut d = f64::INFINITY;
            if c0 > 0 {
                d = d.min(to_rect(gx0, gy0, bx0, gy1));
            }
            if c1 + 1 < self.cols {
                d = d.min(to_rect(bx1, gy0, gx1, gy1));
            }
            if r0 > 0 {
                d = d.min(to_rect(bx0, gy0, bx1, by0));
            }
            if r1 + 1 < self.rows {
                d = d.min(to_rect(bx0, by1, bx1, gy1));
            }
            d
        };
        let mut best = (f64::INFINITY, usize::MAX, 0.0, 0.0);
        let max_ring = self.cols.max(self.rows);
        for ring in 0..=max_ring {
            let (r0, r1) = (pr.saturating_sub(ring), (pr + ring).min(self.rows - 1));
            let (c0, c1) = (pc.saturating_sub(ring), (pc + ring).min(self.cols - 1));
            for r in r0..=r1 {
                // Only the ring's own cells: the inner square was visited before.
                let edge_row = r.abs_diff(pr) == ring;
                let mut visit = |c: usize| {
                    for &k in &self.cells[r * self.cols + c] {
                        let k = k as usize;
                        let (d, t, len) = on_segment(&self.poly, k, p);
                        if d < best.0 || (d == best.0 && k < best.1) {
                            best = (d, k, t, len);
                        }
                    }
                };
                if edge_row {
                    (c0..=c1).for_each(&mut visit);
                } else {
                    if c0.abs_diff(pc) == ring {
                        visit(c0);
                    }
                    if c1 != c0 && c1.abs_diff(pc) == ring {
                        visit(c1);
                    }
                }
            }
            // Every unvisited segment is at least this far away; an equally near one could
            // still win a tie by its lower index, so stop only when clearly farther (the box's
            // own rounding is far inside the margin).
            let all = r0 == 0 && c0 == 0 && r1 == self.rows - 1 && c1 == self.cols - 1;
            if all || unvisited_m(c0, r0, c1, r1) * (1.0 - 1e-9) - 1e-9 > best.0 {
                break;
            }
        }
        let (d, k, t, len) = best;
        (d, self.arc_m[k] + t * len, perimeter)
    }
}

/// How the UAVs sit on the front: mean and max distance to it, and the largest gap between
/// neighbours along it divided by the even gap (1.0 = perfectly even; N UAVs, perimeter/N).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrontFit {
    pub distance_mean_m: f64,
    pub distance_max_m: f64,
    pub gap_ratio_max: f64,
}

/// The UAVs at `points` against the front `poly`; with its `index` (of the same polyline)
/// each UAV costs the segments near it, with the same result.
pub fn front_fit(
    poly: &[[f64; 2]],
    index: Option<&FrontIndex>,
    points: &[[f64; 2]],
) -> Option<FrontFit> {
    if points.is_empty() {
        return None;
    }
    let mut arcs = Vec::with_capacity(points.len());
    let (mut sum, mut max, mut perimeter) = (0.0, 0.0f64, 0.0);
    for p in points {
        let (d, s, per) = match index {
            Some(ix) => ix.project(*p),
            None => project_on_closed(poly, *p)?,
        };
        sum += d;
        max = max.max(d);
        perimeter = per;
        arcs.push(s);
    }
    arcs.sort_by(f64::total_cmp);
    let n = arcs.len();
    let mut gap_max = if n == 1 { perimeter } else { 0.0f64 };
    for k in 1..n {
        gap_max = gap_max.max(arcs[k] - arcs[k - 1]);
    }
    if n > 1 {
        gap_max = gap_max.max(arcs[0] + perimeter - arcs[n - 1]);
    }
    let even = perimeter / n as f64;
    Some(FrontFit {
        distance_mean_m: sum / n as f64,
        distance_max_m: max,
        gap_ratio_max: if even > 0.0 {
            gap_max / even
        } else {
            f64::INFINITY
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle() -> FrontEllipse {
        FrontEllipse {
            xc_m: 0.0,
            yc_m: 0.0,
            e_m: 10.0,
            f_m: 10.0,
            alpha_rad: 0.0,
            valid: 1,
            _pad: 0,
        }
    }

    #[test]
    fn evenly_spaced_points_on_the_front_have_gap_ratio_one_and_zero_distance() {
        let poly = ellipse_polyline(&circle(), ELLIPSE_SAMPLES);
        let pts: Vec<[f64; 2]> = (0..8)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 8.0 + 0.1;
                [10.0 * t.cos(), 10.0 * t.sin()]
            })
            .collect();
        let fit = front_fit(&poly, None, &pts).unwrap();
        assert!(fit.distance_max_m < 1e-3, "{fit:?}");
        assert!((fit.gap_ratio_max - 1.0).abs() < 1e-3, "{fit:?}");
    }

    /// Fronts of every kind the world measures (the ellipse, a jagged polygon, a degenerate
    /// one with repeated vertices) and points near, on, inside and far outside them, on and
    /// off the grid's cell lines: the index answers exactly as the exhaustive loop.
    #[test]
    fn the_indexed_projection_equals_the_exhaustive_one_to_the_bit() {
        let mut fronts = vec![ellipse_polyline(&circle(), ELLIPSE_SAMPLES)];
        let jagged: Vec<[f64; 2]> = (0..300)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 300.0;
                let r = 50.0 + 10.0 * (7.0 * t).sin() + if k % 5 == 0 { 8.0 } else { 0.0 };
                [500.0 + r * t.cos(), 300.0 + 0.6 * r * t.sin()]
            })
            .collect();
        fronts.push(jagged);
        fronts.push(vec![
            [0.0, 0.0],
            [0.0, 0.0],
            [4.0, 0.0],
            [4.0, 0.0],
            [4.0, 3.0],
        ]);
        fronts.push(vec![[1.0, 1.0], [2.0, 1.0]]);
        let mut rng = firefleet_common::rng::SplitMix64::new(7);
        for poly in &fronts {
            let ix = FrontIndex::new(poly).unwrap();
            let (lo, hi) = (
                ix.origin_m,
                [
                    ix.origin_m[0] + ix.cols as f64 * ix.cell_m,
                    ix.origin_m[1] + ix.rows as f64 * ix.cell_m,
                ],
            );
            let mut pts: Vec<[f64; 2]> = poly.clone();
            for _ in 0..4000 {
                let u = [rng.next_f64(), rng.next_f64()];
                let spread = [
                    3.0 * (hi[0] - lo[0]).max(1.0),
                    3.0 * (hi[1] - lo[1]).max(1.0),
                ];
                pts.push([
                    lo[0] - spread[0] / 3.0 + u[0] * spread[0],
                    lo[1] - spread[1] / 3.0 + u[1] * spread[1],
                ]);
            }
            for k in 0..=ix.cols {
                pts.push([lo[0] + k as f64 * ix.cell_m, lo[1] + 0.5 * ix.cell_m]);
            }
            pts.push([1e6, -1e6]);
            for p in pts {
                let want = project_on_closed(poly, p).unwrap();
                let got = ix.project(p);
                assert_eq!(
                    (want.0.to_bits(), want.1.to_bits(), want.2.to_bits()),
                    (got.0.to_bits(), got.1.to_bits(), got.2.to_bits()),
                    "{p:?}: {want:?} vs {got:?}"
                );
            }
        }
        assert!(FrontIndex::new(&[[0.0, 0.0]]).is_none());
        assert!(FrontIndex::new(&[[0.0, 0.0], [f64::NAN, 1.0]]).is_none());
    }

    #[test]
    fn bunched_points_have_a_large_gap_and_off_front_points_a_distance() {
        let poly = ellipse_polyline(&circle(), ELLIPSE_SAMPLES);
        let pts = [[12.0, 0.0], [0.0, 8.0]];
        let fit = front_fit(&poly, None, &pts).unwrap();
        assert!((fit.distance_mean_m - 2.0).abs() < 1e-3, "{fit:?}");
        // Quarter circle apart: the big gap is 3/4 of the perimeter, the even gap 1/2.
        assert!((fit.gap_ratio_max - 1.5).abs() < 1e-3, "{fit:?}");
    }
}
