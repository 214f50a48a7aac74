//! The QP of one SQP step, in condensed or sparse form, solved by Clarabel.
//!
//! Clarabel solves `min 1/2 z^T P z + q^T z  s.t.  A z + s = b, s in K`.
//! Rows are laid out as [equalities (zero cone)] [one second-order cone
//! (u_max, u_t) per step] [box upper rows] [box lower rows]; the bound rows
//! touch only the control variables, which come first in both forms, so the
//! multipliers of the bounds mean the same in both.
//!
//! The sparsity pattern is fixed per (form, horizon, dimensions): every entry
//! that can be non-zero is stored, so a Clarabel solver built once takes new
//! values through `update_P/q/A/b` (presolve off).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use super::settings::{QpForm, SqpSettings};
use crate::cost::Trajectory;
use crate::error::{BeliefPlanError, Result};
use crate::problem::PlanningProblem;

/// Outcome of one QP solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum QpOutcome {
    Solved,
    Infeasible,
    Failed,
}

/// Builds the CSC pattern column by column.
struct CscBuilder {
    m: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
}

impl CscBuilder {
    fn new(m: usize) -> Self {
        Self { m, colptr: vec![0], rowval: Vec::new() }
    }
    fn push(&mut self, row: usize) {
        debug_assert!(row < self.m);
        self.rowval.push(row);
    }
    fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }
    fn finish(self) -> CscMatrix<f64> {
        let n = self.colptr.len() - 1;
        let nnz = self.rowval.len();
        CscMatrix::new(self.m, n, self.colptr, self.rowval, vec![0.0; nnz])
    }
}

/// Matrices, index maps and the (reusable) Clarabel solver of one QP shape.
pub(crate) struct QpWorkspace {
    pub form: QpForm,
    horizon: usize,
    nx: usize,
    nu: usize,
    /// Control variables K n_u (first in z).
    nv: usize,
    nz: usize,
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    terminal_row: usize,
    soc_row: Option<usize>,
    /// (variable, row) of finite upper / lower box bounds.
    box_upper: Vec<(usize, usize, f64)>,
    box_lower: Vec<(usize, usize, f64)>,
    solver: Option<DefaultSolver<f64>>,
    clarabel_settings: DefaultSettings<f64>,
    reuse: bool,
    a_fixed: bool,
    a_written: bool,
    // Condensed buffers.
    hess: DMatrix<f64>,
    /// Terminal Jacobian C = dx_K/du (n_x x K n_u).
    pub cterm: DMatrix<f64>,
    ps: Vec<DMatrix<f64>>,
    ls: Vec<DMatrix<f64>>,
    tbuf: DMatrix<f64>,
    tnext: DMatrix<f64>,
    blk: DMatrix<f64>,
    mbuf: DMatrix<f64>,
    mnext: DMatrix<f64>,
    /// Solution (z) and duals of the last solve.
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    pub iterations: u32,
    /// Clarabel's status of the last solve, as it names it.
    pub last_status: String,
    pub solve_time: f64,
}

