//! Settings of the SQP solver: documented defaults, a builder, validation,
//! and access by field name (for the bindings), all generated from one
//! declaration of the fields (the `sqp_settings!` macro).

use std::fmt;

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

/// The value of one settings field, read or written by name
/// ([`SqpSettings::get`], [`SqpSettings::set`]).
#[derive(Debug, Clone, PartialEq)]
pub enum SettingValue {
    /// A count (`usize` and `u32` fields).
    Int(u64),
    Float(f64),
    Bool(bool),
    /// A name (the `qp_form` field).
    Text(String),
    /// An optional field that is not set (`time_limit: None`).
    Unset,
}

/// What type of [`SettingValue`] a field takes ([`SqpSettings::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingKind {
    Int,
    Float,
    Bool,
    Text,
    /// A float or [`SettingValue::Unset`].
    OptionalFloat,
}

impl fmt::Display for SettingValue {
    /// Python's spelling: `3`, `1e-8`, `True`, `'sparse'`, `None`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SettingValue::Int(v) => write!(f, "{v}"),
            SettingValue::Float(v) => write!(f, "{v:?}"),
            SettingValue::Bool(v) => f.write_str(if *v { "True" } else { "False" }),
            SettingValue::Text(v) => write!(f, "'{v}'"),
            SettingValue::Unset => f.write_str("None"),
        }
    }
}

/// A type a settings field can have: its [`SettingKind`] and the conversion
/// to and from [`SettingValue`].
trait SettingType: Sized {
    const KIND: SettingKind;
    fn to_value(&self) -> SettingValue;
    fn from_value(field: &str, v: SettingValue) -> Result<Self>;
}

fn wrong_kind(field: &str, v: &SettingValue, expected: &str) -> BeliefPlanError {
    BeliefPlanError::param(field, v, format!("must be {expected}"))
}

impl SettingType for usize {
    const KIND: SettingKind = SettingKind::Int;
    fn to_value(&self) -> SettingValue {
        SettingValue::Int(*self as u64)
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Int(i) => usize::try_from(i).map_err(|_| wrong_kind(field, &v, "an integer that fits in usize")),
            _ => Err(wrong_kind(field, &v, "an integer")),
        }
    }
}

impl SettingType for u32 {
    const KIND: SettingKind = SettingKind::Int;
    fn to_value(&self) -> SettingValue {
        SettingValue::Int(u64::from(*self))
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Int(i) => u32::try_from(i).map_err(|_| wrong_kind(field, &v, "an integer below 2^32")),
            _ => Err(wrong_kind(field, &v, "an integer")),
        }
    }
}

impl SettingType for f64 {
    const KIND: SettingKind = SettingKind::Float;
    fn to_value(&self) -> SettingValue {
        SettingValue::Float(*self)
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Float(x) => Ok(x),
            SettingValue::Int(i) => Ok(i as f64),
            _ => Err(wrong_kind(field, &v, "a number")),
        }
    }
}

impl SettingType for Option<f64> {
    const KIND: SettingKind = SettingKind::OptionalFloat;
    fn to_value(&self) -> SettingValue {
        self.map_or(SettingValue::Unset, SettingValue::Float)
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Unset => Ok(None),
            other => f64::from_value(field, other).map(Some),
        }
    }
}

impl SettingType for bool {
    const KIND: SettingKind = SettingKind::Bool;
    fn to_value(&self) -> SettingValue {
        SettingValue::Bool(*self)
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Bool(b) => Ok(b),
            _ => Err(wrong_kind(field, &v, "True or False")),
        }
    }
}

impl SettingType for QpForm {
    const KIND: SettingKind = SettingKind::Text;
    fn to_value(&self) -> SettingValue {
        SettingValue::Text(self.name().to_string())
    }
    fn from_value(field: &str, v: SettingValue) -> Result<Self> {
        match v {
            SettingValue::Text(s) => s.parse(),
            _ => Err(wrong_kind(field, &v, "'condensed' or 'sparse'")),
        }
    }
}

