//! The lifted (sparse) QP: variables [v_0..v_{K-1}, y_1..y_K], the dynamics
//! as equality rows y_{t+1} - A_t y_t - B_t v_t = c_t (t = 0..K-1, y_0 = x_0
//! folded into the right-hand side), then y_K = goal, then the bound rows.
//! P is block diagonal, 2V per control and H_t per state, plus the cross
//! blocks C_t between y_{t-1} and y_t when the problem has penalties (the
//! segment samples; the pattern holds them, zero when the model has none).

use nalgebra::DVector;

use super::clarabel::{write_bound_entries, ClarabelQp, CscBuilder};
use super::{ForgetSolver, QpBackend, QpModel, QpOutcome, QpStep};
use crate::constraints::BoundRows;
use crate::error::Result;
use crate::problem::PlanningProblem;
use crate::solver::settings::SqpSettings;

/// Clarabel on the lifted form, its pattern and solver kept per horizon.
pub(crate) struct SparseQp {
    qp: ClarabelQp,
    nx: usize,
    nu: usize,
    horizon: usize,
    /// A's dynamics entries are constant (linear dynamics) and already written.
    a_fixed: bool,
    a_written: bool,
    /// P's pattern has the cross blocks between consecutive states.
    with_cross: bool,
}

impl SparseQp {
    pub fn new(problem: &PlanningProblem, horizon: usize, rows: &BoundRows, settings: &SqpSettings) -> Result<Self> {
        let (nx, nu, k) = (problem.state_dim(), problem.control_dim(), horizon);
        let nv = k * nu;
        let goal_rows = problem.goal_indices();
        let n_eq = k * nx + goal_rows.len();
        let with_cross = !problem.penalties().is_empty();
        let p = p_pattern(nx, nu, k, with_cross);
        let mask = problem.goal_mask();
        let mut qp = ClarabelQp::new(p, a_pattern(nx, nu, k, n_eq, rows, mask), n_eq, goal_rows, nv, rows, settings)?;
        write_constant_entries(&mut qp, nx, nu, k, rows, mask);
        Ok(Self { qp, nx, nu, horizon: k, a_fixed: problem.dynamics().is_linear(), a_written: false, with_cross })
    }

    fn assemble(&mut self, m: &QpModel<'_>) {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        let nv = k * nu;
        let v2 = 2.0 * m.problem.control_weight();
        let qp = &mut self.qp;
        let mut idx = 0;
        for _t in 0..k {
            for i in 0..nu {
                for r in 0..=i {
                    qp.p.nzval[idx] = v2[(r, i)] + if r == i { m.damping } else { 0.0 };
                    idx += 1;
                }
            }
        }
        let cross = if self.with_cross { m.cross } else { None };
        debug_assert!(m.cross.is_none() || self.with_cross, "cross blocks need the pattern for them");
        debug_assert!(m.input_cross.is_none(), "the lifted form takes the PSD model only");
        for t in 1..=k {
            let h = &m.hess[t - 1];
            for i in 0..nx {
                if self.with_cross && t >= 2 {
                    for r in 0..nx {
                        qp.p.nzval[idx] = cross.map_or(0.0, |c| c[t - 1][(r, i)]);
                        idx += 1;
                    }
                }
                for r in 0..=i {
                    qp.p.nzval[idx] = 0.5 * (h[(r, i)] + h[(i, r)]);
                    idx += 1;
                }
            }
        }
        // q: 0 for controls, g_t - (H xbar)_t for y_t (H block-tridiagonal).
        qp.q[..nv].iter_mut().for_each(|v| *v = 0.0);
        if m.traj.has_input_grad {
            for (t, g) in m.traj.input_grad.iter().enumerate() {
                qp.q[t * nu..(t + 1) * nu].copy_from_slice(g.as_slice());
            }
        }
        if m.damping > 0.0 {
            for (q, u) in qp.q[..nv].iter_mut().zip(m.u) {
                *q -= m.damping * u;
            }
        }
        let states = &m.traj.states;
        for t in 1..=k {
            let mut hx = &m.hess[t - 1] * &states[t];
            if let Some(c) = cross {
                if t >= 2 {
                    hx.gemv_tr(1.0, &c[t - 1], &states[t - 1], 1.0);
                }
                if t < k {
                    hx.gemv(1.0, &c[t], &states[t + 1], 1.0);
                }
            }
            for i in 0..nx {
                qp.q[nv + (t - 1) * nx + i] = m.traj.stage_grad[t - 1][i] - hx[i];
            }
        }
        if !(self.a_fixed && self.a_written) {
            self.write_dynamics(m);
            self.a_written = true;
        }
        self.write_rhs(m);
    }

