//! Platt's Problem 1 (Platt, "Convex receding horizon control in non-Gaussian
//! belief space", WAFR 2012), the method the paper's Table I compares with.
//!
//! Planning assumes the maximum-likelihood observation: every future
//! observation is the one the hypothesis x^1 (the belief's MAP) would produce.
//! With log-weights y^i of the support points x^i (the particles), the weight
//! update relaxes to the convex inequality
//!
//! ```text
//! y^i_tau >= y^i_{tau-1} - |A^tau (x^1_0 - x^i_0)|^2 (c + s^T x^1_tau),   tau = 1..K
//! ```
//!
//! for a precision Q(x)^-1 = (c + s^T x) I affine in x (light-dark: 1 + 2 x_1),
//! which makes the problem a QP:
//!
//! ```text
//! min  (1/N) sum_i y^i_K + alpha sum_tau u_tau^T u_tau
//! s.t. x^1_tau = A x^1_{tau-1} + B u_{tau-1},  x^1_K = goal,  |u_tau| <= u_max,
//!      the weight inequalities above,
//!      x^i_tau[j] >= lower_j for the domain coordinates, tau = 1..K-1
//! ```
//!
//! (the support points share the controls, so x^i_tau = x^1_tau - A^tau d_i,
//! d_i = x^1_0 - x^i_0; the domain at tau = K is fixed by the goal, as the
//! paper's constraint count N(K-1) + 1 implies). Variables: the controls
//! (K n_u), the hypothesis path (K n_x) and every log-weight (N K); Clarabel
//! solves it with sparse matrices. The paper counts K n_u + N variables and
//! N(K-1) + 1 constraints: it keeps only the final log-weights (the chain of
//! inequalities summed) and counts the terminal constraint as one; we keep
//! Problem 1's per-step weights, and [`PlattSolution`] reports both counts.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use crate::belief::{MapEstimator, ParticleBelief};
use crate::error::{check_finite, check_len, BeliefPlanError, Result};

/// The model Problem 1 needs: linear dynamics and an affine precision.
#[derive(Debug, Clone)]
pub struct PlattModel {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    /// Q(x)^-1 = (precision_offset + precision_slope^T x) I.
    pub precision_offset: f64,
    pub precision_slope: DVector<f64>,
    /// (coordinate, lower bound) pairs: the domain x^i_j >= lower on the support points.
    pub domain: Vec<(usize, f64)>,
    pub goal: DVector<f64>,
    /// |u_t|_2 <= u_max (the same bound as our planner's), or none.
    pub u_max: Option<f64>,
}

impl PlattModel {
    /// The paper's light-dark domain: A = B = I, Q^-1 = 1 + 2 x_1, x_1 >= 0,
    /// goal (0, 0), |u| <= 3.16 (our planner's bound).
    pub fn light_dark() -> Self {
        Self {
            a: DMatrix::identity(2, 2),
            b: DMatrix::identity(2, 2),
            precision_offset: 1.0,
            precision_slope: DVector::from_vec(vec![2.0, 0.0]),
            domain: vec![(0, 0.0)],
            goal: DVector::zeros(2),
            u_max: Some(3.16),
        }
    }

    fn validate(&self) -> Result<()> {
        let nx = self.a.nrows();
        if nx == 0 || self.a.ncols() != nx {
            return Err(BeliefPlanError::shape("Platt model A", "square, n_x >= 1", format!("{}x{}", self.a.nrows(), self.a.ncols())));
        }
        if self.b.nrows() != nx || self.b.ncols() == 0 {
            return Err(BeliefPlanError::shape("Platt model B", format!("{nx}xn_u"), format!("{}x{}", self.b.nrows(), self.b.ncols())));
        }
        check_finite("Platt model A", self.a.as_slice())?;
        check_finite("Platt model B", self.b.as_slice())?;
        check_len("precision slope", nx, self.precision_slope.len())?;
        check_finite("precision slope", self.precision_slope.as_slice())?;
        check_len("goal", nx, self.goal.len())?;
        check_finite("goal", self.goal.as_slice())?;
        if !self.precision_offset.is_finite() {
            return Err(BeliefPlanError::param("precision offset", self.precision_offset, "must be finite"));
        }
        for &(j, lo) in &self.domain {
            if j >= nx || !lo.is_finite() {
                return Err(BeliefPlanError::param(
                    "domain",
                    format!("({j}, {lo})"),
                    format!("needs a coordinate < {nx} and a finite bound"),
                ));
            }
        }
        if let Some(u) = self.u_max {
            if !(u > 0.0 && u.is_finite()) {
                return Err(BeliefPlanError::param("u_max", u, "must be finite and > 0"));
            }
        }
        Ok(())
    }

