//! IPS: a cubic spline through the smoothed points, parameterised by arc length.
//!
//! The curve is a natural cubic spline (C2: position, heading and curvature continuous) in the chord-length
//! parameter, one cubic per piece and per axis. Arc length is integrated per piece with Gauss-Legendre
//! quadrature on a small table, and inverted by Newton steps, so that [`Spline::sample`] takes an arc
//! length. A piece may be forced straight ([`Spline::straighten`]), the planner's last resort when
//! reinserted points cannot keep a curved piece off an obstacle.

/// Sub-intervals per piece in the arc-length table.
const TABLE: usize = 8;
/// 5-point Gauss-Legendre nodes and weights on [-1, 1].
const GAUSS: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// A point of the path with its tangent heading and signed curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// Position (the spline's frame and unit).
    pub x: f64,
    /// Position.
    pub y: f64,
    /// Arc length from the start.
    pub s: f64,
    /// Tangent heading, rad.
    pub heading_rad: f64,
    /// Signed curvature, 1 / unit (positive turning left).
    pub curvature: f64,
}

/// Why no spline could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SplineError {
    /// Fewer than two distinct points.
    #[error("a spline needs two distinct points, got {0}")]
    TooFewPoints(usize),
    /// A point is not finite.
    #[error("point {0} is not finite")]
    NotFinite(usize),
}

/// One cubic per axis on t in [0, h]: p(t) = a + b t + c t² + d t³.
#[derive(Debug, Clone, Copy)]
struct Piece {
    h: f64,
    x: [f64; 4],
    y: [f64; 4],
    /// Arc length at the piece start.
    s0: f64,
    /// Cumulative arc length at t = h k / TABLE, k = 0..=TABLE (from the piece start).
    table: [f64; TABLE + 1],
}

fn eval(c: &[f64; 4], t: f64) -> (f64, f64, f64) {
    (
        c[0] + t * (c[1] + t * (c[2] + t * c[3])),
        c[1] + t * (2.0 * c[2] + 3.0 * t * c[3]),
        2.0 * c[2] + 6.0 * t * c[3],
    )
}

impl Piece {
    fn speed(&self, t: f64) -> f64 {
        eval(&self.x, t).1.hypot(eval(&self.y, t).1)
    }

    fn integrate(&self, t0: f64, t1: f64) -> f64 {
        let (m, r) = ((t0 + t1) / 2.0, (t1 - t0) / 2.0);
        GAUSS
            .iter()
            .map(|(u, w)| w * self.speed(m + r * u))
            .sum::<f64>()
            * r
    }

    fn build_table(&mut self) {
        let dt = self.h / TABLE as f64;
        self.table[0] = 0.0;
        for k in 0..TABLE {
            self.table[k + 1] = self.table[k] + self.integrate(k as f64 * dt, (k + 1) as f64 * dt);
        }
    }

    fn length(&self) -> f64 {
        self.table[TABLE]
    }

    /// The parameter t at arc length `ds` from the piece start.
    fn t_at(&self, ds: f64) -> f64 {
        let ds = ds.clamp(0.0, self.length());
        let k = self.table[1..].partition_point(|&v| v < ds).min(TABLE - 1);
        let dt = self.h / TABLE as f64;
        let (s_a, s_b) = (self.table[k], self.table[k + 1]);
        let t_a = k as f64 * dt;
        let mut t = t_a
            + dt * if s_b > s_a {
                (ds - s_a) / (s_b - s_a)
            } else {
                0.0
            };
        for _ in 0..3 {
            let v = self.speed(t);
            if v < 1e-12 {
                break;
            }
            let err = s_a + self.integrate(t_a, t) - ds;
            t = (t - err / v).clamp(t_a, t_a + dt);
        }
        t
    }
}

/// A C2 cubic spline through points, sampled by arc length.
#[derive(Debug, Clone)]
pub struct Spline {
    pieces: Vec<Piece>,
    knots: Vec<(f64, f64)>,
}

