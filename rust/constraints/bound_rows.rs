//! The rows the control bounds add to a QP over K controls, relative to the
//! first bound row: [one second-order cone (u_max, u_t) per step] [the box's
//! finite upper sides, step-major] [its finite lower sides]. The controls are
//! the QP's first K n_u variables in every form, so the layout (and the
//! meaning of the multipliers) is the same in each.

use super::ControlSet;

/// One box row: variable index, row (relative), bound value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundRow {
    pub var: usize,
    pub row: usize,
    pub bound: f64,
}

/// The bound rows touching one control variable, in row order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ColumnRows {
    pub cone: Option<usize>,
    pub upper: Option<usize>,
    pub lower: Option<usize>,
}

/// Row layout of the control bounds over a horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundRows {
    nu: usize,
    horizon: usize,
    radius: Option<f64>,
    upper: Vec<BoundRow>,
    lower: Vec<BoundRow>,
    columns: Vec<ColumnRows>,
}

impl BoundRows {
    pub(super) fn new(set: &ControlSet, horizon: usize) -> Self {
        let nu = set.dim();
        let radius = set.ball().map(|b| b.radius());
        let mut row = if radius.is_some() { horizon * (nu + 1) } else { 0 };
        let mut columns = vec![ColumnRows::default(); horizon * nu];
        if radius.is_some() {
            for (j, c) in columns.iter_mut().enumerate() {
                c.cone = Some((j / nu) * (nu + 1) + 1 + j % nu);
            }
        }
        let (mut upper, mut lower) = (Vec::new(), Vec::new());
        if let Some(r) = set.rectangle() {
            for t in 0..horizon {
                for (i, h) in r.finite_upper() {
                    upper.push(BoundRow { var: t * nu + i, row, bound: h });
                    columns[t * nu + i].upper = Some(row);
                    row += 1;
                }
            }
            for t in 0..horizon {
                for (i, l) in r.finite_lower() {
                    lower.push(BoundRow { var: t * nu + i, row, bound: l });
                    columns[t * nu + i].lower = Some(row);
                    row += 1;
                }
            }
        }
        Self { nu, horizon, radius, upper, lower, columns }
    }

