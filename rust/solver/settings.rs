//! Settings of the SQP solver: documented defaults, a builder, validation.

use crate::error::{BeliefPlanError, Result};

/// How each SQP step's QP is posed to Clarabel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpForm {
    /// Controls only (K n_u variables), dense Hessian and terminal row.
    Condensed,
    /// Controls and lifted states, dynamics as equality rows: banded, sparse.
    /// The default (faster than condensed from K = 20 on; see the README's table).
    Sparse,
}

impl QpForm {
    pub fn name(&self) -> &'static str {
        match self {
            QpForm::Condensed => "condensed",
            QpForm::Sparse => "sparse",
        }
    }
}

impl std::str::FromStr for QpForm {
    type Err = BeliefPlanError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "condensed" => Ok(QpForm::Condensed),
            "sparse" => Ok(QpForm::Sparse),
            other => Err(BeliefPlanError::param("qp_form", other, "must be 'condensed' or 'sparse'")),
        }
    }
}

/// Settings of [`crate::solver::SqpSolver`].
///
/// | field | default | meaning |
/// |---|---|---|
/// | `max_iterations` | 100 | SQP iterations before `MaxIterations` |
/// | `tol_stationarity` | 1e-8 | KKT stationarity, relative to max(1, \|grad J\|_inf) |
/// | `tol_feasibility` | 1e-9 | \|x_K - goal\|_inf (the iterates meet the control bounds by construction) |
/// | `tol_complementarity` | 1e-8 | largest \|s_i^T z_i\| of a bound cone |
/// | `line_search_max_steps` | 40 | backtracking halvings before `LineSearchFailed` |
/// | `armijo` | 1e-4 | sufficient-decrease constant of the l1 merit |
/// | `qp_form` | `Sparse` | condensed or sparse QP |
/// | `bound_screening` | true | solve each QP without the bounds first (Riccati); keep it when it meets them, else Clarabel |
/// | `exact_curvature` | true | in that bound-free step, use the penalties' exact (indefinite) Hessians when every stage's Q_uu stays positive definite with them; else their PSD projection |
/// | `penalty_continuation` | true | two-phase solve: when the start's weighted penalty exceeds `continuation_ratio` times its belief cost, phase 2 raises beta geometrically to its value instead of starting there |
/// | `continuation_growth` | 100 | factor between successive betas of the continuation |
/// | `continuation_ratio` | 10 | the first beta makes the start's penalty this many times its belief cost |
/// | `reuse_qp_solver` | true | keep one Clarabel solver per plan, update its data |
/// | `qp_tolerance` | 1e-10 | Clarabel's feasibility and gap tolerances (below the SQP's own: a QP solved only to 1e-8 stalls the line search near the optimum) |
/// | `qp_max_iterations` | 200 | Clarabel's iteration limit |
/// | `time_limit` | None | wall-clock limit in seconds (the outcome then depends on machine load) |
/// | `verbose` | false | print one line per iteration |
#[derive(Debug, Clone, PartialEq)]
pub struct SqpSettings {
    pub max_iterations: usize,
    pub tol_stationarity: f64,
    pub tol_feasibility: f64,
    pub tol_complementarity: f64,
    pub line_search_max_steps: usize,
    pub armijo: f64,
    pub qp_form: QpForm,
    pub bound_screening: bool,
    pub exact_curvature: bool,
    pub penalty_continuation: bool,
    pub continuation_growth: f64,
    pub continuation_ratio: f64,
    pub reuse_qp_solver: bool,
    pub qp_tolerance: f64,
    pub qp_max_iterations: u32,
    pub time_limit: Option<f64>,
    pub verbose: bool,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tol_stationarity: 1e-8,
            tol_feasibility: 1e-9,
            tol_complementarity: 1e-8,
            line_search_max_steps: 40,
            armijo: 1e-4,
            qp_form: QpForm::Sparse,
            bound_screening: true,
            exact_curvature: true,
            penalty_continuation: true,
            continuation_growth: 100.0,
            continuation_ratio: 10.0,
            reuse_qp_solver: true,
            qp_tolerance: 1e-10,
            qp_max_iterations: 200,
            time_limit: None,
            verbose: false,
        }
    }
}

