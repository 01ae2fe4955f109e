//! One convex subproblem solved with Clarabel: minimise ½ xᵀPx + qᵀx subject to Ax + s = b, s in the
//! cones. The planners' problems are small and fixed in shape, so the matrices keep one pattern: the
//! solver is built on the first solve and later solves only overwrite the values in place (Clarabel's
//! data updates; presolve and zero-dropping off so they stay allowed). P's pattern is its dense upper
//! triangle; A's is the union of the nonzeros seen so far, grown (and the solver rebuilt) only when a
//! solve brings a nonzero outside it — most rows touch a few variables, and a dense A would make
//! every factorisation dense. Clarabel has no warm start; the problems are kept small (move blocking)
//! and scaled to unit order instead.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// A cone of the constraint rows, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cone {
    /// `n` rows with s = b − Ax ≥ 0.
    Nonnegative(usize),
    /// One second-order cone of `n` rows: s₀ ≥ ‖s₁..‖.
    SecondOrder(usize),
}

impl Cone {
    fn rows(self) -> usize {
        match self {
            Cone::Nonnegative(n) | Cone::SecondOrder(n) => n,
        }
    }
}

/// Why a subproblem gave no usable solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Clarabel stopped without a solution: its status, after how many iterations and how long (s).
    #[error("solver status {status} after {iterations} iterations, {:.1} ms", .solve_time_s * 1e3)]
    Status {
        /// Clarabel's status.
        status: String,
        /// Interior-point iterations run.
        iterations: u32,
        /// Clarabel's own solve time, s.
        solve_time_s: f64,
    },
    /// The solution has a non-finite value.
    #[error("non-finite solution")]
    NotFinite,
    /// The problem data has a non-finite value.
    #[error("non-finite problem data in {0}")]
    BadData(&'static str),
    /// Clarabel refused the problem.
    #[error("solver setup failed: {0}")]
    Setup(String),
}

/// Limits of each solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveLimits {
    /// Interior-point iterations at most.
    pub max_iter: u32,
    /// Wall time at most, s.
    pub time_limit_s: f64,
}

/// A solved subproblem.
#[derive(Debug, Clone, PartialEq)]
pub struct Solved {
    /// The minimiser.
    pub x: Vec<f64>,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's solve time, s.
    pub solve_time_s: f64,
}

/// A dense-pattern conic QP of fixed size, reused across solves.
pub struct ConicQp {
    n: usize,
    m: usize,
    cones: Vec<Cone>,
    limits: SolveLimits,
    solver: Option<DefaultSolver<f64>>,
    /// P's upper triangle, column-major values of the dense pattern.
    p_values: Vec<f64>,
    /// A's pattern: row indices per column, ascending.
    a_pattern: Vec<Vec<usize>>,
    /// A's column-major values on `a_pattern`.
    a_values: Vec<f64>,
    /// Solvers built (the first, then one per growth of A's pattern).
    builds: u64,
}

fn settings(limits: SolveLimits) -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(limits.max_iter)
        .time_limit(limits.time_limit_s)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .build()
        .expect("valid settings")
}

fn upper_pattern(n: usize) -> (Vec<usize>, Vec<usize>) {
    let mut colptr = vec![0];
    let mut rowval = Vec::with_capacity(n * (n + 1) / 2);
    for j in 0..n {
        rowval.extend(0..=j);
        colptr.push(rowval.len());
    }
    (colptr, rowval)
}

/// Grows `pattern` (row indices per column) to hold every nonzero of the row-major m × n `a`; true
/// when it grew.
fn grow_pattern(pattern: &mut [Vec<usize>], a: &[f64], m: usize) -> bool {
    let n = pattern.len();
    let mut grew = false;
    for (j, rows) in pattern.iter_mut().enumerate() {
        let missing: Vec<usize> = (0..m)
            .filter(|&i| a[i * n + j] != 0.0 && rows.binary_search(&i).is_err())
            .collect();
        if !missing.is_empty() {
            rows.extend(missing);
            rows.sort_unstable();
            grew = true;
        }
    }
    grew
}

impl ConicQp {
    /// A problem of `n` variables with constraint rows grouped into `cones`.
    pub fn new(n: usize, cones: Vec<Cone>, limits: SolveLimits) -> Self {
        let m = cones.iter().map(|c| c.rows()).sum();
        Self {
            n,
            m,
            cones,
            limits,
            solver: None,
            p_values: vec![0.0; n * (n + 1) / 2],
            a_pattern: vec![Vec::new(); n],
            a_values: Vec::new(),
            builds: 0,
        }
    }