    /// The light-dark model with the sensor's `gain` and `offset`: precision
    /// `1 + gain max(x[axis] - offset, 0)`, which is affine,
    /// `1 - gain offset + gain x[axis]`, on the domain `x[axis] >= offset`.
    /// `a` and `b` default to the identity (2 x 2), `goal` to the origin of A's dimension.
    pub fn light_dark_with(
        a: Option<DMatrix<f64>>,
        b: Option<DMatrix<f64>>,
        goal: Option<DVector<f64>>,
        axis: usize,
        gain: f64,
        offset: f64,
        u_max: Option<f64>,
    ) -> Result<Self> {
        let mut model = Self::light_dark();
        if let Some(a) = a {
            model.a = a;
        }
        if let Some(b) = b {
            model.b = b;
        }
        let nx = model.a.nrows();
        model.goal = goal.unwrap_or_else(|| DVector::zeros(nx));
        if axis >= nx {
            return Err(BeliefPlanError::param("axis", axis, format!("must be < n_x = {nx}")));
        }
        model.precision_offset = 1.0 - gain * offset;
        model.precision_slope = DVector::zeros(nx);
        model.precision_slope[axis] = gain;
        model.domain = vec![(axis, offset)];
        model.u_max = u_max;
        Ok(model)
    }
}

/// Settings of [`PlattPlanner`].
///
/// | field | default | meaning |
/// |---|---|---|
/// | `alpha` | 0.4 | control-cost weight (the paper's value) |
/// | `tolerance` | 1e-8 | Clarabel's feasibility and gap tolerances |
/// | `max_iterations` | 200 | Clarabel's iteration limit |
/// | `max_variables` | 20 000 000 | larger QPs are refused (an error naming the size), not attempted |
/// | `time_limit` | None | Clarabel's wall-clock limit in seconds (then `MaxIterations`, best iterate kept) |
#[derive(Debug, Clone, PartialEq)]
pub struct PlattSettings {
    pub alpha: f64,
    pub tolerance: f64,
    pub max_iterations: u32,
    pub max_variables: usize,
    pub time_limit: Option<f64>,
}

impl Default for PlattSettings {
    fn default() -> Self {
        Self { alpha: 0.4, tolerance: 1e-8, max_iterations: 200, max_variables: 20_000_000, time_limit: None }
    }
}

impl PlattSettings {
    pub fn validate(&self) -> Result<()> {
        if !(self.alpha > 0.0 && self.alpha.is_finite()) {
            return Err(BeliefPlanError::param("alpha", self.alpha, "must be finite and > 0"));
        }
        if !(self.tolerance > 0.0 && self.tolerance.is_finite()) {
            return Err(BeliefPlanError::param("tolerance", self.tolerance, "must be finite and > 0"));
        }
        if self.max_iterations == 0 {
            return Err(BeliefPlanError::param("max_iterations", 0, "must be >= 1"));
        }
        if self.max_variables == 0 {
            return Err(BeliefPlanError::param("max_variables", 0, "must be >= 1"));
        }
        if let Some(t) = self.time_limit {
            if !(t > 0.0) {
                return Err(BeliefPlanError::param("time_limit", t, "must be > 0"));
            }
        }
        Ok(())
    }
}

/// Outcome of a Platt solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlattStatus {
    Solved,
    /// Clarabel's reduced tolerances met.
    AlmostSolved,
    MaxIterations,
    Infeasible,
    NumericalError,
}

impl PlattStatus {
    pub fn name(&self) -> &'static str {
        match self {
            PlattStatus::Solved => "solved",
            PlattStatus::AlmostSolved => "almost_solved",
            PlattStatus::MaxIterations => "max_iterations",
            PlattStatus::Infeasible => "infeasible",
            PlattStatus::NumericalError => "numerical_error",
        }
    }
}