impl SqpSettings {
    /// A builder starting from the defaults.
    pub fn builder() -> SqpSettingsBuilder {
        SqpSettingsBuilder { s: Self::default() }
    }

    /// Checks every field; names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| -> Result<()> {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(BeliefPlanError::param(name, v, "must be finite and > 0"))
            }
        };
        if self.max_iterations == 0 {
            return Err(BeliefPlanError::param("max_iterations", 0, "must be >= 1"));
        }
        pos("tol_stationarity", self.tol_stationarity)?;
        pos("tol_feasibility", self.tol_feasibility)?;
        pos("tol_complementarity", self.tol_complementarity)?;
        pos("qp_tolerance", self.qp_tolerance)?;
        if self.line_search_max_steps == 0 {
            return Err(BeliefPlanError::param("line_search_max_steps", 0, "must be >= 1"));
        }
        if !(self.armijo > 0.0 && self.armijo < 0.5) {
            return Err(BeliefPlanError::param("armijo", self.armijo, "must be in (0, 0.5)"));
        }
        if !(self.continuation_growth > 1.0 && self.continuation_growth.is_finite()) {
            return Err(BeliefPlanError::param("continuation_growth", self.continuation_growth, "must be finite and > 1"));
        }
        pos("continuation_ratio", self.continuation_ratio)?;
        if self.qp_max_iterations == 0 {
            return Err(BeliefPlanError::param("qp_max_iterations", 0, "must be >= 1"));
        }
        if let Some(t) = self.time_limit {
            pos("time_limit", t)?;
        }
        Ok(())
    }
}

/// Builder for [`SqpSettings`]; `build()` validates.
#[derive(Debug, Clone)]
pub struct SqpSettingsBuilder {
    s: SqpSettings,
}

macro_rules! setter {
    ($name:ident: $t:ty) => {
        pub fn $name(mut self, v: $t) -> Self {
            self.s.$name = v;
            self
        }
    };
}

impl SqpSettingsBuilder {
    setter!(max_iterations: usize);
    setter!(tol_stationarity: f64);
    setter!(tol_feasibility: f64);
    setter!(tol_complementarity: f64);
    setter!(line_search_max_steps: usize);
    setter!(armijo: f64);
    setter!(qp_form: QpForm);
    setter!(bound_screening: bool);
    setter!(exact_curvature: bool);
    setter!(penalty_continuation: bool);
    setter!(continuation_growth: f64);
    setter!(continuation_ratio: f64);
    setter!(reuse_qp_solver: bool);
    setter!(qp_tolerance: f64);
    setter!(qp_max_iterations: u32);
    setter!(time_limit: Option<f64>);
    setter!(verbose: bool);

    /// Validated settings.
    pub fn build(self) -> Result<SqpSettings> {
        self.s.validate()?;
        Ok(self.s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_builder_checks() {
        SqpSettings::default().validate().unwrap();
        let s = SqpSettings::builder().max_iterations(5).qp_form(QpForm::Condensed).build().unwrap();
        assert_eq!(s.max_iterations, 5);
        assert_eq!(s.qp_form, QpForm::Condensed);
        assert!(SqpSettings::builder().max_iterations(0).build().is_err());
        assert!(SqpSettings::builder().tol_stationarity(-1.0).build().is_err());
        assert!(SqpSettings::builder().armijo(0.7).build().is_err());
        assert!(SqpSettings::builder().time_limit(Some(0.0)).build().is_err());
        assert!(SqpSettings::builder().continuation_growth(1.0).build().is_err());
        assert!(SqpSettings::builder().continuation_ratio(0.0).build().is_err());
        assert!("dense".parse::<QpForm>().is_err());
    }
}
