//! Tests of the three methods, the budget, the cache, restarts and input repair.

use super::run::{point_key, LocalSearch, Run};
use super::space::{max_distance, Space};
use super::*;
use std::convert::Infallible;

const METHODS: [OptMethod; 3] = [
    OptMethod::PatternSearch,
    OptMethod::RotatingCoordinates,
    OptMethod::NelderMead,
];

/// What a test run saw: the result and the size of every objective call.
struct Seen {
    result: OptResult,
    batch_sizes: Vec<usize>,
}

/// Minimizes a scalar function, checking that every point is inside the bounds.
fn solve(
    method: OptMethod,
    bounds: &[(f64, f64)],
    x0: &[f64],
    starts: usize,
    seed: u64,
    opts: &OptOptions,
    g: impl Fn(&[f64]) -> f64,
) -> Seen {
    let mut batch_sizes = Vec::new();
    let result = minimize(method, bounds, x0, starts, seed, opts, |points| {
        batch_sizes.push(points.len());
        for p in points {
            assert_eq!(p.len(), bounds.len());
            for (v, &(lo, hi)) in p.iter().zip(bounds) {
                assert!(lo <= *v && *v <= hi, "{method:?}: {v} outside [{lo}, {hi}]");
            }
        }
        Ok::<_, Infallible>(points.iter().map(|p| g(p)).collect())
    })
    .unwrap_or_else(|e| match e {});
    Seen {
        result,
        batch_sizes,
    }
}

