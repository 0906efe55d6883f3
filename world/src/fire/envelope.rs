//! Richards' (1990) elliptical envelope model on vertex polygons — the front model inside
//! FARSITE — with the paper's misprints corrected (`docs/design.md` §3).
//!
//! Each front vertex moves to the point of its own Huygens wavelet (the unit-time ellipse of
//! [`SpreadRates`]) whose outward normal matches the front's, so under uniform conditions a
//! point ignition grows exactly the closed-form ellipse: semi-axes `b·t` along θ and `a·t`
//! across, centre drifting `c·t` downwind.

use super::spread::SpreadRates;

/// Hard cap on the vertices of one polygon, so a long run cannot grow without bound: past it
/// no vertices are inserted and the spacing simply grows.
pub const MAX_VERTICES_PER_POLYGON: usize = 20_000;
/// No vertices are removed below this count, so a tiny initial circle stays a polygon.
pub const MIN_VERTICES_PER_POLYGON: usize = 12;

/// The fire front: one closed counter-clockwise polygon per ignition (collisions of two
/// polygons are not merged).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvelopeFront {
    polygons: Vec<Vec<[f64; 2]>>,
    vertex_spacing_m: f64,
}

impl EnvelopeFront {
    /// A small counter-clockwise circle of radius `initial_radius_m` around each ignition
    /// point, its vertices about `vertex_spacing_m` apart (at least
    /// [`MIN_VERTICES_PER_POLYGON`]). Non-finite points are skipped.
    pub fn ignite(points: &[[f64; 2]], initial_radius_m: f64, vertex_spacing_m: f64) -> Self {
        let r0 = if initial_radius_m > 0.0 {
            initial_radius_m
        } else {
            1.0
        };
        let spacing = if vertex_spacing_m > 0.0 {
            vertex_spacing_m
        } else {
            r0
        };
        let n = ((std::f64::consts::TAU * r0 / spacing).ceil() as usize)
            .clamp(MIN_VERTICES_PER_POLYGON, MAX_VERTICES_PER_POLYGON);
        let polygons = points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .map(|p| {
                (0..n)
                    .map(|k| {
                        let phi = std::f64::consts::TAU * k as f64 / n as f64;
                        [p[0] + r0 * phi.cos(), p[1] + r0 * phi.sin()]
                    })
                    .collect()
            })
            .collect();
        EnvelopeFront {
            polygons,
            vertex_spacing_m: spacing,
        }
    }

