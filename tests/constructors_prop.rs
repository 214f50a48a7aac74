//! Property tests (proptest) of the constructors a scenario file reaches
//! (issue 13): on any input, finite or not, huge or degenerate, they return
//! `Ok` with a valid object or an `Err` naming the problem; they never panic.

use beliefplan::geometry::ConvexPolygon;
use beliefplan::*;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// Numbers a file can hold: ordinary, tiny, huge, zero, negative, NaN, infinite.
fn any_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -10.0f64..10.0,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e308),
        1 => Just(-1e308),
        1 => Just(1e-300),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn polygons_are_valid_or_refused(v in prop::collection::vec((any_number(), any_number()), 0..9)) {
        let pts: Vec<[f64; 2]> = v.iter().map(|&(x, y)| [x, y]).collect();
        match ConvexPolygon::new(&pts) {
            Ok(p) => {
                prop_assert!(p.vertices().len() >= 3);
                prop_assert!(p.area() > 0.0 && p.area().is_finite());
                prop_assert!(p.vertices().iter().all(|q| q[0].is_finite() && q[1].is_finite()));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn beliefs_are_normalised_or_refused(
        p in prop::collection::vec(any_number(), 0..24),
        w in prop::collection::vec(any_number(), 0..12),
        dim in 1usize..4,
    ) {
        let weights = if w.is_empty() { None } else { Some(w) };
        match ParticleBelief::new(p, dim, weights) {
            Ok(b) => {
                let total: f64 = b.weights().iter().sum();
                prop_assert!((total - 1.0).abs() < 1e-9, "weights sum to {total}");
                prop_assert!(b.weights().iter().all(|v| v.is_finite() && *v >= 0.0));
                prop_assert!(b.particles().iter().all(|v| v.is_finite()));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn mixtures_are_valid_or_refused(
        comps in prop::collection::vec((any_number(), any_number(), any_number(), any_number(), any_number()), 0..4),
    ) {
        let c: Vec<(f64, DVector<f64>, DMatrix<f64>)> = comps
            .iter()
            .map(|&(w, m0, m1, c0, c1)| (w, DVector::from_vec(vec![m0, m1]), DMatrix::from_row_slice(2, 2, &[c0, c1, c1, c0])))
            .collect();
        if let Ok(g) = GaussianMixture::new(c) {
            let b = g.sample(50, 1).unwrap();
            prop_assert!(b.particles().iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn sensors_and_penalties_are_valid_or_refused(
        x in any_number(), y in any_number(), s0 in any_number(), s1 in any_number(), weight in any_number(),
        a in any_number(), b in any_number(), margin in any_number(), pb in any_number(), eps in any_number(),
    ) {
        if let Ok(l) = Landmark::new([x, y], s0, s1) {
            let _ = RangeSensor::new(2, [0, 1], vec![l], weight);
        }
        let mut pen = ObstaclePenalty::new(2).unwrap();
        let r = pen.add_from_geometry(DVector::from_vec(vec![x, y]), &[a, b], None, margin, pb, eps);
        if r.is_ok() {
            let mut g = DVector::zeros(2);
            let mut h = DMatrix::zeros(2, 2);
            let v = pen.penalty(&DVector::from_vec(vec![0.5, 0.5]), &mut g, &mut h);
            prop_assert!(!v.is_nan());
        }
    }
}