/// A Platt plan and what it cost.
#[derive(Debug, Clone)]
pub struct PlattSolution {
    pub status: PlattStatus,
    /// Clarabel's own status name.
    pub solver_status: String,
    pub controls: Vec<f64>,
    /// The hypothesis path x^1_0..x^1_K, row-major.
    pub hypothesis_states: Vec<f64>,
    pub horizon: usize,
    pub state_dim: usize,
    pub control_dim: usize,
    /// Objective (1/N) sum y^i_K + alpha sum |u|^2 at the solution.
    pub objective: f64,
    pub iterations: u32,
    /// Counts of the QP as built (columns and rows of its constraint matrix).
    pub variables: usize,
    pub constraint_rows: usize,
    pub equality_constraints: usize,
    pub inequality_constraints: usize,
    /// Rows of the control-bound cones (K cones of n_u + 1 rows).
    pub cone_rows: usize,
    pub nonzeros: usize,
    /// The paper's counts: K n_u + N and N (K - 1) + 1.
    pub paper_variables: usize,
    pub paper_constraints: usize,
    /// Clarabel's primal and dual residuals and relative gap.
    pub primal_residual: f64,
    pub dual_residual: f64,
    pub gap: f64,
    /// Largest violation of any constraint at the returned point, recomputed
    /// from the model (not Clarabel's scaled residual).
    pub max_violation: f64,
    /// Bytes of the QP's matrices and vectors (CSC values and indices).
    pub matrix_bytes: usize,
    pub setup_time: f64,
    pub solve_time: f64,
}

impl PlattSolution {
    pub fn is_success(&self) -> bool {
        matches!(self.status, PlattStatus::Solved | PlattStatus::AlmostSolved)
    }
}

/// Platt's planner over a [`PlattModel`].
#[derive(Debug, Clone)]
pub struct PlattPlanner {
    model: PlattModel,
    settings: PlattSettings,
    map_estimator: MapEstimator,
}

/// Triplets of a sparse matrix under construction.
struct Triplets {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
}

impl Triplets {
    fn with_capacity(n: usize) -> Self {
        Self { i: Vec::with_capacity(n), j: Vec::with_capacity(n), v: Vec::with_capacity(n) }
    }
    fn push(&mut self, i: usize, j: usize, v: f64) {
        if v != 0.0 {
            self.i.push(i);
            self.j.push(j);
            self.v.push(v);
        }
    }
}

impl PlattPlanner {
    pub fn new(model: PlattModel, settings: PlattSettings) -> Result<Self> {
        model.validate()?;
        settings.validate()?;
        Ok(Self { model, settings, map_estimator: MapEstimator::default() })
    }

    pub fn model(&self) -> &PlattModel {
        &self.model
    }
    pub fn settings(&self) -> &PlattSettings {
        &self.settings
    }

    /// Variables and constraints of the QP for N support points over K steps,
    /// without building it: (variables, equalities, inequalities, cone rows).
    pub fn counts(&self, n: usize, k: usize) -> (usize, usize, usize, usize) {
        let nx = self.model.a.nrows();
        let nu = self.model.b.ncols();
        let vars = k * nu + k * nx + n * k;
        let eq = k * nx + nx;
        let ineq = n * k + n * k.saturating_sub(1) * self.model.domain.len();
        let cones = if self.model.u_max.is_some() { k * (nu + 1) } else { 0 };
        (vars, eq, ineq, cones)
    }

    /// Plans from `belief` over `horizon` steps, the hypothesis its MAP.
    pub fn plan(&self, belief: &ParticleBelief, horizon: usize) -> Result<PlattSolution> {
        let nx = self.model.a.nrows();
        check_len("belief dimension", nx, belief.dim())?;
        let map = self.map_estimator.estimate(belief);
        self.solve(belief, &map, horizon)
    }

