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
use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use crate::belief::{MapEstimator, ParticleBelief};
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::solver::clarabel_status::{ClarabelStatus, StatusClass};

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
/// | `max_memory_mb` | 8192 | QPs whose estimated peak memory ([`PLATT_BYTES_PER_VARIABLE`] per variable) exceeds it are refused |
/// | `time_limit` | None | Clarabel's wall-clock limit in seconds (then `MaxIterations`, best iterate kept) |
#[derive(Debug, Clone, PartialEq)]
pub struct PlattSettings {
    pub alpha: f64,
    pub tolerance: f64,
    pub max_iterations: u32,
    pub max_variables: usize,
    pub max_memory_mb: f64,
    pub time_limit: Option<f64>,
}

/// Peak memory of one Platt solve per QP variable (Clarabel's KKT system and
/// its factor), measured with `beliefplan.table.peak_memory_mb("platt", K, N)`
/// on light-dark: 1.40-1.57 kB over K = 250-4000, N = 10-400 (2026-12-17);
/// rounded up.
pub const PLATT_BYTES_PER_VARIABLE: f64 = 1700.0;

impl Default for PlattSettings {
    fn default() -> Self {
        Self { alpha: 0.4, tolerance: 1e-8, max_iterations: 200, max_variables: 20_000_000, max_memory_mb: 8192.0, time_limit: None }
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
        if !(self.max_memory_mb > 0.0) || self.max_memory_mb.is_nan() {
            return Err(BeliefPlanError::param("max_memory_mb", self.max_memory_mb, "must be > 0"));
        }
        if let Some(t) = self.time_limit {
            if t.is_nan() || t <= 0.0 {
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

/// Where every variable and constraint row of Problem 1's QP lives.
///
/// Variables: u_0..u_{K-1} (K n_u) | p = x^1_1..x^1_K (K n_x) | y^i_tau
/// (i-major, N K). Rows: dynamics (K n_x) | terminal (n_x) | weight
/// inequalities (N K, i-major) | domain (N (K-1) n_dom: i, then tau, then the
/// domain entry) | control cones (K cones of n_u + 1 rows, when bounded).
#[derive(Debug, Clone, Copy)]
struct Layout {
    nx: usize,
    nu: usize,
    k: usize,
    n: usize,
    ndom: usize,
    bounded: bool,
}

impl Layout {
    fn new(model: &PlattModel, n: usize, k: usize) -> Self {
        Self { nx: model.a.nrows(), nu: model.b.ncols(), k, n, ndom: model.domain.len(), bounded: model.u_max.is_some() }
    }

    fn variables(&self) -> usize {
        self.k * self.nu + self.k * self.nx + self.n * self.k
    }
    fn equalities(&self) -> usize {
        self.k * self.nx + self.nx
    }
    fn inequalities(&self) -> usize {
        self.n * self.k + self.n * self.k.saturating_sub(1) * self.ndom
    }
    fn cone_rows(&self) -> usize {
        if self.bounded {
            self.k * (self.nu + 1)
        } else {
            0
        }
    }
    fn rows(&self) -> usize {
        self.equalities() + self.inequalities() + self.cone_rows()
    }

    /// Column of u_t[j], t = 0..K-1.
    fn iu(&self, t: usize, j: usize) -> usize {
        t * self.nu + j
    }
    /// Column of p_t[j] = x^1_t[j], t = 1..K.
    fn ip(&self, t: usize, j: usize) -> usize {
        self.k * self.nu + (t - 1) * self.nx + j
    }
    /// Column of y^i_t, t = 1..K.
    fn iy(&self, i: usize, t: usize) -> usize {
        self.k * self.nu + self.k * self.nx + i * self.k + (t - 1)
    }

    /// Row of p_t - A p_{t-1} - B u_{t-1} = 0, coordinate `row`, t = 1..K.
    fn row_dynamics(&self, t: usize, row: usize) -> usize {
        (t - 1) * self.nx + row
    }
    /// Row of p_K = goal, coordinate `row`.
    fn row_terminal(&self, row: usize) -> usize {
        self.k * self.nx + row
    }
    /// Row of particle i's weight inequality at step t = 1..K.
    fn row_weight(&self, i: usize, t: usize) -> usize {
        self.equalities() + i * self.k + (t - 1)
    }
    /// Row of particle i's domain entry `entry` at step t = 1..K-1.
    fn row_domain(&self, i: usize, t: usize, entry: usize) -> usize {
        self.equalities() + self.n * self.k + (i * (self.k - 1) + (t - 1)) * self.ndom + entry
    }
    /// First row (the u_max entry) of step t's control cone, t = 0..K-1.
    fn row_cone(&self, t: usize) -> usize {
        self.equalities() + self.inequalities() + t * (self.nu + 1)
    }
}

/// The support points as Problem 1 sees them: d_i = x^1_0 - x^i_0, the
/// powers A^t, the weights w^i_t = |A^t d_i|^2 and the initial log-weights.
struct Deviations {
    k: usize,
    apow: Vec<DMatrix<f64>>,
    d: Vec<DVector<f64>>,
    /// w^i_t at i * K + (t - 1).
    w: Vec<f64>,
    logw: Vec<f64>,
}

impl Deviations {
    fn new(a: &DMatrix<f64>, belief: &ParticleBelief, hypothesis: &DVector<f64>, k: usize) -> Self {
        let nx = a.nrows();
        let mut apow = vec![DMatrix::<f64>::identity(nx, nx); k + 1];
        for t in 1..=k {
            apow[t] = a * &apow[t - 1];
        }
        let d: Vec<DVector<f64>> = (0..belief.len()).map(|i| hypothesis - DVector::from_column_slice(belief.particle(i))).collect();
        let mut w = Vec::with_capacity(d.len() * k);
        for di in &d {
            w.extend((1..=k).map(|t| (&apow[t] * di).norm_squared()));
        }
        // A zero weight (log -inf) would leave that particle's chain unbounded
        // below; e^-1000 is as good as zero and keeps the QP bounded.
        let logw = belief.log_weights().iter().map(|v| v.max(-1000.0)).collect();
        Self { k, apow, d, w, logw }
    }

    /// w^i_t = |A^t d_i|^2, t = 1..K.
    fn weight(&self, i: usize, t: usize) -> f64 {
        self.w[i * self.k + (t - 1)]
    }

    /// A^t d_i.
    fn deviation(&self, i: usize, t: usize) -> DVector<f64> {
        &self.apow[t] * &self.d[i]
    }
}

/// A CSC matrix written column by column, rows ascending within a column;
/// exact zeros are not stored.
struct CscColumns {
    m: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl CscColumns {
    fn new(m: usize, n: usize, nnz: usize) -> Self {
        let mut colptr = Vec::with_capacity(n + 1);
        colptr.push(0);
        Self { m, colptr, rowval: Vec::with_capacity(nnz), nzval: Vec::with_capacity(nnz) }
    }

    fn push(&mut self, row: usize, v: f64) {
        if v != 0.0 {
            self.rowval.push(row);
            self.nzval.push(v);
        }
    }

    fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }

    /// The matrix, after checking it has `n` columns and every column's rows
    /// are below `m` and strictly ascending.
    fn finish(self, what: &str, n: usize) -> Result<CscMatrix<f64>> {
        if self.colptr.len() != n + 1 {
            return Err(BeliefPlanError::QpSetup(format!("Platt QP: {what} has {} columns written, {n} counted", self.colptr.len() - 1)));
        }
        for c in 0..n {
            let rows = &self.rowval[self.colptr[c]..self.colptr[c + 1]];
            if rows.windows(2).any(|r| r[0] >= r[1]) || rows.last().is_some_and(|&r| r >= self.m) {
                return Err(BeliefPlanError::QpSetup(format!("Platt QP: {what} column {c} has rows {rows:?} (of {})", self.m)));
            }
        }
        Ok(CscMatrix::new(self.m, n, self.colptr, self.rowval, self.nzval))
    }
}

/// Problem 1 as Clarabel takes it: min 1/2 z^T P z + q^T z, A z + s = b, s in the cones.
struct PlattQp {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl PlattQp {
    fn nonzeros(&self) -> usize {
        self.a.nnz() + self.p.nnz()
    }

    /// Bytes of the matrices and vectors (CSC values and indices, q, b, colptr).
    fn matrix_bytes(&self) -> usize {
        let (vars, rows) = (self.a.n, self.a.m);
        self.nonzeros() * 16 + (2 * vars + rows) * 8 + rows * 8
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
        let l = Layout::new(&self.model, n, k);
        (l.variables(), l.equalities(), l.inequalities(), l.cone_rows())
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
        let layout = self.check_instance(belief, hypothesis, horizon)?;
        let dev = Deviations::new(&self.model.a, belief, hypothesis, horizon);
        let qp = self.assemble(&layout, &dev, hypothesis)?;
        let mut solver = DefaultSolver::new(&qp.p, &qp.q, &qp.a, &qp.b, &qp.cones, self.clarabel_settings()?)
            .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
        let setup_time = t0.elapsed().as_secs_f64();
        solver.solve();
        Ok(self.extract(&layout, &dev, hypothesis, &qp, &solver, setup_time))
    }

    /// The checks of one instance, and its layout.
    fn check_instance(&self, belief: &ParticleBelief, hypothesis: &DVector<f64>, k: usize) -> Result<Layout> {
        let nx = self.model.a.nrows();
        let n = belief.len();
        check_len("belief dimension", nx, belief.dim())?;
        check_len("hypothesis", nx, hypothesis.len())?;
        check_finite("hypothesis", hypothesis.as_slice())?;
        if k < 1 {
            return Err(BeliefPlanError::InvalidHorizon(k));
        }
        if n == 0 {
            return Err(BeliefPlanError::param("particles", 0, "the belief has no support points"));
        }
        let layout = Layout::new(&self.model, n, k);
        let nvar = layout.variables();
        if nvar > self.settings.max_variables {
            return Err(BeliefPlanError::param(
                "particles x horizon",
                format!("N = {n}, K = {k}"),
                format!("Platt's QP would have {nvar} variables, above max_variables = {}", self.settings.max_variables),
            ));
        }
        let estimate_mb = nvar as f64 * PLATT_BYTES_PER_VARIABLE / 1e6;
        if estimate_mb > self.settings.max_memory_mb {
            return Err(BeliefPlanError::param(
                "particles x horizon",
                format!("N = {n}, K = {k}"),
                format!(
                    "Platt's QP ({nvar} variables) would need about {estimate_mb:.0} MB, above max_memory_mb = {}",
                    self.settings.max_memory_mb
                ),
            ));
        }
        Ok(layout)
    }

    /// The QP's matrices, vectors and cones.
    fn assemble(&self, l: &Layout, dev: &Deviations, hypothesis: &DVector<f64>) -> Result<PlattQp> {
        let (p, q) = self.objective(l)?;
        let a = self.constraint_matrix(l, dev)?;
        let b = self.constraint_vector(l, dev, hypothesis);
        let mut cones = vec![SupportedConeT::ZeroConeT(l.equalities()), SupportedConeT::NonnegativeConeT(l.inequalities())];
        if l.bounded {
            cones.extend((0..l.k).map(|_| SupportedConeT::SecondOrderConeT(l.nu + 1)));
        }
        if p.n != a.n || q.len() != a.n || b.len() != a.m {
            return Err(BeliefPlanError::QpSetup(format!(
                "Platt QP: P {}x{}, A {}x{}, q {}, b {} do not agree",
                p.m,
                p.n,
                a.m,
                a.n,
                q.len(),
                b.len()
            )));
        }
        Ok(PlattQp { p, q, a, b, cones })
    }

    /// Objective alpha |u|^2 + (1/N) sum_i y^i_K: P = 2 alpha I on u (upper triangle), q = 1/N on y^i_K.
    fn objective(&self, l: &Layout) -> Result<(CscMatrix<f64>, Vec<f64>)> {
        let nvar = l.variables();
        let mut p = CscColumns::new(nvar, nvar, l.k * l.nu);
        for col in 0..nvar {
            if col < l.k * l.nu {
                p.push(col, 2.0 * self.settings.alpha);
            }
            p.end_column();
        }
        let mut q = vec![0.0; nvar];
        for i in 0..l.n {
            q[l.iy(i, l.k)] = 1.0 / l.n as f64;
        }
        Ok((p.finish("P", nvar)?, q))
    }

    /// A of A z + s = b, column by column from the layout's row maps:
    /// dynamics p_t - A p_{t-1} - B u_{t-1} = 0 and p_K = goal; weight
    /// inequalities -y_t + y_{t-1} - w s^T p_t <= w c; domain -p_t[j] <= ...;
    /// cones (u_max, u_t) with the u_t rows -I.
    fn constraint_matrix(&self, l: &Layout, dev: &Deviations) -> Result<CscMatrix<f64>> {
        let m = &self.model;
        let (nx, nu, k, n) = (l.nx, l.nu, l.k, l.n);
        let nnz_guess = k * nx * (nx + nu + 1) + nx + n * k * (2 + nx) + n * k * l.ndom + l.cone_rows();
        let mut a = CscColumns::new(l.rows(), l.variables(), nnz_guess);
        for t in 0..k {
            for c in 0..nu {
                debug_assert_eq!(a.colptr.len() - 1, l.iu(t, c));
                for row in 0..nx {
                    a.push(l.row_dynamics(t + 1, row), -m.b[(row, c)]);
                }
                if l.bounded {
                    a.push(l.row_cone(t) + 1 + c, -1.0);
                }
                a.end_column();
            }
        }
        // The domain entries on each coordinate.
        let entries: Vec<Vec<usize>> = (0..nx).map(|j| (0..l.ndom).filter(|&e| m.domain[e].0 == j).collect()).collect();
        for t in 1..=k {
            for (j, on_j) in entries.iter().enumerate() {
                debug_assert_eq!(a.colptr.len() - 1, l.ip(t, j));
                a.push(l.row_dynamics(t, j), 1.0);
                if t < k {
                    for row in 0..nx {
                        a.push(l.row_dynamics(t + 1, row), -m.a[(row, j)]);
                    }
                } else {
                    a.push(l.row_terminal(j), 1.0);
                }
                let slope = m.precision_slope[j];
                for i in 0..n {
                    a.push(l.row_weight(i, t), -dev.weight(i, t) * slope);
                }
                if t < k && !on_j.is_empty() {
                    for i in 0..n {
                        for &e in on_j {
                            a.push(l.row_domain(i, t, e), -1.0);
                        }
                    }
                }
                a.end_column();
            }
        }
        for i in 0..n {
            for t in 1..=k {
                debug_assert_eq!(a.colptr.len() - 1, l.iy(i, t));
                a.push(l.row_weight(i, t), -1.0);
                if t < k {
                    a.push(l.row_weight(i, t + 1), 1.0);
                }
                a.end_column();
            }
        }
        a.finish("A", l.variables())
    }

    /// b of A z + s = b: A x^1_0 in the first dynamics rows, the goal, w c
    /// (minus log w^i for t = 1) in the weight rows, -lo - (A^t d_i)[j] in
    /// the domain rows, u_max atop each cone.
    fn constraint_vector(&self, l: &Layout, dev: &Deviations, hypothesis: &DVector<f64>) -> Vec<f64> {
        let m = &self.model;
        let mut b = vec![0.0; l.rows()];
        let ax = &m.a * hypothesis;
        for row in 0..l.nx {
            b[l.row_dynamics(1, row)] = ax[row];
            b[l.row_terminal(row)] = m.goal[row];
        }
        for i in 0..l.n {
            b[l.row_weight(i, 1)] = dev.weight(i, 1) * m.precision_offset - dev.logw[i];
            for t in 2..=l.k {
                b[l.row_weight(i, t)] = dev.weight(i, t) * m.precision_offset;
            }
            for t in 1..l.k {
                let dv = dev.deviation(i, t);
                for (e, &(j, lo)) in m.domain.iter().enumerate() {
                    b[l.row_domain(i, t, e)] = -lo - dv[j];
                }
            }
        }
        if let Some(umax) = m.u_max {
            for t in 0..l.k {
                b[l.row_cone(t)] = umax;
            }
        }
        b
    }

    fn clarabel_settings(&self) -> Result<DefaultSettings<f64>> {
        let tol = self.settings.tolerance;
        DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(self.settings.max_iterations)
            .tol_feas(tol)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .time_limit(self.settings.time_limit.unwrap_or(f64::INFINITY))
            .build()
            .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))
    }

    /// The solution from Clarabel's iterate: controls, the hypothesis path
    /// rolled out from them, the objective and the recomputed violation.
    fn extract(
        &self,
        l: &Layout,
        dev: &Deviations,
        hypothesis: &DVector<f64>,
        qp: &PlattQp,
        solver: &DefaultSolver<f64>,
        setup_time: f64,
    ) -> PlattSolution {
        let sol = &solver.solution;
        let status = ClarabelStatus::new(sol.status);
        let (nx, nu, k, n) = (l.nx, l.nu, l.k, l.n);
        let z = &sol.x;
        let controls: Vec<f64> = z[..k * nu].to_vec();
        let hyp = self.hypothesis_path(hypothesis, &controls, k);
        let max_violation = self.max_violation(l, dev, z, &controls, &hyp);
        let objective =
            (0..n).map(|i| z[l.iy(i, k)]).sum::<f64>() / n as f64 + self.settings.alpha * controls.iter().map(|v| v * v).sum::<f64>();
        PlattSolution {
            status: PlattStatus::from(status.class()),
            solver_status: status.name().to_string(),
            controls,
            hypothesis_states: hyp,
            horizon: k,
            state_dim: nx,
            control_dim: nu,
            objective,
            iterations: sol.iterations,
            variables: qp.a.n,
            constraint_rows: qp.a.m,
            equality_constraints: l.equalities(),
            inequality_constraints: l.inequalities(),
            cone_rows: l.cone_rows(),
            nonzeros: qp.nonzeros(),
            paper_variables: k * nu + n,
            paper_constraints: n * (k - 1) + 1,
            primal_residual: sol.r_prim,
            dual_residual: sol.r_dual,
            gap: solver.info.gap_rel,
            max_violation,
            matrix_bytes: qp.matrix_bytes(),
            setup_time,
            solve_time: sol.solve_time,
        }
    }

    /// x^1_0..x^1_K rolled out from the controls (exactly, not the lifted p), row-major.
    fn hypothesis_path(&self, hypothesis: &DVector<f64>, controls: &[f64], k: usize) -> Vec<f64> {
        let m = &self.model;
        let nu = m.b.ncols();
        let mut hyp = Vec::with_capacity((k + 1) * m.a.nrows());
        let mut x = hypothesis.clone();
        hyp.extend(x.iter());
        for t in 0..k {
            x = &m.a * &x + &m.b * DVector::from_column_slice(&controls[t * nu..(t + 1) * nu]);
            hyp.extend(x.iter());
        }
        hyp
    }

    /// Largest violation of any constraint at (controls, their path `hyp`,
    /// the log-weights in `z`), recomputed from the model; 0 when all hold.
    fn max_violation(&self, l: &Layout, dev: &Deviations, z: &[f64], controls: &[f64], hyp: &[f64]) -> f64 {
        let m = &self.model;
        let (nx, nu, k) = (l.nx, l.nu, l.k);
        let px = |t: usize| DVector::from_column_slice(&hyp[t * nx..(t + 1) * nx]);
        // c + s^T x^1_t, t = 0..K (entry 0 unused).
        let precision: Vec<f64> = (0..=k).map(|t| m.precision_offset + m.precision_slope.dot(&px(t))).collect();
        let mut viol = 0.0f64.max((px(k) - &m.goal).amax());
        for i in 0..l.n {
            let mut yprev = dev.logw[i];
            for t in 1..=k {
                let rhs = yprev - dev.weight(i, t) * precision[t];
                let yt = z[l.iy(i, t)];
                viol = viol.max(rhs - yt);
                yprev = yt;
            }
            for t in 1..k {
                let dv = dev.deviation(i, t);
                for &(j, lo) in &m.domain {
                    viol = viol.max(lo - (hyp[t * nx + j] - dv[j]));
                }
            }
        }
        if let Some(umax) = m.u_max {
            for t in 0..k {
                let norm = controls[t * nu..(t + 1) * nu].iter().map(|v| v * v).sum::<f64>().sqrt();
                viol = viol.max(norm - umax);
            }
        }
        viol.max(0.0)
    }
}

impl From<StatusClass> for PlattStatus {
    fn from(class: StatusClass) -> Self {
        match class {
            StatusClass::Solved => PlattStatus::Solved,
            StatusClass::AlmostSolved => PlattStatus::AlmostSolved,
            StatusClass::LimitReached => PlattStatus::MaxIterations,
            StatusClass::PrimalInfeasible => PlattStatus::Infeasible,
            StatusClass::DualInfeasible | StatusClass::NumericalFailure => PlattStatus::NumericalError,
        }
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
        // The memory guard: 100 points over 20 steps are 2080 variables, about 3.5 MB.
        let small_memory = PlattSettings { max_memory_mb: 3.0, ..Default::default() };
        let e = PlattPlanner::new(PlattModel::light_dark(), small_memory).unwrap().plan(&b, 20).unwrap_err().to_string();
        assert!(e.contains("max_memory_mb") && e.contains("MB"), "{e}");
        let roomy = PlattSettings { max_memory_mb: 4.0, ..Default::default() };
        assert!(PlattPlanner::new(PlattModel::light_dark(), roomy).unwrap().plan(&b, 20).is_ok());
        assert!(PlattPlanner::new(PlattModel::light_dark(), PlattSettings { max_memory_mb: 0.0, ..Default::default() }).is_err());
        assert!(PlattPlanner::new(PlattModel::light_dark(), PlattSettings { alpha: 0.0, ..Default::default() }).is_err());
        let mut m = PlattModel::light_dark();
        m.domain = vec![(5, 0.0)];
        assert!(PlattPlanner::new(m, PlattSettings::default()).is_err());
        let b3 = GaussianMixture::new(vec![(1.0, DVector::zeros(3), DMatrix::identity(3, 3))]).unwrap().sample(10, 1).unwrap();
        assert!(PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default()).unwrap().plan(&b3, 5).is_err());
    }

    /// A model with every kind of entry: non-identity A and B, a slope on
    /// both coordinates, two domain entries on one coordinate, a bound.
    fn general_model() -> PlattModel {
        PlattModel {
            a: DMatrix::from_row_slice(2, 2, &[1.0, 0.1, -0.05, 0.98]),
            b: DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.0, 0.9]),
            precision_offset: 1.0,
            precision_slope: DVector::from_vec(vec![1.5, 0.3]),
            domain: vec![(0, -1.0), (1, -4.0), (0, -2.0)],
            goal: DVector::from_vec(vec![0.5, -0.5]),
            u_max: Some(2.0),
        }
    }

