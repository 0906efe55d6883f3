//! Rates of spread of an elliptical fire (Anderson 1983; Alexander 1985; Richards 1990).
//!
//! Under uniform fuel, slope and wind a fire from a point grows an ellipse whose shape is set
//! by the wind alone (through the length-to-breadth ratio) and whose size is set by the head
//! rate of spread R. Everything else (back rate, flank rate, the Huygens wavelet) follows.

use firefleet_common::scenario::Fire;

/// Wind speed above which Anderson's fit is not trusted, m/s; faster winds are clamped.
pub const LB_WIND_CAP_MPS: f64 = 8.0;

/// Length-to-breadth ratio of a wind-driven fire ellipse, Anderson (1983):
/// `LB = 0.936·e^(0.2566·U) + 0.461·e^(−0.1548·U) − 0.397`, `U` the mid-flame wind in m/s,
/// clamped to `[0, 8]` m/s (the range of the data the fit came from). `LB(0) = 1`: without
/// wind the fire grows a circle.
pub fn length_to_breadth(wind_mps: f64) -> f64 {
    let u = if wind_mps.is_finite() {
        wind_mps.clamp(0.0, LB_WIND_CAP_MPS)
    } else {
        0.0
    };
    let lb = 0.936 * (0.2566 * u).exp() + 0.461 * (-0.1548 * u).exp() - 0.397;
    // The fit gives 1 + O(1e-16) at U = 0; an ellipse is never narrower than a circle.
    lb.max(1.0)
}

/// Head-to-back ratio from the length-to-breadth ratio (Alexander 1985, as used in FARSITE):
/// `HB = (LB + √(LB²−1)) / (LB − √(LB²−1))`.
pub fn head_to_back(lb: f64) -> f64 {
    let s = (lb * lb - 1.0).max(0.0).sqrt();
    (lb + s) / (lb - s)
}

/// The three rates of spread of an elliptical fire and the direction it is pushed toward.
///
/// With `b = (R + R_b)/2`, `c = (R − R_b)/2` and flank rate `a`, a point ignition covers after
/// `t` seconds the ellipse `x'²/(a·t)² + (y' − c·t)²/(b·t)² ≤ 1` (`x'` across, `y'` along θ).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpreadRates {
    /// Head (maximum) rate of spread R, m/s.
    pub head_mps: f64,
    /// Back rate of spread R_b (against the wind), m/s.
    pub back_mps: f64,
    /// Flank rate a (semi-minor axis growth rate), m/s.
    pub flank_mps: f64,
    /// Direction of maximum spread, radians clockwise from +y (a compass bearing): the spread
    /// unit vector is `(sin θ, cos θ)`.
    pub theta_rad: f64,
}

impl SpreadRates {
    /// Rates from a scenario's fire: head rate as given, LB from the wind speed (m/s), the
    /// back rate from the head-to-back ratio, the flank rate `a = b/LB`.
    pub fn from_fire(fire: &Fire) -> Self {
        Self::new(
            fire.head_rate_mps,
            fire.wind_speed_mps,
            fire.wind_dir_deg.to_radians(),
        )
    }

    /// Rates from the head rate R (m/s), the mid-flame wind speed (m/s) and the direction of
    /// maximum spread θ (radians clockwise from +y).
    pub fn new(head_mps: f64, wind_mps: f64, theta_rad: f64) -> Self {
        let lb = length_to_breadth(wind_mps);
        let back_mps = head_mps / head_to_back(lb);
        let b = 0.5 * (head_mps + back_mps);
        SpreadRates {
            head_mps,
            back_mps,
            flank_mps: b / lb,
            theta_rad,
        }
    }

    /// Semi-major axis growth rate `b = (R + R_b)/2`, m/s.
    pub fn b(&self) -> f64 {
        0.5 * (self.head_mps + self.back_mps)
    }

    /// Centre offset rate `c = (R − R_b)/2`, m/s: the ellipse centre drifts downwind this fast.
    pub fn c(&self) -> f64 {
        0.5 * (self.head_mps - self.back_mps)
    }

    /// Semi-minor axis growth rate (the flank rate), m/s.
    pub fn a(&self) -> f64 {
        self.flank_mps
    }

    /// Spread unit vector `(sin θ, cos θ)` in world (x east, y north) coordinates.
    pub fn direction(&self) -> [f64; 2] {
        [self.theta_rad.sin(), self.theta_rad.cos()]
    }