/// Declares [`SqpSettings`] once: the struct with each field's doc comment
/// and default, `Default`, the builder's setters, [`SqpSettings::FIELDS`],
/// and [`SqpSettings::get`] / [`SqpSettings::set`] / [`SqpSettings::kind`] by name.
macro_rules! sqp_settings {
    ($($(#[doc = $doc:literal])+ $name:ident: $t:ty = $default:expr;)+) => {
        /// Settings of [`crate::solver::SqpSolver`]; every field's default is in its documentation.
        #[derive(Debug, Clone, PartialEq)]
        pub struct SqpSettings {
            $(
                $(#[doc = $doc])+
                #[doc = ""]
                #[doc = concat!("Default: `", stringify!($default), "`.")]
                pub $name: $t,
            )+
        }

        impl Default for SqpSettings {
            fn default() -> Self {
                Self { $($name: $default,)+ }
            }
        }

        impl SqpSettingsBuilder {
            $(
                #[doc = concat!("Sets [`SqpSettings::", stringify!($name), "`].")]
                pub fn $name(mut self, v: $t) -> Self {
                    self.s.$name = v;
                    self
                }
            )+
        }

        impl SqpSettings {
            /// The field names, in declaration order.
            pub const FIELDS: &'static [&'static str] = &[$(stringify!($name)),+];

            /// Field `name`'s documentation (its doc comment, lines joined by
            /// newlines) and its default as written, or `None` for an unknown name.
            pub fn doc(name: &str) -> Option<(&'static str, &'static str)> {
                match name {
                    $(stringify!($name) => Some((concat!($($doc, "\n"),+), stringify!($default))),)+
                    _ => None,
                }
            }

            /// The value of field `name`, or `None` for an unknown name.
            pub fn get(&self, name: &str) -> Option<SettingValue> {
                match name {
                    $(stringify!($name) => Some(SettingType::to_value(&self.$name)),)+
                    _ => None,
                }
            }

            /// The kind of value field `name` takes, or `None` for an unknown name.
            pub fn kind(name: &str) -> Option<SettingKind> {
                match name {
                    $(stringify!($name) => Some(<$t as SettingType>::KIND),)+
                    _ => None,
                }
            }

            /// Sets field `name` (not validated: see [`SqpSettings::validate`]);
            /// an unknown name or a value of the wrong kind is an error naming the field.
            pub fn set(&mut self, name: &str, value: SettingValue) -> Result<()> {
                match name {
                    $(stringify!($name) => self.$name = <$t as SettingType>::from_value(name, value)?,)+
                    other => {
                        return Err(BeliefPlanError::param(
                            "SqpSettings field",
                            format!("{other:?}"),
                            format!("is unknown; the fields are {}", Self::FIELDS.join(", ")),
                        ))
                    }
                }
                Ok(())
            }
        }
    };
}

sqp_settings! {
    /// SQP iterations before `MaxIterations`.
    max_iterations: usize = 100;
    /// KKT stationarity tolerance, relative to the largest term of the
    /// residual grad J + C^T lambda + A_c^T z (and at least 1).
    tol_stationarity: f64 = 1e-8;
    /// Tolerance on |x_K - goal|_inf (the iterates meet the control bounds by construction).
    tol_feasibility: f64 = 1e-9;
    /// Tolerance on the largest |s_i^T z_i| of a bound cone, relative to the
    /// same scale as stationarity (the multipliers grow with the cost, as the gradient does).
    tol_complementarity: f64 = 1e-8;
    /// Backtracking halvings before `LineSearchFailed`.
    line_search_max_steps: usize = 40;
    /// Sufficient-decrease constant of the l1 merit.
    armijo: f64 = 1e-4;
    /// After an accepted full step whose extension leaves the control set, or whose merit
    /// fell by more than 1.5x what a model right along the step predicts (its curvature
    /// there too high), search on along the projected path P(u + a (v - u)), a = 2, 4, 8,
    /// each trial moved back onto the terminal constraint, while the merit keeps falling (a
    /// plan pressed against its bounds, or sliding along an obstacle's curved valley,
    /// otherwise creeps by the QP's short steps). false: the plain backtracking.
    projected_search: bool = true;
    /// Nonlinear dynamics: the line search's trials are closed-loop, u_t + a (v_t - u_t) +
    /// K_t (x_t(a) - x_t - a dz_t) projected onto the control set, with the QP's LQ feedback
    /// K_t (Riccati backends) and its predicted state change dz_t, so that a trial follows the
    /// path the QP predicted instead of drifting from it (an open-loop change of the early
    /// headings swings the whole later path, far outside the linearisation over long
    /// horizons). false, or a QP solved by Clarabel: the open-loop trials u + a (v - u).
    closed_loop_search: bool = true;
    /// Nonlinear dynamics: Levenberg-Marquardt damping of the QP steps. After a step the
    /// line search cut (step length below 1), the next QP adds mu/2 |v - u|^2 with
    /// mu = max(4 mu, `damping` 2 max_i V_ii) (V the control weight; at most 1e8 times that
    /// floor); after a full step mu
    /// halves, to 0 below that floor. A Gauss-Newton step of a long nonlinear plan that
    /// overshoots its linearisation is then shortened and turned toward the gradient, instead
    /// of being cut back along the same direction at every iteration. 0: no damping (linear
    /// dynamics are never damped).
    damping: f64 = 0.1;
    /// Condensed or sparse QP.
    qp_form: QpForm = QpForm::Sparse;
    /// Solve each QP without the bounds first (Riccati); keep it when it meets them.
    bound_screening: bool = true;
    /// Solve a QP whose bounds are active by the Riccati interior-point method (each
    /// iteration one O(K) Riccati solve) before Clarabel, which (in `qp_form`) takes over
    /// only when it fails.
    riccati_ipm: bool = true;
    /// In that bound-free step, use the penalties' exact (indefinite) Hessians when every
    /// stage's Q_uu stays positive definite with them; else their PSD projection.
    exact_curvature: bool = true;
    /// Two-phase solve: when the start's weighted penalty exceeds `continuation_ratio` times its
    /// belief cost, phase 2 raises beta in stages to its value instead of starting there: each
    /// next beta makes the last stage's iterate's penalty that ratio times its belief cost again.
    penalty_continuation: bool = true;
    /// Least factor between successive betas of the continuation.
    continuation_growth: f64 = 100.0;
    /// The first beta makes the start's penalty this many times its belief cost.
    continuation_ratio: f64 = 10.0;
    /// Stationarity and complementarity tolerance of the continuation's intermediate stages
    /// (relative, as `tol_stationarity`; at least the final ones): each stage's solution is
    /// only the next stage's start.
    continuation_tolerance: f64 = 1e-3;
    /// SQP iterations of an intermediate stage (at most `max_iterations`): its best iterate
    /// starts the next stage, solved or not.
    continuation_stage_iterations: usize = 15;
    /// Two-phase solve on a problem with an obstacle map: besides the convex plan, start
    /// phase 2 from this many distinct collision-free global routes (visibility graph over the
    /// obstacles inflated by the map's margin plus the berth's clearance, or the margin alone
    /// where that leaves no route) and keep the cheapest plan that is solved and
    /// clear of the true obstacles; 0 starts from the convex plan only (the paper).
    global_routes: usize = 3;
    /// With `global_routes`: run every start and keep the cheapest good plan (true), or
    /// (false, the default) run the starts in turn and stop at the first plan that is solved
    /// and clear: the convex start first when the convex plan's path is clear, else the routes
    /// (shortest first) and the convex start last.
    all_routes: bool = false;
    /// With `global_routes`: run the starts on as many threads as rayon's pool has
    /// (`RAYON_NUM_THREADS`), each thread taking the next start in order when it is free; the
    /// first alone (most plans need no other) until `speculative_start_after`. The plan kept,
    /// every reported candidate and count are those of the sequential run (a start after the
    /// first good one is stopped and dropped), only the wall time differs. false: one at a time.
    parallel_starts: bool = true;
    /// With `parallel_starts` and two or more threads: once the first start has run this many
    /// SQP iterations (over its continuation stages) without ending, the second start (when
    /// it is known then: the routes when the convex path crosses an obstacle) begins beside it
    /// instead of after it, and is stopped at once if the first ends good. The plan, the
    /// candidates and the counts stay the sequential run's; only the wall time differs (with a
    /// `time_limit`, the first start running beside the second may reach the limit where it
    /// alone would not). The starts after the second wait until the first has ended. About
    /// the 85th percentile of the iterations of first starts that end good on generated maps
    /// (`benches/starts.py`: 60 at p90), so that most plans never pay for it; 0: the first two
    /// starts together from the beginning.
    speculative_start_after: usize = 50;
    /// Nonlinear dynamics: propagate the particles' spread along each iterate's own Jacobians
    /// (the cost is J(u) itself, its gradient through the dynamics' curvature) instead of along
    /// the start's, held during the solve (false: the paper's linearisation).
    spread_follows_iterate: bool = false;
    /// Keep one Clarabel solver per plan, update its data.
    reuse_qp_solver: bool = true;
    /// The QP solvers' feasibility and gap tolerances (below the SQP's own: a QP solved only
    /// to 1e-8 stalls the line search near the optimum).
    qp_tolerance: f64 = 1e-10;
    /// Clarabel's iteration limit.
    qp_max_iterations: u32 = 200;
    /// Wall-clock limit in seconds (the outcome then depends on machine load).
    time_limit: Option<f64> = None;
    /// Print one line per iteration.
    verbose: bool = false;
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
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(BeliefPlanError::param("damping", self.damping, "must be finite and >= 0"));
        }
        if !(self.armijo > 0.0 && self.armijo < 0.5) {
            return Err(BeliefPlanError::param("armijo", self.armijo, "must be in (0, 0.5)"));
        }
        if !(self.continuation_growth > 1.0 && self.continuation_growth.is_finite()) {
            return Err(BeliefPlanError::param("continuation_growth", self.continuation_growth, "must be finite and > 1"));
        }
        pos("continuation_ratio", self.continuation_ratio)?;
        pos("continuation_tolerance", self.continuation_tolerance)?;
        if self.continuation_stage_iterations == 0 {
            return Err(BeliefPlanError::param("continuation_stage_iterations", 0, "must be >= 1"));
        }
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

impl SqpSettingsBuilder {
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
        assert!(SqpSettings::builder().damping(-1.0).build().is_err());
        assert!(SqpSettings::builder().damping(f64::NAN).build().is_err());
        assert!(SqpSettings::builder().damping(0.0).build().is_ok());
        assert!(SqpSettings::builder().time_limit(Some(0.0)).build().is_err());
        assert!(SqpSettings::builder().continuation_growth(1.0).build().is_err());
        assert!(SqpSettings::builder().continuation_ratio(0.0).build().is_err());
        assert!(SqpSettings::builder().continuation_tolerance(f64::NAN).build().is_err());
        assert!(SqpSettings::builder().continuation_stage_iterations(0).build().is_err());
        assert!("dense".parse::<QpForm>().is_err());
    }

    #[test]
    fn fields_get_set_by_name() {
        assert_eq!(SqpSettings::FIELDS.len(), 28);
        assert_eq!(SqpSettings::FIELDS[0], "max_iterations");
        assert_eq!(SqpSettings::FIELDS[27], "verbose");
        let (doc, default) = SqpSettings::doc("damping").unwrap();
        assert!(doc.contains("Levenberg-Marquardt") && default == "0.1", "{doc} / {default}");
        assert!(SqpSettings::FIELDS.iter().all(|f| SqpSettings::doc(f).is_some_and(|(d, _)| !d.trim().is_empty())));
        assert!(SqpSettings::doc("nope").is_none());
        let mut s = SqpSettings::default();
        for name in SqpSettings::FIELDS {
            let v = s.get(name).unwrap();
            s.set(name, v).unwrap();
            assert!(SqpSettings::kind(name).is_some());
        }
        assert_eq!(s, SqpSettings::default());
        assert_eq!(s.get("qp_form"), Some(SettingValue::Text("sparse".into())));
        assert_eq!(s.get("time_limit"), Some(SettingValue::Unset));
        assert_eq!(SqpSettings::kind("time_limit"), Some(SettingKind::OptionalFloat));
        assert_eq!(SqpSettings::kind("qp_max_iterations"), Some(SettingKind::Int));
        s.set("max_iterations", SettingValue::Int(7)).unwrap();
        s.set("time_limit", SettingValue::Float(2.5)).unwrap();
        s.set("armijo", SettingValue::Int(0)).unwrap();
        s.set("qp_form", SettingValue::Text("condensed".into())).unwrap();
        assert_eq!((s.max_iterations, s.time_limit, s.armijo, s.qp_form), (7, Some(2.5), 0.0, QpForm::Condensed));
        assert!(s.validate().unwrap_err().to_string().contains("armijo"));
        let err = |name: &str, v: SettingValue| SqpSettings::default().set(name, v).unwrap_err().to_string();
        assert!(err("foo", SettingValue::Int(1)).contains("foo"));
        assert!(err("verbose", SettingValue::Int(1)).contains("verbose"));
        assert!(err("max_iterations", SettingValue::Float(1.5)).contains("max_iterations"));
        assert!(err("qp_max_iterations", SettingValue::Int(1 << 40)).contains("qp_max_iterations"));
        assert!(err("qp_form", SettingValue::Text("dense".into())).contains("qp_form"));
        assert_eq!(SqpSettings::default().get("nope"), None);
        assert_eq!(SqpSettings::kind("nope"), None);
    }

    #[test]
    fn values_display_as_python_does() {
        let shown: Vec<String> = [
            SettingValue::Int(3),
            SettingValue::Float(1e-8),
            SettingValue::Float(100.0),
            SettingValue::Bool(true),
            SettingValue::Text("sparse".into()),
            SettingValue::Unset,
        ]
        .iter()
        .map(ToString::to_string)
        .collect();
        assert_eq!(shown, ["3", "1e-8", "100.0", "True", "'sparse'", "None"]);
    }
}