    /// Problem 1's A and b written row by row as triplets (the formulation
    /// as the module documentation states it), independently of [`Layout`].
    fn row_wise_reference(m: &PlattModel, dev: &Deviations, hyp: &DVector<f64>, n: usize, k: usize) -> (CscMatrix<f64>, Vec<f64>) {
        let (nx, nu) = (m.a.nrows(), m.b.ncols());
        let iu = |t: usize, j: usize| t * nu + j;
        let ip = |t: usize, j: usize| k * nu + (t - 1) * nx + j;
        let iy = |i: usize, t: usize| k * nu + k * nx + i * k + (t - 1);
        let (mut ti, mut tj, mut tv, mut b) = (vec![], vec![], vec![], vec![]);
        let mut row = |entries: &[(usize, f64)], rhs: f64| {
            for &(j, v) in entries.iter().filter(|e| e.1 != 0.0) {
                ti.push(b.len());
                tj.push(j);
                tv.push(v);
            }
            b.push(rhs);
        };
        for t in 1..=k {
            for r in 0..nx {
                let mut e = vec![(ip(t, r), 1.0)];
                if t > 1 {
                    e.extend((0..nx).map(|c| (ip(t - 1, c), -m.a[(r, c)])));
                }
                e.extend((0..nu).map(|c| (iu(t - 1, c), -m.b[(r, c)])));
                row(&e, if t == 1 { (&m.a * hyp)[r] } else { 0.0 });
            }
        }
        for r in 0..nx {
            row(&[(ip(k, r), 1.0)], m.goal[r]);
        }
        for i in 0..n {
            for t in 1..=k {
                let w = (&dev.apow[t] * &dev.d[i]).norm_squared();
                let mut e = vec![(iy(i, t), -1.0)];
                if t > 1 {
                    e.push((iy(i, t - 1), 1.0));
                }
                e.extend((0..nx).map(|j| (ip(t, j), -w * m.precision_slope[j])));
                row(&e, w * m.precision_offset - if t == 1 { dev.logw[i] } else { 0.0 });
            }
        }
        for i in 0..n {
            for t in 1..k {
                let dv = &dev.apow[t] * &dev.d[i];
                for &(j, lo) in &m.domain {
                    row(&[(ip(t, j), -1.0)], -lo - dv[j]);
                }
            }
        }
        for t in 0..k {
            row(&[], m.u_max.unwrap());
            for j in 0..nu {
                row(&[(iu(t, j), -1.0)], 0.0);
            }
        }
        let rows = b.len();
        (CscMatrix::new_from_triplets(rows, k * nu + k * nx + n * k, ti, tj, tv), b)
    }