/// Second derivatives of a natural cubic spline through `v` at the parameters with steps `h`
/// (tridiagonal solve, Thomas algorithm).
fn natural_second_derivatives(h: &[f64], v: &[f64]) -> Vec<f64> {
    let n = v.len();
    let mut m = vec![0.0; n];
    if n < 3 {
        return m;
    }
    let (mut diag, mut rhs) = (vec![0.0; n], vec![0.0; n]);
    for i in 1..n - 1 {
        diag[i] = 2.0 * (h[i - 1] + h[i]);
        rhs[i] = 6.0 * ((v[i + 1] - v[i]) / h[i] - (v[i] - v[i - 1]) / h[i - 1]);
    }
    for i in 2..n - 1 {
        let w = h[i - 1] / diag[i - 1];
        diag[i] -= w * h[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    for i in (1..n - 1).rev() {
        m[i] = (rhs[i] - h[i] * m[i + 1]) / diag[i];
    }
    m
}

fn cubic(v0: f64, v1: f64, m0: f64, m1: f64, h: f64) -> [f64; 4] {
    [
        v0,
        (v1 - v0) / h - h * (2.0 * m0 + m1) / 6.0,
        m0 / 2.0,
        (m1 - m0) / (6.0 * h),
    ]
}

impl Spline {
    /// The natural cubic spline through `points` (consecutive duplicates dropped).
    pub fn through(points: &[(f64, f64)]) -> Result<Self, SplineError> {
        if let Some(i) = points
            .iter()
            .position(|p| !(p.0.is_finite() && p.1.is_finite()))
        {
            return Err(SplineError::NotFinite(i));
        }
        let mut knots: Vec<(f64, f64)> = Vec::with_capacity(points.len());
        for &p in points {
            if knots
                .last()
                .is_none_or(|q| (p.0 - q.0).hypot(p.1 - q.1) > 1e-9)
            {
                knots.push(p);
            }
        }
        if knots.len() < 2 {
            return Err(SplineError::TooFewPoints(knots.len()));
        }
        let h: Vec<f64> = knots
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .collect();
        let xs: Vec<f64> = knots.iter().map(|p| p.0).collect();
        let ys: Vec<f64> = knots.iter().map(|p| p.1).collect();
        let (mx, my) = (
            natural_second_derivatives(&h, &xs),
            natural_second_derivatives(&h, &ys),
        );
        let pieces = (0..h.len())
            .map(|i| Piece {
                h: h[i],
                x: cubic(xs[i], xs[i + 1], mx[i], mx[i + 1], h[i]),
                y: cubic(ys[i], ys[i + 1], my[i], my[i + 1], h[i]),
                s0: 0.0,
                table: [0.0; TABLE + 1],
            })
            .collect();
        let mut spline = Self { pieces, knots };
        spline.measure();
        Ok(spline)
    }

    fn measure(&mut self) {
        let mut s = 0.0;
        for p in &mut self.pieces {
            p.build_table();
            p.s0 = s;
            s += p.length();
        }
    }

    /// Makes piece `i` the straight segment between its knots (C0 there; the last resort against an
    /// obstacle the curve would clip).
    pub fn straighten(&mut self, i: usize) {
        let (a, b) = (self.knots[i], self.knots[i + 1]);
        let p = &mut self.pieces[i];
        p.x = [a.0, (b.0 - a.0) / p.h, 0.0, 0.0];
        p.y = [a.1, (b.1 - a.1) / p.h, 0.0, 0.0];
        self.measure();
    }

    /// Total arc length.
    pub fn length(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.s0 + p.length())
    }

    /// Number of pieces (knots - 1).
    pub fn piece_count(&self) -> usize {
        self.pieces.len()
    }

    /// Arc-length range of piece `i`.
    pub fn piece_range(&self, i: usize) -> (f64, f64) {
        let p = &self.pieces[i];
        (p.s0, p.s0 + p.length())
    }

    /// The knots the spline passes through.
    pub fn knots(&self) -> &[(f64, f64)] {
        &self.knots
    }

    /// The point at arc length `s` (clamped to [0, length]).
    pub fn sample(&self, s: f64) -> PathPoint {
        let s = s.clamp(0.0, self.length());
        let i = self
            .pieces
            .partition_point(|p| p.s0 + p.length() < s)
            .min(self.pieces.len() - 1);
        let p = &self.pieces[i];
        let t = p.t_at(s - p.s0);
        let (x, dx, ddx) = eval(&p.x, t);
        let (y, dy, ddy) = eval(&p.y, t);
        let v = dx.hypot(dy);
        PathPoint {
            x,
            y,
            s,
            heading_rad: dy.atan2(dx),
            curvature: if v > 1e-12 {
                (dx * ddy - dy * ddx) / (v * v * v)
            } else {
                0.0
            },
        }
    }

    /// Points every `step` of arc length from `s0` to `s1`, both ends included.
    pub fn sample_range(&self, s0: f64, s1: f64, step: f64) -> Vec<PathPoint> {
        let n = (((s1 - s0) / step).ceil().max(1.0)) as usize;
        (0..=n)
            .map(|k| self.sample(s0 + (s1 - s0) * k as f64 / n as f64))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_points_give_a_straight_unit_speed_line() {
        let s = Spline::through(&[(0.0, 0.0), (1.0, 0.0), (3.0, 0.0)]).unwrap();
        assert!((s.length() - 3.0).abs() < 1e-9);
        let p = s.sample(2.2);
        assert!((p.x - 2.2).abs() < 1e-9 && p.y.abs() < 1e-12, "{p:?}");
        assert!(p.heading_rad.abs() < 1e-12 && p.curvature.abs() < 1e-9);
    }

    #[test]
    fn circle_points_give_the_circle_curvature_and_arc_length() {
        let r = 5.0;
        let pts: Vec<_> = (0..=24)
            .map(|k| {
                let a = std::f64::consts::PI * k as f64 / 24.0;
                (r * a.cos(), r * a.sin())
            })
            .collect();
        let s = Spline::through(&pts).unwrap();
        // Half circle: length π r within the chordal approximation.
        assert!(
            (s.length() - std::f64::consts::PI * r).abs() < 0.01,
            "{}",
            s.length()
        );
        let mid = s.sample(s.length() / 2.0);
        assert!((mid.curvature - 1.0 / r).abs() < 0.01, "{mid:?}");
        assert!((mid.x.hypot(mid.y) - r).abs() < 1e-3);
        // Arc-length parameterisation: consecutive samples equally spaced.
        let samples = s.sample_range(0.0, s.length(), 0.1);
        for w in samples.windows(2) {
            let d = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            assert!((d - (w[1].s - w[0].s)).abs() < 1e-4, "{d}");
        }
    }

    #[test]
    fn passes_through_knots_and_straightens() {
        let pts = [(0.0, 0.0), (2.0, 1.0), (4.0, -1.0), (6.0, 0.0)];
        let mut s = Spline::through(&pts).unwrap();
        for (i, knot) in pts.iter().enumerate().take(s.piece_count()) {
            let p = s.sample(s.piece_range(i).0);
            assert!((p.x - knot.0).abs() < 1e-6 && (p.y - knot.1).abs() < 1e-6);
        }
        s.straighten(1);
        let (a, b) = s.piece_range(1);
        assert!((b - a - 8f64.sqrt()).abs() < 1e-9);
        let m = s.sample((a + b) / 2.0);
        assert!((m.x - 3.0).abs() < 1e-6 && m.y.abs() < 1e-6, "{m:?}");
        assert_eq!(
            Spline::through(&[(1.0, 1.0), (1.0, 1.0)]).unwrap_err(),
            SplineError::TooFewPoints(1)
        );
        assert_eq!(
            Spline::through(&[(0.0, f64::NAN)]).unwrap_err(),
            SplineError::NotFinite(0)
        );
    }
}
