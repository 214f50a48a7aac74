//! The terminal Jacobian C = dx_K/du of the MAP rollout, and what the SQP
//! does with it: the multiplier's stationarity term and the minimum-norm
//! feasibility correction of x_K = goal.

use nalgebra::{DMatrix, DVector};

use crate::constraints::{ControlSet, ACTIVE_MARGIN};
use crate::cost::Trajectory;

/// C_s = Phi(K, s+1) B_s for s = 0..K-1 (n_x x K n_u), with its buffers.
pub(crate) struct TerminalJacobian {
    nu: usize,
    horizon: usize,
    c: DMatrix<f64>,
    m: DMatrix<f64>,
    mnext: DMatrix<f64>,
}

impl TerminalJacobian {
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        Self { nu, horizon, c: DMatrix::zeros(nx, horizon * nu), m: DMatrix::zeros(nx, nx), mnext: DMatrix::zeros(nx, nx) }
    }

    /// C at the trajectory's Jacobians, by a backward sweep.
    pub fn compute(&mut self, traj: &Trajectory) {
        let (nx, nu) = (self.c.nrows(), self.nu);
        self.m.fill_with_identity();
        for s in (0..self.horizon).rev() {
            let mut cs = self.c.view_mut((0, s * nu), (nx, nu));
            cs.gemm(1.0, &self.m, &traj.b[s], 0.0);
            if s > 0 {
                self.mnext.gemm(1.0, &self.m, &traj.a[s], 0.0);
                std::mem::swap(&mut self.m, &mut self.mnext);
            }
        }
    }

    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.c
    }

    /// r += C^T lambda.
    pub fn add_multiplier_term(&self, lambda: &[f64], r: &mut [f64]) {
        for (j, rj) in r.iter_mut().enumerate() {
            for (i, l) in lambda.iter().enumerate() {
                *rj += self.c[(i, j)] * l;
            }
        }
    }

    /// Minimum-norm correction of `u` toward `C du = residual` on the goal's components (`mask`), moving only
    /// the controls off their bounds (so the bounds stay met). False when no
    /// correction applies (nothing free, singular, or the result would leave the set).
    pub fn correct(&self, set: &ControlSet, mask: &[bool], u: &mut [f64], residual: &DVector<f64>) -> bool {
        let (nx, nu) = (self.c.nrows(), self.nu);
        let free: Vec<usize> = (0..self.horizon * nu).filter(|&j| free_component(set, u, j)).collect();
        if free.is_empty() {
            return false;
        }
        let mut m = DMatrix::zeros(nx, nx);
        for &j in &free {
            for a in 0..nx {
                for b in 0..nx {
                    m[(a, b)] += self.c[(a, j)] * self.c[(b, j)];
                }
            }
        }
        // The components the goal leaves free: their rows drop out (residual 0, y = 0).
        for (a, &constrained) in mask.iter().enumerate() {
            if !constrained {
                for b in 0..nx {
                    m[(a, b)] = 0.0;
                    m[(b, a)] = 0.0;
                }
                m[(a, a)] = 1.0;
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
                d += self.c[(a, j)] * y[a];
            }
            cand[j] += d;
        }
        // Keep the bounds: a correction the projection would change is refused.
        let mut projected = cand.clone();
        set.project_sequence(&mut projected);
        if projected != cand {
            return false;
        }
        u.copy_from_slice(&cand);
        true
    }
}

/// Component j is free when its step's ball is inactive and its own box sides are.
fn free_component(set: &ControlSet, u: &[f64], j: usize) -> bool {
    let nu = set.dim();
    let t = j / nu;
    let ball_ok = set.ball().is_none_or(|b| b.contains(&u[t * nu..(t + 1) * nu], ACTIVE_MARGIN));
    let box_ok = set.rectangle().is_none_or(|r| {
        let (l, h) = (r.lower()[j % nu], r.upper()[j % nu]);
        (!h.is_finite() || u[j] < h - ACTIVE_MARGIN * (1.0 + h.abs())) && (!l.is_finite() || u[j] > l + ACTIVE_MARGIN * (1.0 + l.abs()))
    });
    ball_ok && box_ok
}
