//! The condensed QP: the controls v only, the states eliminated through the
//! linearised dynamics. P is the dense reduced Hessian
//! sum_t M_t^T H_t M_t + 2V (M_t = dy_t/dv), with the cross blocks folded
//! into stage form ([`super::fold_cross`]), A's equality rows the terminal
//! Jacobian C v = goal - x_K + C u, then the bound rows.

use nalgebra::{DMatrix, DVector};

use super::clarabel::{write_bound_entries, ClarabelQp, CscBuilder};
use super::{ForgetSolver, QpBackend, QpModel, QpOutcome, QpStep};
use crate::constraints::BoundRows;
use crate::error::Result;
use crate::problem::PlanningProblem;
use crate::solver::settings::SqpSettings;

/// Clarabel on the condensed form, with the buffers of the reduction.
pub(crate) struct CondensedQp {
    qp: ClarabelQp,
    /// The state component of each terminal row.
    goal_rows: Vec<usize>,
    nu: usize,
    horizon: usize,
    a_fixed: bool,
    a_written: bool,
    hess: DMatrix<f64>,
    ps: Vec<DMatrix<f64>>,
    ls: Vec<DMatrix<f64>>,
    tbuf: DMatrix<f64>,
    tnext: DMatrix<f64>,
    blk: DMatrix<f64>,
    nblk: DMatrix<f64>,
    mbuf: DMatrix<f64>,
    fold_hess: Vec<DMatrix<f64>>,
    fold_n: Vec<DMatrix<f64>>,
}

impl CondensedQp {
    pub fn new(problem: &PlanningProblem, horizon: usize, rows: &BoundRows, settings: &SqpSettings) -> Result<Self> {
        let (nx, nu, k) = (problem.state_dim(), problem.control_dim(), horizon);
        let nv = k * nu;
        let mut pb = CscBuilder::new(nv);
        for j in 0..nv {
            for r in 0..=j {
                pb.push(r);
            }
            pb.end_column();
        }
        let goal_rows = problem.goal_indices();
        let ng = goal_rows.len();
        let mut ab = CscBuilder::new(ng + rows.len());
        for j in 0..nv {
            for r in 0..ng {
                ab.push(r);
            }
            ab.push_bounds(rows.column(j), ng);
            ab.end_column();
        }
        let mut qp = ClarabelQp::new(pb.finish(), ab.finish(), ng, goal_rows.clone(), nv, rows, settings)?;
        for j in 0..nv {
            write_bound_entries(&mut qp.a.nzval, qp.a.colptr[j] + ng, rows.column(j));
        }
        Ok(Self {
            qp,
            goal_rows,
            nu,
            horizon: k,
            a_fixed: problem.dynamics().is_linear(),
            a_written: false,
            hess: DMatrix::zeros(nv, nv),
            ps: vec![DMatrix::zeros(nx, nx); k],
            ls: vec![DMatrix::zeros(nu, nx); k],
            tbuf: DMatrix::zeros(nx, nu),
            tnext: DMatrix::zeros(nx, nu),
            blk: DMatrix::zeros(nu, nu),
            nblk: DMatrix::zeros(nu, nu),
            mbuf: DMatrix::zeros(nx, nx),
            fold_hess: vec![DMatrix::zeros(nx, nx); k],
            fold_n: vec![DMatrix::zeros(nx, nu); k],
        })
    }

    /// The reduced Hessian into `self.hess`: P_s backward (P_s = H_{s+1} +
    /// A_{s+1}^T P_{s+1} A_{s+1}), L_s = B_s^T P_s, then the blocks; the
    /// folded cross terms dy_s^T N_s dv_s add N_s^T dy_s/dv_r to block (s, r), s > r.
    fn reduced_hessian(&mut self, m: &QpModel<'_>) {
        let (nu, k) = (self.nu, self.horizon);
        let traj = m.traj;
        let folded = m.cross.is_some() || m.input_cross.is_some();
        match m.cross {
            Some(cross) => super::fold_cross(traj, m.hess, cross, &mut self.fold_hess, &mut self.fold_n),
            None if folded => {
                for (h, src) in self.fold_hess.iter_mut().zip(m.hess) {
                    h.copy_from(src);
                }
                self.fold_n.iter_mut().for_each(|n| n.fill(0.0));
            }
            None => {}
        }
        // The dynamics' state-control curvature joins the folded N_t (N_0 stays 0).
        if let Some(p) = m.input_cross {
            for (n, pt) in self.fold_n.iter_mut().zip(p).take(k).skip(1) {
                *n += pt;
            }
        }
        let hess: &[DMatrix<f64>] = if folded { &self.fold_hess } else { m.hess };
        let v2 = 2.0 * m.problem.control_weight();
        self.ps[k - 1].copy_from(&hess[k - 1]);
        for s in (0..k - 1).rev() {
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
                    for i in 0..nu {
                        self.blk[(i, i)] += m.damping;
                    }
                } else if folded {
                    self.blk += &self.nblk;
                }
                if folded && s + 1 < k {
                    // tbuf = dy_{s+1}/dv_r: block (s+1, r) gets N_{s+1}^T of it.
                    self.nblk.gemm_tr(1.0, &self.fold_n[s + 1], &self.tbuf, 0.0);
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
    }

    fn assemble(&mut self, m: &QpModel<'_>) {
        let nv = self.horizon * self.nu;
        self.reduced_hessian(m);
        // Symmetrise exactly (the diagonal blocks come from one product); column j holds rows 0..=j.
        let mut idx = 0;
        for j in 0..nv {
            for i in 0..=j {
                self.qp.p.nzval[idx] = 0.5 * (self.hess[(i, j)] + self.hess[(j, i)]);
                idx += 1;
            }
        }
        // q = g - P u.
        let uvec = DVector::from_column_slice(m.u);
        let pu = &self.hess * &uvec;
        for j in 0..nv {
            self.qp.q[j] = m.grad[j] - pu[j];
        }
        let c = m.terminal.matrix();
        if !(self.a_fixed && self.a_written) {
            for j in 0..nv {
                let start = self.qp.a.colptr[j];
                for (r, &i) in self.goal_rows.iter().enumerate() {
                    self.qp.a.nzval[start + r] = c[(i, j)];
                }
            }
            self.a_written = true;
        }
        // b_eq = goal - x_K + C u on the goal's components.
        let cu = c * &uvec;
        let mut residual = cu.clone();
        m.problem.goal_residual(m.traj.terminal().as_slice(), residual.as_mut_slice());
        for (r, &i) in self.goal_rows.iter().enumerate() {
            self.qp.b[r] = residual[i] + cu[i];
        }
    }
}

impl ForgetSolver for CondensedQp {
    fn forget_solver(&mut self) {
        self.qp.forget();
    }
}

impl QpBackend for CondensedQp {
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome> {
        self.assemble(model);
        self.qp.solve(step)
    }
}