    /// The ball's radius, when the set has one.
    pub fn radius(&self) -> Option<f64> {
        self.radius
    }
    /// The box's finite upper sides, step-major.
    pub fn upper_rows(&self) -> &[BoundRow] {
        &self.upper
    }
    /// The box's finite lower sides, step-major.
    pub fn lower_rows(&self) -> &[BoundRow] {
        &self.lower
    }
    /// n_u and K.
    pub fn control_dim(&self) -> usize {
        self.nu
    }
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// All bound rows.
    pub fn len(&self) -> usize {
        self.cone_rows() + self.upper.len() + self.lower.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Rows of the second-order cones (K (n_u + 1), or 0 without a ball).
    pub fn cone_rows(&self) -> usize {
        if self.radius.is_some() {
            self.horizon * (self.nu + 1)
        } else {
            0
        }
    }
    /// Number of second-order cones (one per step with a ball).
    pub fn cones(&self) -> usize {
        if self.radius.is_some() {
            self.horizon
        } else {
            0
        }
    }
    /// Rows of the nonnegative cone (the box's finite sides).
    pub fn box_rows(&self) -> usize {
        self.upper.len() + self.lower.len()
    }
    /// Size of each second-order cone.
    pub fn cone_size(&self) -> usize {
        self.nu + 1
    }
    /// The bound rows of control variable `var`.
    pub fn column(&self, var: usize) -> ColumnRows {
        self.columns[var]
    }
    pub fn upper(&self) -> &[BoundRow] {
        &self.upper
    }
    pub fn lower(&self) -> &[BoundRow] {
        &self.lower
    }

    /// A's entry of `var` in its row `which` (cone: -1, upper: +1, lower: -1).
    pub fn coefficient(which: BoundSide) -> f64 {
        match which {
            BoundSide::Cone | BoundSide::Lower => -1.0,
            BoundSide::Upper => 1.0,
        }
    }

    /// Writes the right-hand sides b of the bound rows (`b` starts at the first bound row).
    pub fn write_rhs(&self, b: &mut [f64]) {
        if let Some(r) = self.radius {
            for t in 0..self.horizon {
                b[t * (self.nu + 1)] = r;
            }
        }
        for u in &self.upper {
            b[u.row] = u.bound;
        }
        for l in &self.lower {
            b[l.row] = -l.bound;
        }
    }

    /// |s^T z| of each cone and box row in turn (s = h - G u), for the duals
    /// `z` (relative rows) at controls `u`.
    fn for_each_row_gap(&self, z: &[f64], u: &[f64], mut f: impl FnMut(f64)) {
        let nu = self.nu;
        if let Some(radius) = self.radius {
            let ball = super::Ball::new(radius).expect("a validated radius");
            for t in 0..self.horizon {
                let base = t * (nu + 1);
                f(ball.complementarity(&u[t * nu..(t + 1) * nu], &z[base..base + nu + 1]));
            }
        }
        for b in &self.upper {
            f((z[b.row] * (b.bound - u[b.var])).abs());
        }
        for b in &self.lower {
            f((z[b.row] * (u[b.var] - b.bound)).abs());
        }
    }

    /// The bounds' duality gap s^T z summed over every cone and box row, for
    /// the duals `z` at controls `u` (s = h - G u): how far a QP solution
    /// with these duals can be from its QP's optimum in the QP's objective.
    pub fn duality_gap(&self, z: &[f64], u: &[f64]) -> f64 {
        let mut gap = 0.0;
        self.for_each_row_gap(z, u, |g| gap += g);
        gap
    }

    /// Adds A_c^T z to the stationarity residual `r` (K n_u) for the bound
    /// duals `z` (relative rows) at controls `u`, and returns the largest
    /// |s^T z| of a cone or a box row.
    pub fn dual_terms(&self, z: &[f64], u: &[f64], r: &mut [f64]) -> f64 {
        let nu = self.nu;
        if let Some(radius) = self.radius {
            let ball = super::Ball::new(radius).expect("a validated radius");
            for t in 0..self.horizon {
                let base = t * (nu + 1);
                ball.add_dual_term(&z[base..base + nu + 1], &mut r[t * nu..(t + 1) * nu]);
            }
        }
        for b in &self.upper {
            r[b.var] += z[b.row];
        }
        for b in &self.lower {
            r[b.var] -= z[b.row];
        }
        let mut comp = 0.0f64;
        self.for_each_row_gap(z, u, |g| comp = comp.max(g));
        comp
    }
}

/// Which kind of bound row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundSide {
    Cone,
    Upper,
    Lower,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn layout_matches_the_documented_order() {
        let set = ControlSet::unbounded(2)
            .with_ball(3.0)
            .unwrap()
            .with_rectangle(DVector::from_vec(vec![-1.0, f64::NEG_INFINITY]), DVector::from_vec(vec![1.0, f64::INFINITY]))
            .unwrap();
        let rows = set.rows(3);
        assert_eq!(rows.cone_rows(), 9);
        assert_eq!(rows.box_rows(), 6);
        assert_eq!(rows.len(), 15);
        assert_eq!(rows.column(0), ColumnRows { cone: Some(1), upper: Some(9), lower: Some(12) });
        assert_eq!(rows.column(3), ColumnRows { cone: Some(5), upper: None, lower: None });
        let mut b = vec![0.0; 15];
        rows.write_rhs(&mut b);
        assert_eq!(&b[..4], &[3.0, 0.0, 0.0, 3.0]);
        assert_eq!(&b[9..15], &[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn dual_terms_add_stationarity_and_complementarity() {
        let set = ControlSet::unbounded(1).with_rectangle(DVector::from_vec(vec![-1.0]), DVector::from_vec(vec![2.0])).unwrap();
        let rows = set.rows(1);
        let mut r = vec![0.0];
        // Upper dual 0.5 at u = 2 (active: s = 0), lower dual 0.25 at u = 2 (s = 3).
        let comp = rows.dual_terms(&[0.5, 0.25], &[2.0], &mut r);
        assert_eq!(r, vec![0.25]);
        assert_eq!(comp, 0.75);
    }
}