impl QpWorkspace {
    pub fn new(problem: &PlanningProblem, horizon: usize, form: QpForm, settings: &SqpSettings) -> Result<Self> {
        let nx = problem.state_dim();
        let nu = problem.control_dim();
        let k = horizon;
        let nv = k * nu;
        let nz = match form {
            QpForm::Sparse => nv + k * nx,
            _ => nv,
        };
        let n_eq = match form {
            QpForm::Sparse => (k + 1) * nx,
            _ => nx,
        };
        let terminal_row = n_eq - nx;
        let soc_rows = if problem.u_max().is_some() { k * (nu + 1) } else { 0 };
        let soc_row = problem.u_max().map(|_| n_eq);
        let mut row = n_eq + soc_rows;
        let mut box_upper = Vec::new();
        let mut box_lower = Vec::new();
        if let Some(hi) = problem.control_upper() {
            for t in 0..k {
                for i in 0..nu {
                    if hi[i].is_finite() {
                        box_upper.push((t * nu + i, row, hi[i]));
                        row += 1;
                    }
                }
            }
        }
        if let Some(lo) = problem.control_lower() {
            for t in 0..k {
                for i in 0..nu {
                    if lo[i].is_finite() {
                        box_lower.push((t * nu + i, row, lo[i]));
                        row += 1;
                    }
                }
            }
        }
        let m = row;
        // Per-variable box rows, for building columns in row order.
        let mut up_of = vec![None; nv];
        let mut lo_of = vec![None; nv];
        for &(j, r, _) in &box_upper {
            up_of[j] = Some(r);
        }
        for &(j, r, _) in &box_lower {
            lo_of[j] = Some(r);
        }

        // P (upper triangle) pattern.
        let mut pb = CscBuilder::new(nz);
        match form {
            QpForm::Sparse => {
                for t in 0..k {
                    for i in 0..nu {
                        for r in 0..=i {
                            pb.push(t * nu + r);
                        }
                        pb.end_column();
                    }
                }
                for t in 0..k {
                    for i in 0..nx {
                        for r in 0..=i {
                            pb.push(nv + t * nx + r);
                        }
                        pb.end_column();
                    }
                }
            }
            _ => {
                for j in 0..nv {
                    for r in 0..=j {
                        pb.push(r);
                    }
                    pb.end_column();
                }
            }
        }
        let p = pb.finish();

        // A pattern.
        let mut ab = CscBuilder::new(m);
        for j in 0..nv {
            let (t, i) = (j / nu, j % nu);
            match form {
                QpForm::Sparse => {
                    for r in 0..nx {
                        ab.push(t * nx + r); // -B_t column in dynamics block t
                    }
                }
                _ => {
                    for r in 0..nx {
                        ab.push(r); // terminal Jacobian column
                    }
                }
            }
            if let Some(s0) = soc_row {
                ab.push(s0 + t * (nu + 1) + 1 + i);
            }
            if let Some(r) = up_of[j] {
                ab.push(r);
            }
            if let Some(r) = lo_of[j] {
                ab.push(r);
            }
            ab.end_column();
        }
        if form == QpForm::Sparse {
            // y_t, t = 1..K: +I in block t-1, -A_t column in block t (t < K) or +I in the terminal block (t = K).
            for t in 1..=k {
                for i in 0..nx {
                    ab.push((t - 1) * nx + i);
                    if t < k {
                        for r in 0..nx {
                            ab.push(t * nx + r);
                        }
                    } else {
                        ab.push(terminal_row + i);
                    }
                    ab.end_column();
                }
            }
        }
        let a = ab.finish();

        let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
        if soc_row.is_some() {
            for _ in 0..k {
                cones.push(SupportedConeT::SecondOrderConeT(nu + 1));
            }
        }
        if !box_upper.is_empty() || !box_lower.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(box_upper.len() + box_lower.len()));
        }

        let clarabel_settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(settings.qp_max_iterations)
            .tol_feas(settings.qp_tolerance)
            .tol_gap_abs(settings.qp_tolerance)
            .tol_gap_rel(settings.qp_tolerance)
            .tol_ktratio(1e-8)
            .build()
            .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;

        let mut b = vec![0.0; m];
        if let (Some(s0), Some(umax)) = (soc_row, problem.u_max()) {
            for t in 0..k {
                b[s0 + t * (nu + 1)] = umax;
            }
        }
        for &(_, r, hi) in &box_upper {
            b[r] = hi;
        }
        for &(_, r, lo) in &box_lower {
            b[r] = -lo;
        }
        let mut ws = Self {
            form,
            horizon: k,
            nx,
            nu,
            nv,
            nz,
            q: vec![0.0; nz],
            b,
            p,
            a,
            cones,
            terminal_row,
            soc_row,
            box_upper,
            box_lower,
            solver: None,
            clarabel_settings,
            reuse: settings.reuse_qp_solver,
            a_fixed: problem.dynamics().is_linear(),
            a_written: false,
            hess: DMatrix::zeros(if form == QpForm::Sparse { 0 } else { nv }, if form == QpForm::Sparse { 0 } else { nv }),
            cterm: DMatrix::zeros(nx, nv),
            ps: vec![DMatrix::zeros(nx, nx); k],
            ls: vec![DMatrix::zeros(nu, nx); k],
            tbuf: DMatrix::zeros(nx, nu),
            tnext: DMatrix::zeros(nx, nu),
            blk: DMatrix::zeros(nu, nu),
            mbuf: DMatrix::zeros(nx, nx),
            mnext: DMatrix::zeros(nx, nx),
            x: vec![0.0; nz],
            z: vec![0.0; m],
            iterations: 0,
            last_status: String::new(),
            solve_time: 0.0,
        };
        ws.write_constant_a_entries();
        Ok(ws)
    }

    pub fn matches(&self, horizon: usize, form: QpForm, nx: usize, nu: usize) -> bool {
        self.horizon == horizon && self.form == form && self.nx == nx && self.nu == nu
    }

    /// Entries of A that never change (SOC -I, box +-1, sparse-form +I).
    fn write_constant_a_entries(&mut self) {
        let nv = self.nv;
        let nx = self.nx;
        let (colptr, rowval, nzval) = (&self.a.colptr, &self.a.rowval, &mut self.a.nzval);
        for j in 0..self.nz {
            for idx in colptr[j]..colptr[j + 1] {
                let r = rowval[idx];
                if j < nv {
                    if let Some(s0) = self.soc_row {
                        let soc_end = s0 + self.horizon * (self.nu + 1);
                        if r >= s0 && r < soc_end {
                            nzval[idx] = -1.0;
                        }
                    }
                    if self.box_upper.iter().any(|&(v, br, _)| v == j && br == r) {
                        nzval[idx] = 1.0;
                    }
                    if self.box_lower.iter().any(|&(v, br, _)| v == j && br == r) {
                        nzval[idx] = -1.0;
                    }
                } else {
                    // y columns: the first entry is +I in block t-1; for y_K the second is the terminal +I.
                    let t = (j - nv) / nx + 1;
                    if idx == colptr[j] || (t == self.horizon && idx == colptr[j] + 1) {
                        nzval[idx] = 1.0;
                    }
                }
            }
        }
    }

    /// Terminal Jacobian C_s = Phi(K, s+1) B_s by a backward sweep.
    pub fn terminal_jacobian(&mut self, traj: &Trajectory) {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        self.mbuf.fill_with_identity();
        for s in (0..k).rev() {
            let mut cs = self.cterm.view_mut((0, s * nu), (nx, nu));
            cs.gemm(1.0, &self.mbuf, &traj.b[s], 0.0);
            if s > 0 {
                self.mnext.gemm(1.0, &self.mbuf, &traj.a[s], 0.0);
                std::mem::swap(&mut self.mbuf, &mut self.mnext);
            }
        }
    }

    /// Assembles the QP at the current iterate (`traj` rolled out with
    /// derivatives, `grad` = dJ/du there, `u` the controls) with the stage
    /// Hessians `hess` (`traj.stage_hess`, PSD; the condensed form also takes
    /// indefinite ones whose reduced Hessian is positive definite).
    pub fn assemble(&mut self, problem: &PlanningProblem, traj: &Trajectory, hess: &[DMatrix<f64>], grad: &[f64], u: &[f64]) {
        self.terminal_jacobian(traj);
        match self.form {
            QpForm::Sparse => self.assemble_sparse(problem, traj, hess, u),
            _ => self.assemble_condensed(problem, traj, hess, grad, u),
        }
    }

    fn assemble_condensed(&mut self, problem: &PlanningProblem, traj: &Trajectory, hess: &[DMatrix<f64>], grad: &[f64], u: &[f64]) {
        let (nx, nu, k, nv) = (self.nx, self.nu, self.horizon, self.nv);
        let v2 = 2.0 * problem.control_weight();
        // P_s backward, L_s = B_s^T P_s.
        self.ps[k - 1].copy_from(&hess[k - 1]);
        for s in (0..k - 1).rev() {
            // P_s = H_{s+1} + A_{s+1}^T P_{s+1} A_{s+1}
            let (head, tail) = self.ps.split_at_mut(s + 1);
            self.mbuf.gemm(1.0, &tail[0], &traj.a[s + 1], 0.0);
            head[s].copy_from(&hess[s]);
            head[s].gemm_tr(1.0, &traj.a[s + 1], &self.mbuf, 1.0);
        }
        for s in 0..k {
            self.ls[s].gemm_tr(1.0, &traj.b[s], &self.ps[s], 0.0);
        }
        for r in 0..k {
            self.tbuf.copy_from(&traj.b[r]);
            for s in r..k {
                self.blk.gemm(1.0, &self.ls[s], &self.tbuf, 0.0);
                if s == r {
                    self.blk += &v2;
                }
                for i in 0..nu {
                    for j in 0..nu {
                        self.hess[(s * nu + i, r * nu + j)] = self.blk[(i, j)];
                        self.hess[(r * nu + j, s * nu + i)] = self.blk[(i, j)];
                    }
                }
                if s + 1 < k {
                    self.tnext.gemm(1.0, &traj.a[s + 1], &self.tbuf, 0.0);
                    std::mem::swap(&mut self.tbuf, &mut self.tnext);
                }
            }
        }
        // Symmetrise exactly (the diagonal blocks come from one product).
        // P nzval: column j holds rows 0..=j.
        let mut idx = 0;
        for j in 0..nv {
            for i in 0..=j {
                self.p.nzval[idx] = 0.5 * (self.hess[(i, j)] + self.hess[(j, i)]);
                idx += 1;
            }
        }
        // q = g - P u.
        let uvec = DVector::from_column_slice(u);
        let pu = &self.hess * &uvec;
        for j in 0..nv {
            self.q[j] = grad[j] - pu[j];
        }
        // A: terminal Jacobian columns (first nx entries of each column).
        if !(self.a_fixed && self.a_written) {
            for j in 0..nv {
                let start = self.a.colptr[j];
                for r in 0..nx {
                    self.a.nzval[start + r] = self.cterm[(r, j)];
                }
            }
            self.a_written = true;
        }
        // b_eq = goal - x_K + C u.
        let cu = &self.cterm * &uvec;
        let goal = problem.goal();
        let xk = traj.terminal();
        for r in 0..nx {
            self.b[r] = goal[r] - xk[r] + cu[r];
        }
    }

    fn assemble_sparse(&mut self, problem: &PlanningProblem, traj: &Trajectory, hess: &[DMatrix<f64>], u: &[f64]) {
        let (nx, nu, k, nv) = (self.nx, self.nu, self.horizon, self.nv);
        let v2 = 2.0 * problem.control_weight();
        // P.
        let mut idx = 0;
        for _t in 0..k {
            for i in 0..nu {
                for r in 0..=i {
                    self.p.nzval[idx] = v2[(r, i)];
                    idx += 1;
                }
            }
        }
        for t in 0..k {
            let h = &hess[t];
            for i in 0..nx {
                for r in 0..=i {
                    self.p.nzval[idx] = 0.5 * (h[(r, i)] + h[(i, r)]);
                    idx += 1;
                }
            }
        }
        // q: 0 for controls, g_t - H_t xbar_t for y_t.
        for j in 0..nv {
            self.q[j] = 0.0;
        }
        for t in 1..=k {
            let hx = &hess[t - 1] * &traj.states[t];
            for i in 0..nx {
                self.q[nv + (t - 1) * nx + i] = traj.stage_grad[t - 1][i] - hx[i];
            }
        }
        // A: -B_t in control columns, -A_t in y_t columns (t < K).
        if !(self.a_fixed && self.a_written) {
            for j in 0..nv {
                let (t, i) = (j / nu, j % nu);
                let start = self.a.colptr[j];
                for r in 0..nx {
                    self.a.nzval[start + r] = -traj.b[t][(r, i)];
                }
            }
            for t in 1..k {
                for i in 0..nx {
                    let j = nv + (t - 1) * nx + i;
                    let start = self.a.colptr[j] + 1;
                    for r in 0..nx {
                        self.a.nzval[start + r] = -traj.a[t][(r, i)];
                    }
                }
            }
            self.a_written = true;
        }
        // b: dynamics residual offsets and the goal.
        let mut rhs = DVector::zeros(nx);
        for t in 0..k {
            // rhs_t = xbar_{t+1} - A_t xbar_t - B_t ubar_t (the A_0 x_0 term stays for t = 0).
            rhs.copy_from(&traj.states[t + 1]);
            if t > 0 {
                rhs.gemv(-1.0, &traj.a[t], &traj.states[t], 1.0);
            }
            let ut = DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
            rhs.gemv(-1.0, &traj.b[t], &ut, 1.0);
            for r in 0..nx {
                self.b[t * nx + r] = rhs[r];
            }
        }
        let goal = problem.goal();
        for r in 0..nx {
            self.b[self.terminal_row + r] = goal[r];
        }
    }

    /// Solves the assembled QP. On success `self.x` holds z and `self.z` the duals.
    pub fn solve(&mut self) -> Result<QpOutcome> {
        let fresh = !(self.reuse && self.solver.is_some());
        if fresh {
            let solver = DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &self.cones, self.clarabel_settings.clone())
                .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
            self.solver = Some(solver);
        } else {
            let s = self.solver.as_mut().expect("checked");
            let upd = (|| {
                s.update_P(&self.p.nzval)?;
                s.update_q(&self.q)?;
                s.update_A(&self.a.nzval)?;
                s.update_b(&self.b)
            })();
            upd.map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
        }
        let s = self.solver.as_mut().expect("built above");
        s.solve();
        self.iterations = s.solution.iterations;
        self.solve_time = s.solution.solve_time;
        self.last_status = format!("{:?}", s.solution.status);
        let outcome = match s.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => QpOutcome::Solved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => QpOutcome::Infeasible,
            _ => QpOutcome::Failed,
        };
        if outcome == QpOutcome::Solved {
            self.x.copy_from_slice(&s.solution.x);
            self.z.copy_from_slice(&s.solution.z);
        }
        Ok(outcome)
    }

    /// Stores a solution found without Clarabel (the bound-free QP whose
    /// solution meets the bounds): zero multipliers for the bounds.
    pub fn set_bound_free_solution(&mut self, controls: &[f64], lambda: &DVector<f64>) {
        self.x[..self.nv].copy_from_slice(controls);
        self.z.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..self.nx {
            self.z[self.terminal_row + i] = lambda[i];
        }
        self.iterations = 0;
    }

    /// The new controls from the last solve.
    pub fn controls(&self) -> &[f64] {
        &self.x[..self.nv]
    }

    /// Multiplier of x_K = goal.
    pub fn terminal_multiplier(&self) -> &[f64] {
        &self.z[self.terminal_row..self.terminal_row + self.nx]
    }

    /// Minimum-norm correction of `u` toward `C du = residual`, using only the
    /// steps whose bounds are inactive (so the bounds stay met). `self.cterm`
    /// must hold the terminal Jacobian at `u`. False when no correction applies.
    pub fn feasibility_correction(&self, problem: &PlanningProblem, u: &mut [f64], residual: &DVector<f64>) -> bool {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        let margin = 1e-7;
        let free: Vec<usize> = (0..k * nu)
            .filter(|&j| {
                let t = j / nu;
                let soc_ok = problem
                    .u_max()
                    .is_none_or(|umax| u[t * nu..(t + 1) * nu].iter().map(|v| v * v).sum::<f64>().sqrt() < umax * (1.0 - margin));
                let hi_ok = problem.control_upper().is_none_or(|hi| {
                    let h = hi[j % nu];
                    !h.is_finite() || u[j] < h - margin * (1.0 + h.abs())
                });
                let lo_ok = problem.control_lower().is_none_or(|lo| {
                    let l = lo[j % nu];
                    !l.is_finite() || u[j] > l + margin * (1.0 + l.abs())
                });
                soc_ok && hi_ok && lo_ok
            })
            .collect();
        if free.is_empty() {
            return false;
        }
        let mut m = DMatrix::zeros(nx, nx);
        for &j in &free {
            for a in 0..nx {
                for b in 0..nx {
                    m[(a, b)] += self.cterm[(a, j)] * self.cterm[(b, j)];
                }
            }
        }
        let Some(chol) = m.cholesky() else {
            return false;
        };
        let y = chol.solve(residual);
        let mut cand = u.to_vec();
        for &j in &free {
            let mut d = 0.0;
            for a in 0..nx {
                d += self.cterm[(a, j)] * y[a];
            }
            cand[j] += d;
        }
        // Keep the bounds.
        for t in 0..k {
            let mut ut = cand[t * nu..(t + 1) * nu].to_vec();
            problem.project_control(&mut ut);
            if ut != cand[t * nu..(t + 1) * nu] {
                return false;
            }
        }
        u.copy_from_slice(&cand);
        true
    }

    /// KKT residuals of the NLP at controls `u` with gradient `grad`, using
    /// the last QP's multipliers: (stationarity inf-norm, largest |s^T z| of a bound cone).
    /// `self.cterm` must hold the terminal Jacobian at `u`.
    pub fn kkt_residuals(&self, problem: &PlanningProblem, grad: &[f64], u: &[f64]) -> (f64, f64) {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        let lam = self.terminal_multiplier();
        let mut r = grad.to_vec();
        for (j, rj) in r.iter_mut().enumerate() {
            for i in 0..nx {
                *rj += self.cterm[(i, j)] * lam[i];
            }
        }
        let mut comp = 0.0f64;
        if let (Some(s0), Some(umax)) = (self.soc_row, problem.u_max()) {
            for t in 0..k {
                let base = s0 + t * (nu + 1);
                let mut sz = umax * self.z[base];
                for i in 0..nu {
                    let zi = self.z[base + 1 + i];
                    r[t * nu + i] -= zi;
                    sz += zi * u[t * nu + i];
                }
                comp = comp.max(sz.abs());
            }
        }
        for &(j, row, hi) in &self.box_upper {
            r[j] += self.z[row];
            comp = comp.max((self.z[row] * (hi - u[j])).abs());
        }
        for &(j, row, lo) in &self.box_lower {
            r[j] -= self.z[row];
            comp = comp.max((self.z[row] * (u[j] - lo)).abs());
        }
        (r.iter().fold(0.0f64, |m, v| m.max(v.abs())), comp)
    }
}