    /// Radius per second of the Huygens wavelet in a direction `psi_rad` away from θ (either
    /// sense: the wavelet is symmetric about θ), m/s. This is the distance from the source to
    /// the boundary of `x'²/a² + (y' − c)²/b² = 1` along `(sin ψ, cos ψ)`:
    /// with `S = sin²ψ/a² + cos²ψ/b²`,
    /// `r(ψ) = [c·cosψ/b² + √((c·cosψ/b²)² + S·(1 − c²/b²))] / S`, so `r(0) = R`, `r(π) = R_b`.
    /// Returns 0 for a fire that does not spread (`R = 0`).
    pub fn rate_in_direction(&self, psi_rad: f64) -> f64 {
        let (a, b, c) = (self.a(), self.b(), self.c());
        if a <= 0.0 || b <= 0.0 {
            return 0.0;
        }
        let (s, co) = psi_rad.sin_cos();
        let ss = s * s / (a * a) + co * co / (b * b);
        let k = c * co / (b * b);
        let disc = k * k + ss * (1.0 - c * c / (b * b));
        (k + disc.max(0.0).sqrt()) / ss
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole chain at a mid wind, against values computed by hand (to 5 digits) so that a
    /// wrong head-to-back ratio, a swapped a/b or a lost factor cannot pass:
    /// U = 4 m/s: 0.2566·4 = 1.0264, e^1.0264 = 2.79099, ·0.936 = 2.61237; −0.1548·4 = −0.6192,
    /// e^−0.6192 = 0.53838, ·0.461 = 0.24819; LB = 2.61237 + 0.24819 − 0.397 = 2.46356.
    /// √(LB² − 1) = 2.25148, HB = 4.71504/0.21208 = 22.232. R = 0.5 m/s: R_b = R/HB = 0.022490,
    /// b = (R + R_b)/2 = 0.261245, c = (R − R_b)/2 = 0.238755, a = b/LB = 0.106043.
    #[test]
    fn the_spread_rate_chain_matches_hand_computed_values() {
        let close = |x: f64, want: f64| (x - want).abs() <= 2e-5 * want.abs().max(1e-3);
        let lb = length_to_breadth(4.0);
        assert!(close(lb, 2.46356), "LB {lb}");
        assert!(close(head_to_back(lb), 22.232), "HB {}", head_to_back(lb));
        let r = SpreadRates::new(0.5, 4.0, 0.0);
        assert!(close(r.back_mps, 0.022490), "R_b {}", r.back_mps);
        assert!(close(r.b(), 0.261245), "b {}", r.b());
        assert!(close(r.c(), 0.238755), "c {}", r.c());
        assert!(close(r.a(), 0.106043), "a {}", r.a());
        assert!(close(r.flank_mps, 0.106043));
        // Head and back rates are what the Huygens wavelet reaches straight ahead and behind.
        assert!(close(r.rate_in_direction(0.0), 0.5));
        assert!(close(r.rate_in_direction(std::f64::consts::PI), 0.022490));
    }

    /// LB(0) = 1 (no wind: a circle), LB grows with wind and is clamped at 8 m/s.
    #[test]
    fn length_to_breadth_is_one_without_wind_and_capped() {
        assert!((length_to_breadth(0.0) - 1.0).abs() < 1e-12);
        assert!(length_to_breadth(3.0) > length_to_breadth(1.0));
        assert_eq!(length_to_breadth(8.0), length_to_breadth(20.0));
        // Anderson's fit at 8 m/s (hand-computed: 0.936e^2.0528 + 0.461e^-1.2384 − 0.397).
        assert!((length_to_breadth(8.0) - 7.0279).abs() < 1e-3);
    }

    /// r(0) is the head rate and r(π) the back rate (to 1e-12 relative), for several winds.
    #[test]
    fn rate_at_head_and_back() {
        for wind in [0.0, 1.0, 3.0, 6.0, 8.0] {
            let r = SpreadRates::new(0.7, wind, 0.3);
            assert!((r.rate_in_direction(0.0) - r.head_mps).abs() < 1e-12 * r.head_mps);
            let back = r.rate_in_direction(std::f64::consts::PI);
            assert!(
                (back - r.back_mps).abs() < 1e-12 * r.head_mps,
                "{back} {r:?}"
            );
            // No wind: a circle of radius R, so the back rate equals the head rate.
            if wind == 0.0 {
                assert!((r.back_mps - r.head_mps).abs() < 1e-12);
                assert!((r.flank_mps - r.head_mps).abs() < 1e-12);
            }
        }
    }

    /// In every direction r(ψ)·(sinψ, cosψ) lies on the unit-time Huygens ellipse
    /// x'²/a² + (y'−c)²/b² = 1 (residual < 1e-12).
    #[test]
    fn rate_reaches_the_huygens_ellipse() {
        let r = SpreadRates::new(1.3, 4.0, 1.0);
        let (a, b, c) = (r.a(), r.b(), r.c());
        for i in 0..360 {
            let psi = (i as f64).to_radians();
            let rho = r.rate_in_direction(psi);
            let (x, y) = (rho * psi.sin(), rho * psi.cos());
            let q = x * x / (a * a) + (y - c) * (y - c) / (b * b);
            assert!((q - 1.0).abs() < 1e-12, "psi {i}° q {q}");
        }
    }
}
