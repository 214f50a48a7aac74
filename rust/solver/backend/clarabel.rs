//! What the two Clarabel backends share: the CSC pattern builder, the
//! settings, and a cached solver that takes new values through
//! `update_P/q/A/b` (presolve off, so the pattern is fixed per shape).
//!
//! Clarabel solves `min 1/2 z^T P z + q^T z  s.t.  A z + s = b, s in K`.
//! Rows: [equalities (zero cone)] [the control bounds, `BoundRows` order].

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};

use super::{QpOutcome, QpStep};
use crate::constraints::{BoundRows, BoundSide, ColumnRows};
use crate::error::{BeliefPlanError, Result};
use crate::solver::clarabel_status::{ClarabelStatus, StatusClass};
use crate::solver::settings::SqpSettings;

/// Builds a CSC pattern column by column (values zero).
pub(super) struct CscBuilder {
    m: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
}

impl CscBuilder {
    pub fn new(m: usize) -> Self {
        Self { m, colptr: vec![0], rowval: Vec::new() }
    }
    pub fn push(&mut self, row: usize) {
        debug_assert!(row < self.m);
        self.rowval.push(row);
    }
    /// The bound rows of one control column (offset by the first bound row), in row order.
    pub fn push_bounds(&mut self, rows: ColumnRows, first: usize) {
        for r in [rows.cone, rows.upper, rows.lower].into_iter().flatten() {
            self.push(first + r);
        }
    }
    pub fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }
    pub fn finish(self) -> CscMatrix<f64> {
        let n = self.colptr.len() - 1;
        let nnz = self.rowval.len();
        CscMatrix::new(self.m, n, self.colptr, self.rowval, vec![0.0; nnz])
    }
}

/// Writes the constant A entries of the bound rows of control column `var`,
/// whose bound entries start at `idx` (they follow its `skip` other entries).
pub(super) fn write_bound_entries(nzval: &mut [f64], idx: usize, rows: ColumnRows) {
    let mut i = idx;
    for (r, side) in [(rows.cone, BoundSide::Cone), (rows.upper, BoundSide::Upper), (rows.lower, BoundSide::Lower)] {
        if r.is_some() {
            nzval[i] = BoundRows::coefficient(side);
            i += 1;
        }
    }
}

/// The cones of `n_eq` equality rows and the bound rows.
pub(super) fn cones(n_eq: usize, rows: &BoundRows) -> Vec<SupportedConeT<f64>> {
    let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
    for _ in 0..rows.cones() {
        cones.push(SupportedConeT::SecondOrderConeT(rows.cone_size()));
    }
    if rows.box_rows() > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(rows.box_rows()));
    }
    cones
}

/// Clarabel's settings for the SQP's QPs.
pub(super) fn clarabel_settings(settings: &SqpSettings) -> Result<DefaultSettings<f64>> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(settings.qp_max_iterations)
        .tol_feas(settings.qp_tolerance)
        // Clarabel stops at an absolute *or* a relative gap. The relative one
        // alone leaves s^T z ~ tol |QP objective|, and the QP's objective
        // (q = g - P u with a stiff penalty's P) can be 1e2-1e4 times the
        // SQP's scale: the SQP's complementarity then stalls just above its
        // tolerance. So the gap must be small in absolute terms too (or
        // relative to 1e-4 x tol, which only a huge objective reaches).
        .tol_gap_abs(settings.qp_tolerance)
        .tol_gap_rel(settings.qp_tolerance * 1e-4)
        .tol_ktratio(1e-8)
        .build()
        .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))
}

/// One QP shape's data and its (reusable) Clarabel solver.
pub(super) struct ClarabelQp {
    pub p: CscMatrix<f64>,
    pub q: Vec<f64>,
    pub a: CscMatrix<f64>,
    pub b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    solver: Option<DefaultSolver<f64>>,
    settings: DefaultSettings<f64>,
    reuse: bool,
    /// Controls (the first variables), equality rows, the terminal rows' start,
    /// and the state component of each terminal row (the goal's components).
    nv: usize,
    n_eq: usize,
    terminal_row: usize,
    goal_rows: Vec<usize>,
}

impl ClarabelQp {
    /// A QP with patterns `p` and `a` whose rows are `n_eq` equalities (the
    /// last of them x_K[i] = goal[i], one per entry of `goal_rows`) and then `rows`.
    pub fn new(
        p: CscMatrix<f64>,
        a: CscMatrix<f64>,
        n_eq: usize,
        goal_rows: Vec<usize>,
        nv: usize,
        rows: &BoundRows,
        settings: &SqpSettings,
    ) -> Result<Self> {
        let mut b = vec![0.0; a.m];
        rows.write_rhs(&mut b[n_eq..]);
        Ok(Self {
            q: vec![0.0; p.n],
            p,
            a,
            b,
            cones: cones(n_eq, rows),
            solver: None,
            settings: clarabel_settings(settings)?,
            reuse: settings.reuse_qp_solver,
            nv,
            n_eq,
            terminal_row: n_eq - goal_rows.len(),
            goal_rows,
        })
    }

    /// Drops the solver: the next QP sets one up from its own data. Called
    /// at the start of every SQP solve, so a solver is reused only within a
    /// solve: Clarabel's `update_*` keep the equilibration of the data the
    /// solver was set up with, and a solver carried over from an earlier
    /// plan made the same input give different plans (controls apart by up
    /// to 0.6 on generated maps) depending on the planner's history.
    pub fn forget(&mut self) {
        self.solver = None;
    }

    /// Solves the QP with the current data into `step`.
    pub fn solve(&mut self, step: &mut QpStep) -> Result<QpOutcome> {
        let setup = |e| BeliefPlanError::QpSetup(format!("{e:?}"));
        match self.solver.as_mut() {
            Some(s) if self.reuse => {
                s.update_P(&self.p.nzval).map_err(setup)?;
                s.update_q(&self.q).map_err(setup)?;
                s.update_A(&self.a.nzval).map_err(setup)?;
                s.update_b(&self.b).map_err(setup)?;
            }
            _ => {
                let s = DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &self.cones, self.settings.clone())
                    .map_err(|e| BeliefPlanError::QpSetup(format!("{e:?}")))?;
                self.solver = Some(s);
            }
        }
        let s = self.solver.as_mut().expect("built above");
        s.solve();
        step.iterations = s.solution.iterations;
        let status = ClarabelStatus::new(s.solution.status);
        let outcome = match status.class() {
            StatusClass::Solved | StatusClass::AlmostSolved => QpOutcome::Solved,
            StatusClass::PrimalInfeasible => QpOutcome::Infeasible,
            _ => QpOutcome::Failed(format!("Clarabel: {}", status.name())),
        };
        if outcome == QpOutcome::Solved {
            let (x, z) = (&s.solution.x, &s.solution.z);
            step.controls.copy_from_slice(&x[..self.nv]);
            // Components the goal leaves free have no row: their multiplier is 0.
            step.terminal_multiplier.iter_mut().for_each(|l| *l = 0.0);
            for (r, &i) in self.goal_rows.iter().enumerate() {
                step.terminal_multiplier[i] = z[self.terminal_row + r];
            }
            step.bound_duals.copy_from_slice(&z[self.n_eq..]);
        }
        Ok(outcome)
    }
}
