//! Core functions the bindings call instead of computing themselves: Platt's
//! light-dark model from the sensor's parameters, and the plots' batched fields.

use beliefplan::baseline::PlattModel;
use beliefplan::cost::ObstaclePenalty;
use beliefplan::models::{information_field, InformationModel, LightDarkSensor};
use nalgebra::{DMatrix, DVector};

#[test]
fn platt_light_dark_with_the_sensor_parameters() {
    let m = PlattModel::light_dark_with(None, None, None, 0, 2.0, 0.0, Some(3.16)).unwrap();
    let d = PlattModel::light_dark();
    assert_eq!(
        (m.a, m.b, m.goal, m.precision_offset, m.precision_slope, m.domain, m.u_max),
        (d.a, d.b, d.goal, d.precision_offset, d.precision_slope, d.domain, d.u_max)
    );

    let a = DMatrix::identity(3, 3);
    let m = PlattModel::light_dark_with(Some(a), Some(DMatrix::identity(3, 3)), None, 1, 4.0, 0.5, None).unwrap();
    assert_eq!(m.goal, DVector::zeros(3));
    assert_eq!(m.precision_offset, 1.0 - 4.0 * 0.5);
    assert_eq!(m.precision_slope, DVector::from_vec(vec![0.0, 4.0, 0.0]));
    assert_eq!(m.domain, vec![(1, 0.5)]);
    assert_eq!(m.u_max, None);

    let err = PlattModel::light_dark_with(None, None, None, 2, 2.0, 0.0, None).unwrap_err().to_string();
    assert!(err.contains("axis") && err.contains("n_x = 2"), "{err}");
}

#[test]
fn information_field_is_minus_log10_trace_w_per_point() {
    let s = LightDarkSensor::new(2, 0, 2.0, 0.0).unwrap();
    let points = [0.0, 0.0, 1.5, -1.0, -2.0, 3.0, 7.0, 0.25];
    let field = information_field(&s, &points, 2).unwrap();
    let mut w = DMatrix::zeros(2, 2);
    for (p, v) in points.chunks(2).zip(&field) {
        s.information_weight(&DVector::from_column_slice(p), &mut w);
        assert_eq!(*v, -w.trace().max(1e-300).log10());
    }
    assert!(information_field(&s, &points, 3).is_err());
    assert!(information_field(&s, &points[..3], 2).is_err());
    assert!(information_field(&s, &[], 2).unwrap().is_empty());
}

#[test]
fn penalty_values_match_value() {
    let mut p = ObstaclePenalty::new(2).unwrap();
    p.add_ellipsoid(DVector::from_vec(vec![1.0, 0.5]), DMatrix::identity(2, 2) * 2.0, 10.0).unwrap();
    p.add_ellipsoid(DVector::from_vec(vec![-1.0, 0.0]), DMatrix::identity(2, 2), 3.0).unwrap();
    let points = [0.0, 0.0, 1.0, 0.5, -1.0, 0.2, 4.0, 4.0];
    let v = p.values(&points, 2).unwrap();
    for (x, v) in points.chunks(2).zip(&v) {
        assert_eq!(*v, p.value(&DVector::from_column_slice(x)));
    }
    assert!(p.values(&points, 4).unwrap_err().to_string().contains("penalty points"));
    assert!(p.values(&points[..3], 2).is_err());
}
