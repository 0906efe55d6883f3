//! Fitting the ellipse the track task's control law needs (paper eq. 26) to the fire front.
//!
//! The control law shapes the swarm to an ellipse `(x_c, y_c, e, f, α)`; the world fits one
//! to the front's vertices every tick. A direct algebraic least-squares conic fit is cheap
//! (one 5×5 solve), needs no initial guess and is accurate for the smooth, densely sampled
//! fronts the envelope model produces.
//!
//! Convention: `alpha_rad` is the angle of the `e` (major) axis, counter-clockwise from +x
//! (as eq. 26 is written), in `(−π/2, π/2]`; `e_m ≥ f_m`.

use std::f64::consts::{FRAC_PI_2, PI};

use firefleet_common::FrontEllipse;
use firefleet_common::scenario::EllipseSpec;
use nalgebra::{Matrix2, SMatrix, SVector};

/// Least-squares ellipse through `points`, or `None` when there are fewer than 5 points, a
/// non-finite coordinate, or the best conic is not a real ellipse.
///
/// Method: subtract the centroid and divide by the RMS radius (conditioning: the normal
/// equations mix 4th and 2nd powers of the coordinates), fit
/// `A x² + B xy + C y² + D x + E y = 1` by least squares (the centroid lies inside an
/// ellipse, so the fitted conic never needs to pass through the origin, which this form
/// cannot), require `B² − 4AC < 0`, then convert the conic to centre, semi-axes and angle.
pub fn fit_ellipse(points: &[[f64; 2]]) -> Option<FrontEllipse> {
    if points.len() < 5
        || points
            .iter()
            .any(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(sx, sy), p| (sx + p[0], sy + p[1]));
    let (mx, my) = (mx / n, my / n);
    let rms = (points
        .iter()
        .map(|p| (p[0] - mx).powi(2) + (p[1] - my).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    if !(rms > 0.0 && rms.is_finite()) {
        return None;
    }
    let mut ata = SMatrix::<f64, 5, 5>::zeros();
    let mut atb = SVector::<f64, 5>::zeros();
    for p in points {
        let (x, y) = ((p[0] - mx) / rms, (p[1] - my) / rms);
        let row = SVector::<f64, 5>::new(x * x, x * y, y * y, x, y);
        ata += row * row.transpose();
        atb += row;
    }
    // A (nearly) rank-deficient system means the points do not pin down one conic (e.g. all
    // on a line, or too few distinct points): refuse rather than return an arbitrary one.
    let svd = ata.svd(true, true);
    let (s_max, s_min) = (svd.singular_values.max(), svd.singular_values.min());
    if s_min.is_nan() || s_min <= 1e-12 * s_max {
        return None;
    }
    let sol = svd.solve(&atb, 0.0).ok()?;
    let (a, b, c, d, e) = (sol[0], sol[1], sol[2], sol[3], sol[4]);
    if !sol.iter().all(|v| v.is_finite()) || b * b - 4.0 * a * c >= 0.0 {
        return None;
    }
    // Centre: the gradient of the conic vanishes there.
    let m2 = Matrix2::new(2.0 * a, b, b, 2.0 * c);
    let centre = m2.try_inverse()? * nalgebra::Vector2::new(-d, -e);
    let (x0, y0) = (centre[0], centre[1]);
    // Conic value at the centre minus 1; (p − p0)ᵀ M (p − p0) = −f0 on the ellipse.
    let f0 = 0.5 * (d * x0 + e * y0) - 1.0;
    let eig = Matrix2::new(a, 0.5 * b, 0.5 * b, c).symmetric_eigen();
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    let (s0, s1) = (-f0 / l0, -f0 / l1);
    if !(s0 > 0.0 && s1 > 0.0) {
        return None;
    }
    // Major axis = the smaller eigenvalue's eigenvector.
    let (major_sq, minor_sq, k) = if s0 >= s1 { (s0, s1, 0) } else { (s1, s0, 1) };
    let v = eig.eigenvectors.column(k);
    let alpha = normalise_half_turn(v[1].atan2(v[0]));
    let out = FrontEllipse {
        xc_m: mx + x0 * rms,
        yc_m: my + y0 * rms,
        e_m: major_sq.sqrt() * rms,
        f_m: minor_sq.sqrt() * rms,
        alpha_rad: alpha,
        valid: 1,
        _pad: 0,
    };
    [out.xc_m, out.yc_m, out.e_m, out.f_m, out.alpha_rad]
        .iter()
        .all(|v| v.is_finite())
        .then_some(out)
}

/// A configured static ellipse (degrees, CCW from +x) as the broadcast type (radians).
pub fn ellipse_from_spec(spec: &EllipseSpec) -> FrontEllipse {
    FrontEllipse {
        xc_m: spec.xc_m,
        yc_m: spec.yc_m,
        e_m: spec.e_m,
        f_m: spec.f_m,
        alpha_rad: spec.alpha_deg.to_radians(),
        valid: 1,
        _pad: 0,
    }
}

/// An axis direction modulo π, mapped into `(−π/2, π/2]`.
fn normalise_half_turn(angle_rad: f64) -> f64 {
    let mut a = angle_rad.rem_euclid(PI); // [0, π)
    if a > FRAC_PI_2 {
        a -= PI;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny deterministic LCG giving noise in [−1, 1) (no RNG dependency in tests).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    fn ellipse_points(t: &FrontEllipse, n: usize, noise_m: f64, rng: &mut Lcg) -> Vec<[f64; 2]> {
        let (s, c) = t.alpha_rad.sin_cos();
        (0..n)
            .map(|k| {
                let phi = std::f64::consts::TAU * k as f64 / n as f64;
                let (u, v) = (t.e_m * phi.cos(), t.f_m * phi.sin());
                [
                    t.xc_m + c * u - s * v + noise_m * rng.next(),
                    t.yc_m + s * u + c * v + noise_m * rng.next(),
                ]
            })
            .collect()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        normalise_half_turn(a - b).abs()
    }

    /// 200 points with ±0.5 m uniform noise on a known ellipse (e = 80 m, f = 30 m) give back
    /// the centre within 0.5 m, the axes within 1 % and the angle within 0.5°, for angles
    /// on both sides of the ±π/2 wrap (axis given with either orientation).
    #[test]
    fn recovers_a_noisy_ellipse() {
        let mut rng = Lcg(42);
        for alpha_deg in [25.0, -60.0, 89.5, 100.0, 0.0] {
            let truth = FrontEllipse {
                xc_m: 120.0,
                yc_m: -40.0,
                e_m: 80.0,
                f_m: 30.0,
                alpha_rad: f64::to_radians(alpha_deg),
                valid: 1,
                _pad: 0,
            };
            let fit = fit_ellipse(&ellipse_points(&truth, 200, 0.5, &mut rng)).expect("fit");
            println!("α {alpha_deg}°: {fit:?}");
            assert!((fit.xc_m - truth.xc_m).abs() < 0.5);
            assert!((fit.yc_m - truth.yc_m).abs() < 0.5);
            assert!((fit.e_m / truth.e_m - 1.0).abs() < 0.01);
            assert!((fit.f_m / truth.f_m - 1.0).abs() < 0.01);
            assert!(angle_diff(fit.alpha_rad, truth.alpha_rad) < 0.5f64.to_radians());
            assert!(fit.alpha_rad > -FRAC_PI_2 && fit.alpha_rad <= FRAC_PI_2);
            assert!(fit.e_m >= fit.f_m);
            assert_eq!(fit.valid, 1);
        }
    }

    /// When the ellipse is given with its long axis as f (e < f), the fit still reports the
    /// major axis as e, turned by 90°.
    #[test]
    fn reports_the_major_axis_as_e() {
        let truth = FrontEllipse {
            xc_m: 0.0,
            yc_m: 0.0,
            e_m: 20.0,
            f_m: 50.0,
            alpha_rad: 0.0,
            valid: 1,
            _pad: 0,
        };
        let fit = fit_ellipse(&ellipse_points(&truth, 50, 0.0, &mut Lcg(1))).unwrap();
        assert!((fit.e_m - 50.0).abs() < 1e-6 && (fit.f_m - 20.0).abs() < 1e-6);
        assert!((fit.alpha_rad - FRAC_PI_2).abs() < 1e-9);
    }

    /// The envelope model's front after 100 s fits the analytic ellipse: centre within 0.5 m,
    /// axes within 1 %, major axis along the spread direction within 0.5° (θ = 60° compass
    /// is α = 30° CCW from +x).
    #[test]
    fn recovers_the_envelope_front() {
        let (front, r) = crate::fire::envelope::tests::grown_front(60.0, 100.0);
        let pts: Vec<[f64; 2]> = front.vertices().collect();
        let fit = fit_ellipse(&pts).expect("fit");
        let d = r.direction();
        let (xc, yc) = (30.0 + r.c() * 100.0 * d[0], -20.0 + r.c() * 100.0 * d[1]);
        println!(
            "{fit:?} vs centre ({xc}, {yc}), e {}, f {}",
            r.b() * 100.0 + 1.0,
            r.a() * 100.0 + 1.0
        );
        assert!((fit.xc_m - xc).abs() < 0.5 && (fit.yc_m - yc).abs() < 0.5);
        assert!((fit.e_m / (r.b() * 100.0 + 1.0) - 1.0).abs() < 0.01);
        assert!((fit.f_m / (r.a() * 100.0 + 1.0) - 1.0).abs() < 0.01);
        assert!(angle_diff(fit.alpha_rad, 30f64.to_radians()) < 0.5f64.to_radians());
    }

    /// Too few points, non-finite points, collinear points and a hyperbola are refused.
    #[test]
    fn refuses_non_ellipses() {
        assert!(fit_ellipse(&[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).is_none());
        let line: Vec<[f64; 2]> = (0..20).map(|i| [i as f64, 2.0 * i as f64]).collect();
        assert!(fit_ellipse(&line).is_none());
        let mut nan = line.clone();
        nan[3][0] = f64::NAN;
        assert!(fit_ellipse(&nan).is_none());
        // x² − y² = 1, both branches.
        let hyp: Vec<[f64; 2]> = (-10..=10)
            .flat_map(|i| {
                let y = i as f64 * 0.3;
                let x = (1.0 + y * y).sqrt();
                [[x, y], [-x, y]]
            })
            .collect();
        assert!(fit_ellipse(&hyp).is_none());
    }

    /// The spec's degrees become radians, nothing else changes.
    #[test]
    fn spec_converts_degrees() {
        let spec = EllipseSpec {
            xc_m: 1.0,
            yc_m: 2.0,
            e_m: 30.0,
            f_m: 10.0,
            alpha_deg: 45.0,
        };
        let e = ellipse_from_spec(&spec);
        assert_eq!(
            (e.xc_m, e.yc_m, e.e_m, e.f_m, e.valid),
            (1.0, 2.0, 30.0, 10.0, 1)
        );
        assert!((e.alpha_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    }
}
