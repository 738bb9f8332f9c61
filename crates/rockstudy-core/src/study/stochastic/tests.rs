use crate::error::StudyError;
use crate::linearize::Solution;

use super::optimize::score;
use super::peak::brent_max;

#[test]
fn brent_finds_the_maximum_between_grid_points() {
    // A narrow Lorentzian peak between two samples of a coarse grid.
    let peak = |x: f64| 1.0 / (1e-4 + (x - 1.234_567_89).powi(2));
    let mut f = |x: f64| Ok(peak(x));
    let (x, v) = brent_max(&mut f, (1.0, 1.5), 1.25, peak(1.25)).unwrap();
    assert!((x - 1.234_567_89).abs() < 1e-8, "{x}");
    assert!((v - 1e4).abs() < 1e-8 * 1e4, "{v}");
}

#[test]
fn only_numerical_failures_of_a_design_score_infinity() {
    let never = |_: &Solution| -> Result<f64, StudyError> { unreachable!() };
    let numerical = score(Err(StudyError::Numerical("unstable".into())), never);
    assert_eq!(numerical.ok(), Some(f64::INFINITY));
    for e in [
        StudyError::Internal("the executor returned 2 outputs for 3 tasks".into()),
        StudyError::Remote("chunk 0/1: unreadable output".into()),
        StudyError::Cancelled,
    ] {
        let text = e.to_string();
        match score(Err(e), never) {
            Err(back) => assert_eq!(back.to_string(), text),
            Ok(v) => panic!("{text} scored {v}"),
        }
    }
}