    /// Solvers built so far: the first, then one each time A's pattern grew.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// Variables.
    pub fn variables(&self) -> usize {
        self.n
    }

    /// Constraint rows.
    pub fn rows(&self) -> usize {
        self.m
    }

    /// Solves with `p` (n × n, row-major, symmetric: its upper triangle is read), `q` (n), `a` (m × n,
    /// row-major) and `b` (m).
    pub fn solve(
        &mut self,
        p: &[f64],
        q: &[f64],
        a: &[f64],
        b: &[f64],
    ) -> Result<Solved, SolveError> {
        let (n, m) = (self.n, self.m);
        assert_eq!((p.len(), q.len(), a.len(), b.len()), (n * n, n, m * n, m));
        for (name, v) in [("P", p), ("q", q), ("A", a), ("b", b)] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(SolveError::BadData(name));
            }
        }
        let mut k = 0;
        for j in 0..n {
            for i in 0..=j {
                self.p_values[k] = p[i * n + j];
                k += 1;
            }
        }
        if grow_pattern(&mut self.a_pattern, a, m) {
            self.solver = None;
        }
        self.a_values.clear();
        for (j, rows) in self.a_pattern.iter().enumerate() {
            self.a_values.extend(rows.iter().map(|&i| a[i * n + j]));
        }
        match &mut self.solver {
            Some(solver) => {
                let (q, b) = (q.to_vec(), b.to_vec());
                solver
                    .update_P(&self.p_values)
                    .and_then(|()| solver.update_q(&q))
                    .and_then(|()| solver.update_A(&self.a_values))
                    .and_then(|()| solver.update_b(&b))
                    .map_err(|e| SolveError::Setup(e.to_string()))?;
            }
            None => {
                let (pc, pr) = upper_pattern(n);
                let mut ac = vec![0];
                for rows in &self.a_pattern {
                    ac.push(ac.last().copied().unwrap_or(0) + rows.len());
                }
                let ar = self.a_pattern.concat();
                let pm = CscMatrix::new(n, n, pc, pr, self.p_values.clone());
                let am = CscMatrix::new(m, n, ac, ar, self.a_values.clone());
                let cones: Vec<SupportedConeT<f64>> = self
                    .cones
                    .iter()
                    .map(|c| match *c {
                        Cone::Nonnegative(r) => SupportedConeT::NonnegativeConeT(r),
                        Cone::SecondOrder(r) => SupportedConeT::SecondOrderConeT(r),
                    })
                    .collect();
                let solver = DefaultSolver::new(&pm, q, &am, b, &cones, settings(self.limits))
                    .map_err(|e| SolveError::Setup(format!("{e:?}")))?;
                self.solver = Some(solver);
                self.builds += 1;
            }
        }
        let solver = self.solver.as_mut().expect("built above");
        // Clarabel 0.11 checks its time limit against the sum of all its root timers, and only
        // "solve" is reset per call: "setup" and every earlier call's "post-process" stay in it. A
        // solver updated in place thousands of times (50 Hz) then times out before its first
        // iteration, every period, for good. Fresh timers make each call's limit its own.
        solver.timers = Some(clarabel::timers::Timers::default());
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            other => {
                return Err(SolveError::Status {
                    status: format!("{other:?}"),
                    iterations: sol.iterations,
                    solve_time_s: sol.solve_time,
                });
            }
        }
        if sol.x.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::NotFinite);
        }
        Ok(Solved {
            x: sol.x.clone(),
            iterations: sol.iterations,
            solve_time_s: sol.solve_time,
        })
    }
}