    /// Moves every vertex by its Richards velocity `(X_t, Y_t)·dt_s` (explicit Euler, all
    /// velocities from the old positions), then re-spaces the vertices: a vertex is inserted
    /// where two are more than 1.5× the target spacing apart, one removed where less than
    /// 0.5×.
    pub fn step(&mut self, rates: &SpreadRates, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let (sin_t, cos_t) = rates.theta_rad.sin_cos();
        let (a, b, c) = (rates.a(), rates.b(), rates.c());
        let (a2, b2) = (a * a, b * b);
        for poly in &mut self.polygons {
            let n = poly.len();
            if n < 3 {
                continue;
            }
            let moved: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let prev = poly[(i + n - 1) % n];
                    let next = poly[(i + 1) % n];
                    // Central-difference tangent; for a CCW polygon (y_s, −x_s) is outward.
                    let (xs, ys) = (0.5 * (next[0] - prev[0]), 0.5 * (next[1] - prev[1]));
                    let aa = xs * sin_t + ys * cos_t;
                    let bb = xs * cos_t - ys * sin_t;
                    let d = (a2 * aa * aa + b2 * bb * bb).sqrt();
                    let p = poly[i];
                    if d.is_nan() || d <= 0.0 {
                        // Coincident neighbours: no normal; only the drift is defined.
                        return [p[0] + c * sin_t * dt_s, p[1] + c * cos_t * dt_s];
                    }
                    let xt = (a2 * cos_t * aa - b2 * sin_t * bb) / d + c * sin_t;
                    let yt = (-a2 * sin_t * aa - b2 * cos_t * bb) / d + c * cos_t;
                    [p[0] + xt * dt_s, p[1] + yt * dt_s]
                })
                .collect();
            *poly = moved;
            respace(poly, self.vertex_spacing_m);
        }
    }

    pub fn polygons(&self) -> &[Vec<[f64; 2]>] {
        &self.polygons
    }

    /// Every vertex of every polygon.
    pub fn vertices(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.polygons.iter().flat_map(|p| p.iter().copied())
    }

    pub fn vertex_count(&self) -> usize {
        self.polygons.iter().map(Vec::len).sum()
    }

    /// Target vertex spacing, m.
    pub fn vertex_spacing_m(&self) -> f64 {
        self.vertex_spacing_m
    }

    /// Shortest distance from `p` to any polygon edge, m (`f64::INFINITY` with no front).
    pub fn distance_to_front_m(&self, p: [f64; 2]) -> f64 {
        let mut best2 = f64::INFINITY;
        for poly in &self.polygons {
            let n = poly.len();
            for i in 0..n {
                let (s, e) = (poly[i], poly[(i + 1) % n]);
                let (ex, ey) = (e[0] - s[0], e[1] - s[1]);
                let (px, py) = (p[0] - s[0], p[1] - s[1]);
                let len2 = ex * ex + ey * ey;
                let t = if len2 > 0.0 {
                    ((px * ex + py * ey) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (dx, dy) = (px - t * ex, py - t * ey);
                best2 = best2.min(dx * dx + dy * dy);
            }
        }
        best2.sqrt()
    }

    /// Burnt area enclosed by the front, m² (shoelace sum over the CCW polygons).
    pub fn area_m2(&self) -> f64 {
        self.polygons
            .iter()
            .map(|poly| {
                let n = poly.len();
                0.5 * (0..n)
                    .map(|i| {
                        let (p, q) = (poly[i], poly[(i + 1) % n]);
                        p[0] * q[1] - q[0] * p[1]
                    })
                    .sum::<f64>()
            })
            .sum()
    }
}

/// Keeps the spacing of a closed polygon's vertices within [0.5, 1.5]× `spacing_m`.
///
/// Insertion uses the four-point subdivision midpoint `(−p₀ + 9p₁ + 9p₂ − p₃)/16` rather than
/// the chord midpoint, so new vertices sit on the curved front instead of cutting inside it.
fn respace(poly: &mut Vec<[f64; 2]>, spacing_m: f64) {
    let dist2 = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
    // Removal: walk once, dropping a vertex too close to the last one kept.
    let min2 = (0.5 * spacing_m).powi(2);
    if poly.len() > MIN_VERTICES_PER_POLYGON {
        let mut kept: Vec<[f64; 2]> = Vec::with_capacity(poly.len());
        let mut excess = poly.len() - MIN_VERTICES_PER_POLYGON;
        for (i, &p) in poly.iter().enumerate() {
            let too_close = kept.last().is_some_and(|&l| dist2(l, p) < min2)
                || (i + 1 == poly.len() && kept.first().is_some_and(|&f| dist2(f, p) < min2));
            if too_close && excess > 0 {
                excess -= 1;
            } else {
                kept.push(p);
            }
        }
        *poly = kept;
    }
    // Insertion: a vertex in every long edge, repeated (a few passes at most) in case an
    // edge outgrew several spacings in one step.
    let max2 = (1.5 * spacing_m).powi(2);
    for _ in 0..8 {
        let n = poly.len();
        if !(4..MAX_VERTICES_PER_POLYGON).contains(&n) {
            return;
        }
        let mut out: Vec<[f64; 2]> = Vec::with_capacity(n + n / 4);
        for i in 0..n {
            let p1 = poly[i];
            let p2 = poly[(i + 1) % n];
            out.push(p1);
            // `n − i` = the vertices still to copy plus this one new vertex.
            if dist2(p1, p2) > max2 && out.len() + (n - i) <= MAX_VERTICES_PER_POLYGON {
                let p0 = poly[(i + n - 1) % n];
                let p3 = poly[(i + 2) % n];
                out.push([
                    (-p0[0] + 9.0 * p1[0] + 9.0 * p2[0] - p3[0]) / 16.0,
                    (-p0[1] + 9.0 * p1[1] + 9.0 * p2[1] - p3[1]) / 16.0,
                ]);
            }
        }
        let inserted = out.len() > n;
        *poly = out;
        if !inserted {
            return;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Grows a point ignition for `t_s` with 1 s steps: R = 1 m/s, 3 m/s wind, r0 = 1 m,
    /// 2 m vertex spacing.
    pub(crate) fn grown_front(theta_deg: f64, t_s: f64) -> (EnvelopeFront, SpreadRates) {
        let rates = SpreadRates::new(1.0, 3.0, theta_deg.to_radians());
        let mut front = EnvelopeFront::ignite(&[[30.0, -20.0]], 1.0, 2.0);
        for _ in 0..(t_s as usize) {
            front.step(&rates, 1.0);
        }
        (front, rates)
    }

    /// Relative radial deviation `|√Q − 1|` of `p` from the ellipse with centre `c`, semi-axis
    /// `along` on the unit vector `d` and `across` perpendicular to it.
    fn radial_deviation(p: [f64; 2], c: [f64; 2], d: [f64; 2], along: f64, across: f64) -> f64 {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        let u = dx * d[0] + dy * d[1];
        let v = -dx * d[1] + dy * d[0];
        ((u / along).powi(2) + (v / across).powi(2)).sqrt() - 1.0
    }

    /// After 100 s every vertex of a point ignition's front lies on the analytic ellipse
    /// (semi-axes b·T + r0 along θ, a·T + r0 across, centre c·T downwind of the ignition)
    /// within 1 % radially, for wind toward 0° and toward 120°; the polygon stays CCW and its
    /// spacing within [0.5, 1.5]× target.
    #[test]
    fn point_ignition_grows_the_analytic_ellipse() {
        let t = 100.0;
        for theta_deg in [0.0, 120.0] {
            let (front, r) = grown_front(theta_deg, t);
            let d = r.direction();
            let centre = [30.0 + r.c() * t * d[0], -20.0 + r.c() * t * d[1]];
            let (along, across) = (r.b() * t + 1.0, r.a() * t + 1.0);
            let worst = front
                .vertices()
                .map(|p| radial_deviation(p, centre, d, along, across).abs())
                .fold(0.0, f64::max);
            println!(
                "θ {theta_deg}°: {} vertices, max radial deviation {worst:.5}",
                front.vertex_count()
            );
            assert!(worst < 0.01, "front off the ellipse by {worst}");
            assert!(front.area_m2() > 0.0, "polygon not CCW");
            let area = std::f64::consts::PI * along * across;
            assert!((front.area_m2() - area).abs() / area < 0.01);
            let poly = &front.polygons()[0];
            for i in 0..poly.len() {
                let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
                let s = (p[0] - q[0]).hypot(p[1] - q[1]);
                assert!((1.0 - 1e-9..=3.0 + 1e-9).contains(&s), "spacing {s}");
            }
        }
    }

    /// Without wind the front is a circle of radius R·T + r0 (within 0.5 %).
    #[test]
    fn no_wind_grows_a_circle() {
        let rates = SpreadRates::new(0.5, 0.0, 0.0);
        let mut front = EnvelopeFront::ignite(&[[0.0, 0.0]], 2.0, 1.0);
        for _ in 0..200 {
            front.step(&rates, 0.5);
        }
        for p in front.vertices() {
            let rad = p[0].hypot(p[1]);
            assert!((rad - 52.0).abs() / 52.0 < 0.005, "radius {rad}");
        }
    }

    /// Distance to the front: 0 on a vertex, the radial gap for a point at the centre of a
    /// circle, and the vertex cap holds.
    #[test]
    fn distance_and_cap() {
        let front = EnvelopeFront::ignite(&[[5.0, 5.0]], 10.0, 0.5);
        let v = front.polygons()[0][3];
        assert!(front.distance_to_front_m(v) < 1e-12);
        let d = front.distance_to_front_m([5.0, 5.0]);
        assert!((d - 10.0).abs() < 0.01, "{d}");
        let rates = SpreadRates::new(5.0, 0.0, 0.0);
        let mut big = EnvelopeFront::ignite(&[[0.0, 0.0]], 1.0, 0.01);
        for _ in 0..20 {
            big.step(&rates, 10.0);
        }
        assert!(big.polygons()[0].len() <= MAX_VERTICES_PER_POLYGON);
    }
}
