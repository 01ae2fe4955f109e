//! Building a subproblem's data: quadratic costs as sums of weighted squared affine residuals, and
//! constraint rows grouped by cone, in the row-major dense form [`crate::qp::ConicQp`] takes.

use crate::qp::Cone;

/// ½ xᵀPx + qᵀx accumulated from terms w ‖c + Gx‖².
#[derive(Debug, Clone)]
pub struct Cost {
    n: usize,
    /// Row-major n × n.
    pub p: Vec<f64>,
    /// n.
    pub q: Vec<f64>,
}

impl Cost {
    /// A zero cost on `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            p: vec![0.0; n * n],
            q: vec![0.0; n],
        }
    }

    /// Adds w (c + g·x)² for one residual given as sparse coefficients `g` (index, value).
    pub fn square(&mut self, w: f64, c: f64, g: &[(usize, f64)]) {
        for &(i, gi) in g {
            self.q[i] += 2.0 * w * gi * c;
            for &(j, gj) in g {
                self.p[i * self.n + j] += 2.0 * w * gi * gj;
            }
        }
    }

    /// Adds a linear term v·x_i.
    pub fn linear(&mut self, i: usize, v: f64) {
        self.q[i] += v;
    }
}

/// Constraint rows Ax + s = b, s in the cones, in order.
#[derive(Debug, Clone, Default)]
pub struct Rows {
    n: usize,
    /// Row-major m × n.
    pub a: Vec<f64>,
    /// m.
    pub b: Vec<f64>,
    /// The cones, in row order.
    pub cones: Vec<Cone>,
}

impl Rows {
    /// No rows yet, on `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            ..Default::default()
        }
    }

    fn push_row(&mut self, coeffs: &[(usize, f64)], b: f64) {
        let start = self.a.len();
        self.a.resize(start + self.n, 0.0);
        for &(i, v) in coeffs {
            self.a[start + i] += v;
        }
        self.b.push(b);
    }

    /// g·x ≥ lower (as s = g·x − lower ≥ 0).
    pub fn at_least(&mut self, g: &[(usize, f64)], lower: f64) {
        let neg: Vec<(usize, f64)> = g.iter().map(|&(i, v)| (i, -v)).collect();
        self.push_row(&neg, -lower);
        self.cones.push(Cone::Nonnegative(1));
    }

    /// ‖(x_i, x_j)‖ ≤ t₀ + t·x as a second-order cone of three rows.
    pub fn norm2_at_most(&mut self, (i, j): (usize, usize), t0: f64, t: &[(usize, f64)]) {
        let neg: Vec<(usize, f64)> = t.iter().map(|&(k, v)| (k, -v)).collect();
        self.push_row(&neg, t0);
        self.push_row(&[(i, -1.0)], 0.0);
        self.push_row(&[(j, -1.0)], 0.0);
        self.cones.push(Cone::SecondOrder(3));
    }

    /// Rows so far.
    pub fn len(&self) -> usize {
        self.b.len()
    }

    /// True when there is no row.
    pub fn is_empty(&self) -> bool {
        self.b.is_empty()
    }
}