/// Solves `cost` subject to `rows` on the problem kept in `slot`, rebuilding it when the shape changed.
pub fn solve_in(
    slot: &mut Option<ConicQp>,
    cost: &crate::quad::Cost,
    rows: &crate::quad::Rows,
    limits: SolveLimits,
) -> Result<Solved, SolveError> {
    let n = cost.q.len();
    let same = slot
        .as_ref()
        .is_some_and(|qp| qp.n == n && qp.cones == rows.cones && qp.limits == limits);
    if !same {
        *slot = Some(ConicQp::new(n, rows.cones.clone(), limits));
    }
    let qp = slot.as_mut().expect("made above");
    qp.solve(&cost.p, &cost.q, &rows.a, &rows.b)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: SolveLimits = SolveLimits {
        max_iter: 50,
        time_limit_s: 1.0,
    };

    #[test]
    fn the_time_limit_is_per_solve_however_often_the_problem_is_updated() {
        // Solved thousands of times in place, as the MPC does at 50 Hz: each call's reported time is
        // its own (at most the wall time of the call), so the time limit never trips on old calls.
        let mut qp = ConicQp::new(
            2,
            vec![Cone::SecondOrder(3)],
            SolveLimits {
                max_iter: 50,
                time_limit_s: 0.005,
            },
        );
        let (p, a) = ([2.0, 0.0, 0.0, 2.0], [0.0, 0.0, -1.0, 0.0, 0.0, -1.0]);
        for k in 0..3000 {
            let target = [3.0 + (k % 7) as f64, 4.0];
            let started = std::time::Instant::now();
            let s = qp
                .solve(
                    &p,
                    &[-2.0 * target[0], -2.0 * target[1]],
                    &a,
                    &[1.0, 0.0, 0.0],
                )
                .unwrap_or_else(|e| panic!("solve {k}: {e}"));
            let wall_s = started.elapsed().as_secs_f64();
            assert!(
                s.solve_time_s <= wall_s,
                "solve {k}: Clarabel reports {} s for a call of {wall_s} s",
                s.solve_time_s
            );
        }
    }

    #[test]
    fn solves_a_socp_and_then_updated_data_in_place() {
        // min (x0-3)² + (x1-4)² s.t. ‖x‖ ≤ 1 → x = (0.6, 0.8).
        let mut qp = ConicQp::new(2, vec![Cone::SecondOrder(3)], LIMITS);
        let p = [2.0, 0.0, 0.0, 2.0];
        let a = [0.0, 0.0, -1.0, 0.0, 0.0, -1.0];
        let b = [1.0, 0.0, 0.0];
        let s = qp.solve(&p, &[-6.0, -8.0], &a, &b).unwrap();
        assert!(
            (s.x[0] - 0.6).abs() < 1e-6 && (s.x[1] - 0.8).abs() < 1e-6,
            "{:?}",
            s.x
        );
        // Radius 2 and target (0, -5): x = (0, -2), by an in-place update.
        let s = qp.solve(&p, &[0.0, 10.0], &a, &[2.0, 0.0, 0.0]).unwrap();
        assert!(
            s.x[0].abs() < 1e-6 && (s.x[1] + 2.0).abs() < 1e-6,
            "{:?}",
            s.x
        );
    }

    #[test]
    fn a_nonzero_outside_the_pattern_grows_it_and_rebuilds_once() {
        // min x0² + x1² s.t. x0 ≥ 1 and (first) nothing on x1, then x1 ≥ 2, then x1 ≥ 3.
        let mut qp = ConicQp::new(2, vec![Cone::Nonnegative(2)], LIMITS);
        let p = [2.0, 0.0, 0.0, 2.0];
        let solve =
            |qp: &mut ConicQp, a: &[f64], b: &[f64]| qp.solve(&p, &[0.0, 0.0], a, b).unwrap();
        let s = solve(&mut qp, &[-1.0, 0.0, 0.0, 0.0], &[-1.0, 1.0]);
        assert!(
            (s.x[0] - 1.0).abs() < 1e-6 && s.x[1].abs() < 1e-6,
            "{:?}",
            s.x
        );
        let s = solve(&mut qp, &[-1.0, 0.0, 0.0, -1.0], &[-1.0, -2.0]);
        assert!((s.x[1] - 2.0).abs() < 1e-6, "{:?}", s.x);
        assert_eq!(qp.builds(), 2);
        let s = solve(&mut qp, &[-1.0, 0.0, 0.0, -1.0], &[-1.0, -3.0]);
        assert!((s.x[1] - 3.0).abs() < 1e-6, "{:?}", s.x);
        // A value that falls to zero stays in the pattern: no rebuild.
        let s = solve(&mut qp, &[-1.0, 0.0, 0.0, 0.0], &[-1.0, 1.0]);
        assert!(s.x[1].abs() < 1e-6, "{:?}", s.x);
        assert_eq!(qp.builds(), 2);
    }

    #[test]
    fn infeasible_and_bad_data_are_errors() {
        // x ≥ 1 and x ≤ 0.
        let mut qp = ConicQp::new(1, vec![Cone::Nonnegative(2)], LIMITS);
        let e = qp
            .solve(&[1.0], &[0.0], &[-1.0, 1.0], &[-1.0, 0.0])
            .unwrap_err();
        assert!(
            matches!(e, SolveError::Status { ref status, .. } if status.contains("Infeasible")),
            "{e}"
        );
        let e = qp
            .solve(&[f64::NAN], &[0.0], &[-1.0, 1.0], &[0.0, 1.0])
            .unwrap_err();
        assert_eq!(e, SolveError::BadData("P"));
    }
}