    #[test]
    fn the_column_assembly_is_the_row_wise_formulation() {
        for (model, n, k) in [(general_model(), 30, 6), (PlattModel::light_dark(), 40, 5), (general_model(), 7, 1)] {
            let planner = PlattPlanner::new(model, PlattSettings::default()).unwrap();
            let mut b = small(n);
            if k == 1 {
                // A particle at the hypothesis: zero weights, entries not stored.
                b.particles_mut()[..2].copy_from_slice(&[0.3, -0.2]);
            }
            let hyp = DVector::from_vec(vec![0.3, -0.2]);
            let layout = planner.check_instance(&b, &hyp, k).unwrap();
            let dev = Deviations::new(&planner.model.a, &b, &hyp, k);
            let qp = planner.assemble(&layout, &dev, &hyp).unwrap();
            let (a_ref, b_ref) = row_wise_reference(&planner.model, &dev, &hyp, n, k);
            assert_eq!((qp.a.m, qp.a.n), (a_ref.m, a_ref.n));
            assert_eq!(qp.a.colptr, a_ref.colptr, "same pattern, column counts");
            assert_eq!(qp.a.rowval, a_ref.rowval, "same pattern, rows");
            assert_eq!(qp.a.nzval, a_ref.nzval, "same values");
            assert_eq!(qp.b, b_ref);
            assert_eq!(qp.a.m, layout.rows());
            let (v, e, i, c) = planner.counts(n, k);
            assert_eq!((qp.a.n, qp.a.m), (v, e + i + c));
            assert_eq!(qp.p.nnz(), k * 2, "P = 2 alpha I on the controls only");
            assert!(qp.p.nzval.iter().all(|&v| v == 0.8));
        }
    }

    #[test]
    fn clarabel_statuses_map_to_platt_statuses() {
        let b = small(40);
        let capped = PlattPlanner::new(general_model(), PlattSettings { max_iterations: 2, ..Default::default() }).unwrap();
        let s = capped.plan(&b, 6).unwrap();
        assert_eq!((s.status, s.solver_status.as_str(), s.iterations), (PlattStatus::MaxIterations, "MaxIterations", 2));
        assert!(!s.is_success());
        let mut tight = PlattModel::light_dark();
        tight.u_max = Some(0.01);
        let s = PlattPlanner::new(tight, PlattSettings::default()).unwrap().plan(&b, 5).unwrap();
        assert_eq!((s.status, s.solver_status.as_str()), (PlattStatus::Infeasible, "PrimalInfeasible"));
        assert!(s.max_violation > 0.1, "the goal is out of reach: {}", s.max_violation);
        assert_eq!(PlattStatus::from(StatusClass::DualInfeasible), PlattStatus::NumericalError);
        assert_eq!(PlattStatus::from(StatusClass::NumericalFailure), PlattStatus::NumericalError);
        assert_eq!(PlattStatus::from(StatusClass::AlmostSolved), PlattStatus::AlmostSolved);
    }
}