    /// Plans with the hypothesis `hypothesis` (x^1_0).
    pub fn solve(&self, belief: &ParticleBelief, hypothesis: &DVector<f64>, horizon: usize) -> Result<PlattSolution> {
        let t0 = Instant::now();
        let m = &self.model;
        let (nx, nu, k, n) = (m.a.nrows(), m.b.ncols(), horizon, belief.len());
        check_len("belief dimension", nx, belief.dim())?;
        check_len("hypothesis", nx, hypothesis.len())?;
        check_finite("hypothesis", hypothesis.as_slice())?;
        if k < 1 {
            return Err(BeliefPlanError::InvalidHorizon(k));
        }
        if n == 0 {
            return Err(BeliefPlanError::param("particles", 0, "the belief has no support points"));
        }
        let (nvar, neq, nineq, ncone) = self.counts(n, k);
        if nvar > self.settings.max_variables {
            return Err(BeliefPlanError::param(
                "particles x horizon",
                format!("N = {n}, K = {k}"),
                format!("Platt's QP would have {nvar} variables, above max_variables = {}", self.settings.max_variables),
            ));
        }
        // Variable layout: u (K n_u) | p = x^1_1..x^1_K (K n_x) | y^i_tau (i-major, N K).
        let iu = |t: usize, j: usize| t * nu + j;
        let ip = |t: usize, j: usize| k * nu + (t - 1) * nx + j; // t = 1..K
        let iy = |i: usize, t: usize| k * nu + k * nx + i * k + (t - 1); // t = 1..K
                                                                         // Deviations A^tau d_i and their squared norms.
        let mut apow = vec![DMatrix::<f64>::identity(nx, nx); k + 1];
        for t in 1..=k {
            apow[t] = &m.a * &apow[t - 1];
        }
        let d: Vec<DVector<f64>> = (0..n).map(|i| hypothesis - DVector::from_column_slice(belief.particle(i))).collect();
        // A zero weight (log -inf) would leave that particle's chain unbounded
        // below; e^-1000 is as good as zero and keeps the QP bounded.
        let logw: Vec<f64> = belief.log_weights().iter().map(|v| v.max(-1000.0)).collect();
        // Objective: alpha |u|^2 -> P = 2 alpha I on u (upper triangle); q = 1/N on y^i_K.
        let mut p = Triplets::with_capacity(k * nu);
        for t in 0..k {
            for j in 0..nu {
                p.push(iu(t, j), iu(t, j), 2.0 * self.settings.alpha);
            }
        }
        let mut q = vec![0.0; nvar];
        for i in 0..n {
            q[iy(i, k)] = 1.0 / n as f64;
        }
        // Constraints A z + s = b, s in cones: zero (dynamics, terminal), nonnegative, SOC.
        let rows = neq + nineq + ncone;
        let nnz_guess = k * nx * (nx + nu + 1) + nx + n * k * (2 + nx) + n * k * m.domain.len() + ncone;
        let mut a = Triplets::with_capacity(nnz_guess);
        let mut b = vec![0.0; rows];
        let mut r = 0;
        // Dynamics: p_t - A p_{t-1} - B u_{t-1} = 0 (p_0 = x^1_0 on the right).
        for t in 1..=k {
            for row in 0..nx {
                a.push(r, ip(t, row), 1.0);
                if t > 1 {
                    for c in 0..nx {
                        a.push(r, ip(t - 1, c), -m.a[(row, c)]);
                    }
                } else {
                    b[r] = (&m.a * hypothesis)[row];
                }
                for c in 0..nu {
                    a.push(r, iu(t - 1, c), -m.b[(row, c)]);
                }
                r += 1;
            }
        }
        for row in 0..nx {
            a.push(r, ip(k, row), 1.0);
            b[r] = m.goal[row];
            r += 1;
        }
        // Weight inequalities: y_t - y_{t-1} + w (c + s^T p_t) >= 0, i.e.
        // -y_t + y_{t-1} - w s^T p_t <= w c  (w = |A^t d_i|^2; y_0 = log w^i moves to the right: w c - y_0).
        for i in 0..n {
            for t in 1..=k {
                let w = (&apow[t] * &d[i]).norm_squared();
                a.push(r, iy(i, t), -1.0);
                if t > 1 {
                    a.push(r, iy(i, t - 1), 1.0);
                    b[r] = w * m.precision_offset;
                } else {
                    b[r] = w * m.precision_offset - logw[i];
                }
                for j in 0..nx {
                    a.push(r, ip(t, j), -w * m.precision_slope[j]);
                }
                r += 1;
            }
        }
        // Domain: x^i_t[j] = p_t[j] - (A^t d_i)[j] >= lo  <=>  -p_t[j] <= -lo - (A^t d_i)[j].
        for i in 0..n {
            for t in 1..k {
                let dev = &apow[t] * &d[i];
                for &(j, lo) in &m.domain {
                    a.push(r, ip(t, j), -1.0);
                    b[r] = -lo - dev[j];
                    r += 1;
                }
            }
        }
        // Control bounds: (u_max, u_t) in the second-order cone.
        if let Some(umax) = m.u_max {
            for t in 0..k {
                b[r] = umax;
                r += 1;
                for j in 0..nu {
                    a.push(r, iu(t, j), -1.0);
                    r += 1;
                }
            }
        }
        debug_assert_eq!(r, rows);
        if r != rows {
            return Err(BeliefPlanError::QpSetup(format!("Platt QP: {r} rows written, {rows} counted")));
        }
        let nonzeros = a.v.len() + p.v.len();
        let matrix_bytes = nonzeros * 16 + (2 * nvar + rows) * 8 + rows * 8;
        let pm = CscMatrix::new_from_triplets(nvar, nvar, p.i, p.j, p.v);
        let am = CscMatrix::new_from_triplets(rows, nvar, a.i, a.j, a.v);
        // The counts reported are the built matrices' own dimensions.
        let (built_vars, built_rows) = (am.n, am.m);
        if pm.n != built_vars || q.len() != built_vars || b.len() != built_rows {
            return Err(BeliefPlanError::QpSetup(format!(
                "Platt QP: P {}x{}, A {}x{}, q {}, b {} do not agree",
                pm.m,
                pm.n,
                am.m,
                am.n,
                q.len(),
                b.len()
            )));
        }
        let mut cones = vec![SupportedConeT::ZeroConeT(neq), SupportedConeT::NonnegativeConeT(nineq)];
        if m.u_max.is_some() {
            for _ in 0..k {
                cones.push(SupportedConeT::SecondOrderConeT(nu + 1));
            }
        }
        let tol = self.settings.tolerance;
        let cs = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(self.settings.max_iterations)
            .tol_feas(tol)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .time_limit(self.settings.time_limit.unwrap_or(f64::INFINITY))
            .build()
            .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
        let mut solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, cs).map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
        let setup_time = t0.elapsed().as_secs_f64();
        solver.solve();
        let sol = &solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => PlattStatus::Solved,
            SolverStatus::AlmostSolved => PlattStatus::AlmostSolved,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => PlattStatus::MaxIterations,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => PlattStatus::Infeasible,
            _ => PlattStatus::NumericalError,
        };
        let z = &sol.x;
        let controls: Vec<f64> = z[..k * nu].to_vec();
        // The hypothesis path from the controls (exactly, not from the lifted p).
        let mut hyp = Vec::with_capacity((k + 1) * nx);
        let mut x = hypothesis.clone();
        hyp.extend(x.iter());
        for t in 0..k {
            x = &m.a * &x + &m.b * DVector::from_column_slice(&controls[t * nu..(t + 1) * nu]);
            hyp.extend(x.iter());
        }
        // Violations recomputed from the model.
        let mut viol = 0.0f64;
        let px = |t: usize| DVector::from_column_slice(&hyp[t * nx..(t + 1) * nx]);
        viol = viol.max((px(k) - &m.goal).amax());
        for i in 0..n {
            let mut yprev = logw[i];
            for t in 1..=k {
                let w = (&apow[t] * &d[i]).norm_squared();
                let rhs = yprev - w * (m.precision_offset + m.precision_slope.dot(&px(t)));
                let yt = z[iy(i, t)];
                viol = viol.max(rhs - yt);
                yprev = yt;
            }
            for t in 1..k {
                let dev = &apow[t] * &d[i];
                for &(j, lo) in &m.domain {
                    viol = viol.max(lo - (px(t)[j] - dev[j]));
                }
            }
        }
        if let Some(umax) = m.u_max {
            for t in 0..k {
                let norm = controls[t * nu..(t + 1) * nu].iter().map(|v| v * v).sum::<f64>().sqrt();
                viol = viol.max(norm - umax);
            }
        }
        let objective =
            (0..n).map(|i| z[iy(i, k)]).sum::<f64>() / n as f64 + self.settings.alpha * controls.iter().map(|v| v * v).sum::<f64>();
        Ok(PlattSolution {
            status,
            solver_status: format!("{:?}", sol.status),
            controls,
            hypothesis_states: hyp,
            horizon: k,
            state_dim: nx,
            control_dim: nu,
            objective,
            iterations: sol.iterations,
            variables: built_vars,
            constraint_rows: built_rows,
            equality_constraints: neq,
            inequality_constraints: nineq,
            cone_rows: ncone,
            nonzeros,
            paper_variables: k * nu + n,
            paper_constraints: n * (k - 1) + 1,
            primal_residual: sol.r_prim,
            dual_residual: sol.r_dual,
            gap: solver.info.gap_rel,
            max_violation: viol.max(0.0),
            matrix_bytes,
            setup_time,
            solve_time: sol.solve_time,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::GaussianMixture;

    fn small(n: usize) -> ParticleBelief {
        GaussianMixture::light_dark().sample(n, 5).unwrap()
    }

    #[test]
    fn solves_small_instances_feasibly_with_tight_weights() {
        let planner = PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default()).unwrap();
        for (n, k) in [(50, 10), (200, 20)] {
            let b = small(n);
            let s = planner.plan(&b, k).unwrap();
            assert_eq!(s.status, PlattStatus::Solved, "{}", s.solver_status);
            assert!(s.max_violation <= 1e-6, "every constraint holds: {}", s.max_violation);
            // Counts: the built QP matches the formulas.
            let (v, e, i, c) = planner.counts(n, k);
            assert_eq!((s.variables, s.equality_constraints, s.inequality_constraints, s.cone_rows), (v, e, i, c));
            assert_eq!(s.constraint_rows, e + i + c);
            assert_eq!(v, k * 2 + k * 2 + n * k);
            assert_eq!(i, n * k + n * (k - 1));
            assert_eq!((s.paper_variables, s.paper_constraints), (2 * k + n, n * (k - 1) + 1));
            // Reaches the goal, within the bound.
            let xk = &s.hypothesis_states[k * 2..];
            assert!(xk.iter().all(|v| v.abs() < 1e-6), "x^1_K = goal: {xk:?}");
            for t in 0..k {
                let u = &s.controls[t * 2..t * 2 + 2];
                assert!((u[0] * u[0] + u[1] * u[1]).sqrt() <= 3.16 + 1e-6);
            }
            // The plan goes toward the light (x_1 grows) before the goal.
            let peak = (0..=k).map(|t| s.hypothesis_states[t * 2]).fold(f64::MIN, f64::max);
            assert!(peak > s.hypothesis_states[0] + 0.5, "heads into the light: peak x1 {peak}");
        }
    }

    #[test]
    fn the_objective_is_the_tight_weight_chain() {
        // At the optimum every weight inequality is tight (the objective
        // decreases in y^i_K), so the objective equals the chain's closed form.
        let planner = PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default()).unwrap();
        let b = small(100);
        let k = 12;
        let s = planner.plan(&b, k).unwrap();
        let x1 = MapEstimator::default().estimate(&b);
        let mut total = 0.0;
        for i in 0..b.len() {
            let d = (&x1 - DVector::from_column_slice(b.particle(i))).norm_squared();
            let mut y = b.log_weights()[i];
            for t in 1..=k {
                y -= d * (1.0 + 2.0 * s.hypothesis_states[t * 2]);
            }
            total += y;
        }
        let closed = total / b.len() as f64 + 0.4 * s.controls.iter().map(|v| v * v).sum::<f64>();
        assert!((closed - s.objective).abs() <= 1e-6 * closed.abs().max(1.0), "{closed} vs {}", s.objective);
    }

    #[test]
    fn bad_input_is_named() {
        let planner = PlattPlanner::new(PlattModel::light_dark(), PlattSettings { max_variables: 1000, ..Default::default() }).unwrap();
        let b = small(100);
        let e = planner.plan(&b, 20).unwrap_err().to_string();
        assert!(e.contains("max_variables"), "{e}");
        assert!(planner.plan(&b, 0).is_err());
        assert!(PlattPlanner::new(PlattModel::light_dark(), PlattSettings { alpha: 0.0, ..Default::default() }).is_err());
        let mut m = PlattModel::light_dark();
        m.domain = vec![(5, 0.0)];
        assert!(PlattPlanner::new(m, PlattSettings::default()).is_err());
        let b3 = GaussianMixture::new(vec![(1.0, DVector::zeros(3), DMatrix::identity(3, 3))]).unwrap().sample(10, 1).unwrap();
        assert!(PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default()).unwrap().plan(&b3, 5).is_err());
    }
}
