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
/// total perimeter). `None` for fewer than two vertices.
pub fn project_on_closed(poly: &[[f64; 2]], p: [f64; 2]) -> Option<(f64, f64, f64)> {
    if poly.len() < 2 {
        return None;
    }
    let mut best = (f64::INFINITY, 0.0);
    let mut arc = 0.0;
    for k in 0..poly.len() {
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
        let len = len2.sqrt();
        if d < best.0 {
            best = (d, arc + t * len);
        }
        arc += len;
    }
    Some((best.0, best.1, arc))
}

/// How the UAVs sit on the front: mean and max distance to it, and the largest gap between
/// neighbours along it divided by the even gap (1.0 = perfectly even; N UAVs, perimeter/N).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrontFit {
    pub distance_mean_m: f64,
    pub distance_max_m: f64,
    pub gap_ratio_max: f64,
}

pub fn front_fit(poly: &[[f64; 2]], points: &[[f64; 2]]) -> Option<FrontFit> {
    if points.is_empty() {
        return None;
    }
    let mut arcs = Vec::with_capacity(points.len());
    let (mut sum, mut max, mut perimeter) = (0.0, 0.0f64, 0.0);
    for p in points {
        let (d, s, per) = project_on_closed(poly, *p)?;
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
        let fit = front_fit(&poly, &pts).unwrap();
        assert!(fit.distance_max_m < 1e-3, "{fit:?}");
        assert!((fit.gap_ratio_max - 1.0).abs() < 1e-3, "{fit:?}");
    }

    #[test]
    fn bunched_points_have_a_large_gap_and_off_front_points_a_distance() {
        let poly = ellipse_polyline(&circle(), ELLIPSE_SAMPLES);
        let pts = [[12.0, 0.0], [0.0, 8.0]];
        let fit = front_fit(&poly, &pts).unwrap();
        assert!((fit.distance_mean_m - 2.0).abs() < 1e-3, "{fit:?}");
        // Quarter circle apart: the big gap is 3/4 of the perimeter, the even gap 1/2.
        assert!((fit.gap_ratio_max - 1.5).abs() < 1e-3, "{fit:?}");
    }
}