fn opts(max_evaluations: usize, tolerance: f64) -> OptOptions {
    OptOptions {
        max_evaluations,
        initial_step: 0.1,
        tolerance,
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn rosenbrock(x: &[f64]) -> f64 {
    (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2)
}

#[test]
fn every_method_finds_the_minimum_of_rosenbrocks_function() {
    for method in METHODS {
        let seen = solve(
            method,
            &[(-2.0, 2.0), (-2.0, 2.0)],
            &[-1.2, 1.0],
            1,
            1,
            &opts(3000, 1e-8),
            rosenbrock,
        );
        let r = &seen.result;
        assert!(
            distance(&r.best_x, &[1.0, 1.0]) < 1e-2,
            "{method:?}: {:?} after {} evaluations ({:?})",
            r.best_x,
            r.evaluations,
            r.stopped
        );
        assert!(r.evaluations <= 3000);
    }
}

#[test]
fn a_quadratic_whose_minimum_lies_outside_the_box_is_solved_on_the_bound() {
    // Unconstrained minimum (3, -0.25); in [-1, 1]² the solution is (1, -0.25).
    let g = |x: &[f64]| (x[0] - 3.0).powi(2) + 2.0 * (x[1] + 0.25).powi(2);
    for method in METHODS {
        let seen = solve(
            method,
            &[(-1.0, 1.0), (-1.0, 1.0)],
            &[-0.5, 0.5],
            1,
            1,
            &opts(2000, 1e-7),
            g,
        );
        let r = &seen.result;
        assert_eq!(r.best_x[0], 1.0, "{method:?}: {:?}", r.best_x);
        assert!(
            (r.best_x[1] + 0.25).abs() < 1e-4,
            "{method:?}: {:?}",
            r.best_x
        );
        assert!((r.best_objective - 4.0).abs() < 1e-6);
    }
}

#[test]
fn the_minimax_of_three_quadratics_is_found_where_two_of_them_are_equal() {
    // f1 = (x-1)² + y², f2 = (x+1)² + y² + k, f3 = 3((x+k/4)² + y²) + 1.
    // f1 = f2 on the line x = -k/4, where max(f1, f2) = (1 + k/4)² + y², least at
    // y = 0; there λ∇f1 + (1-λ)∇f2 = 0 with λ = (1 - k/4)/2 ∈ [0, 1], so this is the
    // minimax of f1 and f2, and f3 = 1 < (1 + k/4)² is inactive there (it dominates
    // far from it, e.g. at the start point).
    let k = 0.5;
    let x_star = [-k / 4.0, 0.0];
    let f_star = (1.0 + k / 4.0_f64).powi(2);
    let g = move |p: &[f64]| {
        let (x, y) = (p[0], p[1]);
        let f1 = (x - 1.0).powi(2) + y * y;
        let f2 = (x + 1.0).powi(2) + y * y + k;
        let f3 = 3.0 * ((x + k / 4.0).powi(2) + y * y) + 1.0;
        f1.max(f2).max(f3)
    };
    for method in METHODS {
        let seen = solve(
            method,
            &[(-2.0, 2.0), (-2.0, 2.0)],
            &[1.5, 1.8],
            1,
            1,
            &opts(2000, 1e-7),
            g,
        );
        let r = &seen.result;
        assert!(
            distance(&r.best_x, &x_star) < 1e-3,
            "{method:?}: {:?} ({:?})",
            r.best_x,
            r.stopped
        );
        assert!((r.best_objective - f_star).abs() < 1e-5, "{method:?}");
    }
}

#[test]
fn a_shifted_four_dimensional_sphere_is_minimized_in_every_coordinate() {
    let centre = [0.3, -1.2, 2.5, 0.7];
    let bounds = [(-1.0, 1.0), (-5.0, 5.0), (0.0, 10.0), (-2.0, 2.0)];
    let g = move |x: &[f64]| x.iter().zip(&centre).map(|(a, c)| (a - c).powi(2)).sum();
    for method in METHODS {
        let seen = solve(method, &bounds, &[0.0; 4], 1, 1, &opts(3000, 1e-7), g);
        let r = &seen.result;
        assert!(
            distance(&r.best_x, &centre) < 1e-4,
            "{method:?}: {:?} after {}",
            r.best_x,
            r.evaluations
        );
    }
}

#[test]
fn the_same_seed_reproduces_the_same_history_and_another_seed_does_not() {
    let bounds = [(-2.0, 2.0), (-2.0, 2.0)];
    for method in METHODS {
        let run = |seed| {
            solve(
                method,
                &bounds,
                &[0.0, 0.0],
                4,
                seed,
                &opts(150, 1e-4),
                rosenbrock,
            )
        };
        let (a, b, c) = (run(42), run(42), run(43));
        assert_eq!(a.result, b.result, "{method:?}");
        assert_eq!(a.batch_sizes, b.batch_sizes);
        assert_ne!(a.result.history, c.result.history, "{method:?}");
        // Start 0 is x0 whatever the seed.
        assert_eq!(a.result.starts[0], c.result.starts[0]);
    }
}

#[test]
fn start_zero_is_x0_exactly_and_the_other_starts_are_random_points_of_the_box() {
    // 0.3 and 0.7 do not survive a round trip through normalized coordinates.
    let bounds = [(-1.0, 1.0), (0.1, 2.9), (-5.0, 5.0)];
    let x0 = [0.3, 0.7, 9.0];
    for method in METHODS {
        let seen = solve(method, &bounds, &x0, 5, 11, &opts(30, 1e-3), |x| {
            x.iter().map(|v| v * v).sum()
        });
        let r = &seen.result;
        assert_eq!(r.history[0].x, vec![0.3, 0.7, 5.0], "{method:?}");
        assert_eq!(r.starts[0].initial_x, vec![0.3, 0.7, 5.0]);
        let firsts: Vec<&Vec<f64>> = r.starts.iter().map(|s| &s.initial_x).collect();
        for (i, a) in firsts.iter().enumerate() {
            for b in &firsts[..i] {
                assert_ne!(a, b);
            }
        }
    }
}

#[test]
fn multiple_starts_escape_the_wrong_basin_of_a_double_well() {
    // Minima near x = +0.96 (local) and x = -1.04 (global); start 0 is in the local one.
    let g = |x: &[f64]| (x[0] * x[0] - 1.0).powi(2) + 0.3 * x[0];
    let global = |x: f64| 4.0 * x * (x * x - 1.0) + 0.3; // derivative
    for method in METHODS {
        let seen = solve(method, &[(-2.0, 2.0)], &[1.0], 6, 7, &opts(200, 1e-8), g);
        let r = &seen.result;
        assert!(
            r.starts[0].best_x[0] > 0.0,
            "{method:?}: start 0 left its basin"
        );
        assert!(r.best_x[0] < -1.0, "{method:?}: {:?}", r.best_x);
        assert!(
            global(r.best_x[0]).abs() < 1e-3,
            "{method:?}: not stationary"
        );
        assert_eq!(r.starts.len(), 6);
    }
}

#[test]
fn max_evaluations_is_never_exceeded_in_any_start() {
    for method in METHODS {
        for budget in [0, 1, 2, 3, 7, 37] {
            let seen = solve(
                method,
                &[(-2.0, 2.0), (-2.0, 2.0), (-1.0, 3.0)],
                &[0.0, 0.0, 0.0],
                3,
                5,
                &opts(budget, 1e-9),
                |x| rosenbrock(x) + x[2] * x[2],
            );
            let r = &seen.result;
            let points: usize = seen.batch_sizes.iter().sum();
            assert_eq!(points, r.evaluations);
            assert_eq!(r.history.len(), r.evaluations);
            for s in &r.starts {
                assert_eq!(s.evaluations, budget, "{method:?} budget {budget}");
                assert_eq!(s.stopped, StopReason::MaxEvaluations);
                let n = r.history.iter().filter(|e| e.start == s.start).count();
                assert_eq!(n, budget);
            }
            if budget == 0 {
                assert!(seen.batch_sizes.is_empty());
                assert_eq!(r.best_objective, f64::INFINITY);
            }
        }
    }
}

#[test]
fn an_error_from_the_objective_aborts_the_run_and_is_returned() {
    for method in METHODS {
        let mut seen_points = 0;
        let mut calls = 0;
        let mut objective = |points: &[Vec<f64>]| {
            calls += 1;
            if seen_points >= 10 {
                return Err(format!("cancelled at call {calls}"));
            }
            seen_points += points.len();
            Ok(points.iter().map(|p| rosenbrock(p)).collect())
        };
        let bounds = [(-2.0, 2.0), (-2.0, 2.0)];
        let out = minimize_with_partial(
            method,
            &bounds,
            &[0.0, 0.0],
            3,
            1,
            &opts(100, 1e-6),
            &mut objective,
        );
        let Err(aborted) = out else {
            panic!("{method:?}: the error was swallowed");
        };
        assert_eq!(aborted.error, format!("cancelled at call {calls}"));
        assert_eq!(aborted.partial.stopped, StopReason::Cancelled);
        assert_eq!(aborted.partial.evaluations, seen_points);
        assert_eq!(
            aborted.partial.starts.len(),
            1,
            "no start after the failure"
        );
        assert_eq!(aborted.partial.starts[0].stopped, StopReason::Cancelled);

        let calls_before = calls;
        let err = minimize(method, &bounds, &[0.0, 0.0], 3, 1, &opts(100, 1e-6), |_| {
            Err::<Vec<f64>, _>("boom")
        });
        assert_eq!(err, Err("boom"));
        assert_eq!(calls, calls_before);
    }
}

#[test]
fn pattern_search_evaluates_the_two_trials_of_each_coordinate_together() {
    let seen = solve(
        OptMethod::PatternSearch,
        &[(-2.0, 2.0), (-2.0, 2.0)],
        &[-1.2, 1.0],
        1,
        1,
        &opts(300, 1e-6),
        rosenbrock,
    );
    assert_eq!(seen.batch_sizes[0], 1, "the base point alone");
    assert_eq!(seen.batch_sizes[1], 2, "first exploratory pair");
    assert!(seen.batch_sizes.iter().all(|&b| b <= 2));
    let pairs = seen.batch_sizes.iter().filter(|&&b| b == 2).count();
    assert!(pairs * 2 > seen.batch_sizes.len(), "mostly pairs: {pairs}");
    // The history records which evaluations shared a batch.
    let h = &seen.result.history;
    assert_eq!(h[1].batch, h[2].batch);
}

/// Batch sizes of one local search (no restarts) on the unit box.
fn local_batches(
    search: LocalSearch<Infallible>,
    u0: &[f64],
    g: impl Fn(&[f64]) -> f64,
) -> Vec<usize> {
    let space = Space::new(&vec![(0.0, 1.0); u0.len()], u0);
    let mut sizes = Vec::new();
    let mut f = |points: &[Vec<f64>]| {
        sizes.push(points.len());
        Ok::<_, Infallible>(points.iter().map(|p| g(p)).collect())
    };
    let mut history = Vec::new();
    let mut run = Run {
        f: &mut f,
        space: &space,
        start: 0,
        budget: 200,
        used: 0,
        batches: 0,
        cache: HashMap::new(),
        best: None,
        history: &mut history,
    };
    let _ = search(&mut run, u0.to_vec(), 0.1, 1e-3);
    sizes
}

#[test]
fn nelder_mead_evaluates_its_initial_simplex_and_its_shrinks_as_batches() {
    // A needle at the start point: every reflection and contraction fails, so the
    // simplex can only shrink onto it.
    let u0 = [0.5, 0.3, 0.9];
    let needle = move |u: &[f64]| {
        if max_distance(u, &u0) < 1e-12 {
            0.0
        } else {
            1.0
        }
    };
    let sizes = local_batches(nelder_mead, &u0, needle);
    assert_eq!(sizes[0], 4, "n + 1 vertices at once");
    assert_eq!(&sizes[1..4], [1, 1, 3], "reflection, contraction, shrink");
    assert!(sizes.iter().all(|&b| b == 1 || b == 3 || b == 4));
}

#[test]
fn a_restart_begins_from_the_best_point_and_reuses_its_value() {
    let bounds = [(-1.0, 1.0); 3];
    let seen = solve(
        OptMethod::NelderMead,
        &bounds,
        &[0.5, -0.3, 0.9],
        1,
        1,
        &opts(500, 1e-6),
        |x| x.iter().map(|v| v.abs()).sum(),
    );
    // The restart simplex shares its best vertex with the cache: n new points.
    assert_eq!(seen.batch_sizes[0], 4);
    assert!(seen.batch_sizes[1..].contains(&3));
    assert!(seen.result.best_objective < 1e-5);
    assert_eq!(seen.result.stopped, StopReason::Converged);
}

#[test]
fn on_a_kink_no_axis_follows_the_rotating_methods_still_find_the_minimax() {
    // The problem above rotated by 30°: the kink line is no longer an axis.
    let k = 0.5;
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let x_star = [-k / 4.0 * c, -k / 4.0 * s];
    let f_star = (1.0 + k / 4.0_f64).powi(2);
    let g = move |p: &[f64]| {
        let (x, y) = (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
        let f1 = (x - 1.0).powi(2) + y * y;
        let f2 = (x + 1.0).powi(2) + y * y + k;
        let f3 = 3.0 * ((x + k / 4.0).powi(2) + y * y) + 1.0;
        f1.max(f2).max(f3)
    };
    // Along the kink the objective is only quadratic (f* + t²) while across it it is
    // linear, so the position along it is ill-conditioned: the objective is what counts.
    // Nelder–Mead's simplex stretches along the kink and pins the point too; rotating
    // coordinates need a direction within the (narrowing) descent cone and stop
    // slightly earlier.
    for (method, x_error, f_error) in [
        (OptMethod::NelderMead, 1e-3, 1e-6),
        (OptMethod::RotatingCoordinates, 2e-2, 1e-4),
    ] {
        let seen = solve(
            method,
            &[(-2.0, 2.0), (-2.0, 2.0)],
            &[1.5, 1.8],
            1,
            1,
            &opts(2000, 1e-7),
            g,
        );
        let r = &seen.result;
        assert!(
            distance(&r.best_x, &x_star) < x_error,
            "{method:?}: {:?}",
            r.best_x
        );
        let error = r.best_objective - f_star;
        assert!((0.0..f_error).contains(&error), "{method:?}: {error}");
    }
    // Coordinate search stops short on such a kink, but it does stop (rounding noise
    // must not keep it creeping until the budget is gone) and lands close.
    let seen = solve(
        OptMethod::PatternSearch,
        &[(-2.0, 2.0), (-2.0, 2.0)],
        &[1.5, 1.8],
        1,
        1,
        &opts(2000, 1e-7),
        g,
    );
    let r = &seen.result;
    assert_eq!(r.stopped, StopReason::Converged);
    assert!(r.evaluations < 500, "{}", r.evaluations);
    assert!(r.best_objective < 1.01 * f_star, "{}", r.best_objective);
}

#[test]
fn rotating_coordinates_evaluates_one_point_at_a_time() {
    let seen = solve(
        OptMethod::RotatingCoordinates,
        &[(-2.0, 2.0), (-2.0, 2.0)],
        &[-1.2, 1.0],
        1,
        1,
        &opts(100, 1e-6),
        rosenbrock,
    );
    assert!(seen.batch_sizes.iter().all(|&b| b == 1));
}

#[test]
fn best_so_far_never_increases_within_a_start_and_matches_the_history() {
    for method in METHODS {
        let seen = solve(
            method,
            &[(-2.0, 2.0), (-2.0, 2.0)],
            &[0.0, 0.0],
            3,
            9,
            &opts(120, 1e-6),
            rosenbrock,
        );
        let r = &seen.result;
        for s in &r.starts {
            let h: Vec<&Evaluation> = r.history.iter().filter(|e| e.start == s.start).collect();
            let mut best = f64::INFINITY;
            for (i, e) in h.iter().enumerate() {
                assert_eq!(e.evaluation, i);
                best = best.min(e.objective);
                assert_eq!(e.best_so_far, best);
            }
            assert_eq!(s.best_objective, best);
            let at_best = h.iter().find(|e| e.objective == best).map(|e| e.x.clone());
            assert_eq!(Some(s.best_x.clone()), at_best);
        }
        let overall = r
            .starts
            .iter()
            .map(|s| s.best_objective)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(r.best_objective, overall);
        assert_eq!(
            r.evaluations,
            r.starts.iter().map(|s| s.evaluations).sum::<usize>()
        );
    }
}

#[test]
fn no_point_is_evaluated_twice_within_a_start() {
    for method in METHODS {
        // The optimum sits in a corner, where projection produces repeats.
        let seen = solve(
            method,
            &[(0.0, 1.0), (0.0, 1.0)],
            &[0.9, 0.9],
            2,
            3,
            &opts(400, 1e-6),
            |x| -x[0] - 2.0 * x[1],
        );
        let r = &seen.result;
        for s in &r.starts {
            let mut xs: Vec<Vec<u64>> = r
                .history
                .iter()
                .filter(|e| e.start == s.start)
                .map(|e| point_key(&e.x))
                .collect();
            let n = xs.len();
            xs.sort();
            xs.dedup();
            assert_eq!(xs.len(), n, "{method:?}");
        }
        assert_eq!(r.best_x, vec![1.0, 1.0], "{method:?}");
        assert_eq!(r.stopped, StopReason::Converged, "{method:?}");
    }
}

#[test]
fn non_finite_values_count_as_infinity_and_are_avoided() {
    // NaN for x > 0.5 and -inf at one point: neither may win.
    let g = |x: &[f64]| {
        if x[0] > 0.5 {
            f64::NAN
        } else if x[0] == -2.0 {
            f64::NEG_INFINITY
        } else {
            (x[0] + 0.5).powi(2)
        }
    };
    for method in METHODS {
        let seen = solve(method, &[(-2.0, 2.0)], &[1.0], 3, 2, &opts(300, 1e-8), g);
        let r = &seen.result;
        assert!(
            (r.best_x[0] + 0.5).abs() < 1e-4,
            "{method:?}: {:?}",
            r.best_x
        );
        assert!(r.history.iter().all(|e| !e.objective.is_nan()));
        assert!(r.history.iter().any(|e| e.objective == f64::INFINITY));
    }
}

#[test]
fn a_variable_with_equal_bounds_is_held_fixed() {
    let g = |x: &[f64]| (x[0] - 0.2).powi(2) + (x[1] - 7.0).powi(2) + (x[2] + 0.4).powi(2);
    for method in METHODS {
        let seen = solve(
            method,
            &[(-1.0, 1.0), (3.0, 3.0), (-1.0, 1.0)],
            &[0.0, 5.0, 0.0],
            1,
            1,
            &opts(500, 1e-7),
            g,
        );
        let r = &seen.result;
        assert!(r.history.iter().all(|e| e.x[1] == 3.0));
        assert_eq!(r.starts[0].initial_x, vec![0.0, 3.0, 0.0]);
        assert!(
            distance(&r.best_x, &[0.2, 3.0, -0.4]) < 1e-4,
            "{method:?}: {:?}",
            r.best_x
        );
    }
    // Nothing free at all: one evaluation, converged.
    let seen = solve(
        OptMethod::NelderMead,
        &[(2.0, 2.0)],
        &[0.0],
        1,
        1,
        &opts(10, 1e-3),
        |x| x[0],
    );
    assert_eq!(seen.result.evaluations, 1);
    assert_eq!(seen.result.best_x, vec![2.0]);
    assert_eq!(seen.result.stopped, StopReason::Converged);
}

#[test]
fn invalid_input_is_reported_by_check_problem_and_repaired_by_minimize() {
    let bad = OptOptions {
        max_evaluations: 0,
        initial_step: f64::NAN,
        tolerance: -1.0,
    };
    let bounds = [(1.0, -1.0), (f64::NEG_INFINITY, 2.0), (0.0, 1.0)];
    let problems = check_problem(&bounds, &[f64::NAN, 0.0], 0, &bad);
    let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
    assert_eq!(
        fields,
        [
            "bounds[0]",
            "bounds[1]",
            "x0",
            "x0[0]",
            "starts",
            "options.max_evaluations",
            "options.initial_step",
            "options.tolerance"
        ]
    );
    assert!(check_problem(&[(0.0, 1.0)], &[0.5], 1, &OptOptions::default()).is_empty());

    let repaired = OptOptions {
        max_evaluations: 50,
        ..bad
    };
    for method in METHODS {
        let seen = solve(
            method,
            &[(-1.0, 1.0), (2.0, 2.0), (0.0, 1.0)],
            &[f64::NAN],
            0,
            1,
            &repaired,
            |x| x[0] * x[0] + x[2],
        );
        let r = &seen.result;
        assert_eq!(r.starts.len(), 1);
        assert_eq!(r.starts[0].initial_x, vec![0.0, 2.0, 0.5]);
        assert!(r.evaluations <= 50);
    }
    // Reversed and half-infinite bounds: swapped, and fixed at the finite end.
    let seen = solve(
        OptMethod::PatternSearch,
        &[(0.0, 1.0)],
        &[0.5],
        1,
        1,
        &opts(20, 1e-3),
        |x| x[0],
    );
    assert_eq!(seen.result.best_x, vec![0.0]);
    let mut seen_x = Vec::new();
    let r = minimize(
        OptMethod::PatternSearch,
        &bounds,
        &[0.0, 0.0, 0.0],
        1,
        1,
        &opts(20, 1e-3),
        |p| {
            seen_x.extend(p.iter().cloned());
            Ok::<_, Infallible>(p.iter().map(|x| x[0] + x[2]).collect())
        },
    )
    .unwrap_or_else(|e| match e {});
    assert!(seen_x
        .iter()
        .all(|x| (-1.0..=1.0).contains(&x[0]) && x[1] == 2.0));
    assert_eq!(r.best_x, vec![-1.0, 2.0, 0.0]);
}

#[test]
fn options_and_methods_serialize_in_snake_case() {
    let json = serde_json::to_string(&OptMethod::RotatingCoordinates).unwrap();
    assert_eq!(json, "\"rotating_coordinates\"");
    let m: OptMethod = serde_json::from_str("\"nelder_mead\"").unwrap();
    assert_eq!(m, OptMethod::NelderMead);
    let o: OptOptions = serde_json::from_str(r#"{"max_evaluations": 40}"#).unwrap();
    assert_eq!(o.max_evaluations, 40);
    assert_eq!(o.initial_step, OptOptions::default().initial_step);
    assert!(serde_json::from_str::<OptOptions>(r#"{"max_evals": 40}"#).is_err());
    let stop = serde_json::to_string(&StopReason::MaxEvaluations).unwrap();
    assert_eq!(stop, "\"max_evaluations\"");
}