    /// A: -B_t in the control columns, -A_t in the y_t columns (t < K).
    fn write_dynamics(&mut self, m: &QpModel<'_>) {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        let nv = k * nu;
        let a = &mut self.qp.a;
        for j in 0..nv {
            let (t, i) = (j / nu, j % nu);
            let start = a.colptr[j];
            for r in 0..nx {
                a.nzval[start + r] = -m.traj.b[t][(r, i)];
            }
        }
        for t in 1..k {
            for i in 0..nx {
                let j = nv + (t - 1) * nx + i;
                let start = a.colptr[j] + 1;
                for r in 0..nx {
                    a.nzval[start + r] = -m.traj.a[t][(r, i)];
                }
            }
        }
    }

    /// b: the dynamics residual offsets and the goal.
    fn write_rhs(&mut self, m: &QpModel<'_>) {
        let (nx, nu, k) = (self.nx, self.nu, self.horizon);
        let traj = m.traj;
        let mut rhs = DVector::zeros(nx);
        for t in 0..k {
            // rhs_t = xbar_{t+1} - A_t xbar_t - B_t ubar_t (the A_0 x_0 term stays for t = 0).
            rhs.copy_from(&traj.states[t + 1]);
            if t > 0 {
                rhs.gemv(-1.0, &traj.a[t], &traj.states[t], 1.0);
            }
            let ut = DVector::from_column_slice(&m.u[t * nu..(t + 1) * nu]);
            rhs.gemv(-1.0, &traj.b[t], &ut, 1.0);
            self.qp.b[t * nx..(t + 1) * nx].copy_from_slice(rhs.as_slice());
        }
        // y_K[i] = goal[i] on the goal's components (an angle taken nearest x_K's).
        let terminal = k * nx;
        let (problem, xk) = (m.problem, traj.terminal());
        problem.goal_residual(xk.as_slice(), rhs.as_mut_slice());
        let mut row = terminal;
        for i in 0..nx {
            if problem.goal_mask()[i] {
                self.qp.b[row] = if problem.angles().contains(&i) { xk[i] + rhs[i] } else { problem.goal()[i] };
                row += 1;
            }
        }
    }
}

impl ForgetSolver for SparseQp {
    fn forget_solver(&mut self) {
        self.qp.forget();
    }
}

impl QpBackend for SparseQp {
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome> {
        self.assemble(model);
        self.qp.solve(step)
    }
}

/// P's upper triangle: n_u x n_u per control, n_x x n_x per state, and
/// (`with_cross`) the full block between y_{t-1} and y_t above each y_t, t >= 2.
fn p_pattern(nx: usize, nu: usize, k: usize, with_cross: bool) -> clarabel::algebra::CscMatrix<f64> {
    let nv = k * nu;
    let mut pb = CscBuilder::new(nv + k * nx);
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
            if with_cross && t >= 1 {
                for r in 0..nx {
                    pb.push(nv + (t - 1) * nx + r);
                }
            }
            for r in 0..=i {
                pb.push(nv + t * nx + r);
            }
            pb.end_column();
        }
    }
    pb.finish()
}

/// A's pattern: control columns (-B_t in block t, then the bound rows), y_t
/// columns (+I in block t-1, then -A_t in block t, or +I in the terminal rows
/// for t = K: one row per component the goal constrains, `mask`).
fn a_pattern(nx: usize, nu: usize, k: usize, n_eq: usize, rows: &BoundRows, mask: &[bool]) -> clarabel::algebra::CscMatrix<f64> {
    let mut ab = CscBuilder::new(n_eq + rows.len());
    for j in 0..k * nu {
        let t = j / nu;
        for r in 0..nx {
            ab.push(t * nx + r);
        }
        ab.push_bounds(rows.column(j), n_eq);
        ab.end_column();
    }
    for t in 1..=k {
        let mut terminal_row = k * nx;
        for (i, &constrained) in mask.iter().enumerate().take(nx) {
            ab.push((t - 1) * nx + i);
            if t < k {
                for r in 0..nx {
                    ab.push(t * nx + r);
                }
            } else if constrained {
                ab.push(terminal_row);
                terminal_row += 1;
            }
            ab.end_column();
        }
    }
    ab.finish()
}

/// The entries of A that never change, written from the layout (O(nnz)).
fn write_constant_entries(qp: &mut ClarabelQp, nx: usize, nu: usize, k: usize, rows: &BoundRows, mask: &[bool]) {
    let nv = k * nu;
    let a = &mut qp.a;
    for j in 0..nv {
        write_bound_entries(&mut a.nzval, a.colptr[j] + nx, rows.column(j));
    }
    for t in 1..=k {
        for (i, &constrained) in mask.iter().enumerate().take(nx) {
            let j = nv + (t - 1) * nx + i;
            a.nzval[a.colptr[j]] = 1.0;
            if t == k && constrained {
                a.nzval[a.colptr[j] + 1] = 1.0;
            }
        }
    }
}
