//! State penalties added to the belief cost at every MAP state (the paper's
//! obstacle penalty function is one; see the obstacle module when it lands).

use nalgebra::{DMatrix, DVector};

/// A smooth penalty pen(x) >= 0 of the MAP state.
///
/// `penalty` returns the value and writes the gradient and a positive
/// semi-definite Hessian approximation (the SQP's QP must stay convex even
/// where pen is not).
pub trait StatePenalty: Send + Sync + std::fmt::Debug {
    /// n_x.
    fn state_dim(&self) -> usize;
    /// pen(x), with `grad` (n_x) and a PSD `hess` (n_x x n_x) written.
    fn penalty(&self, x: &DVector<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64;
}
