//! The driver of an optimization: the direct search, each objective call a batch of
//! sweeps, then the reported sweeps and the history.

use crate::error::StudyError;
use crate::minimax::{self, OptOptions};
use crate::study::fanout::{self, Batches, Task, Variant};
use crate::study::sensitivity::param_value;
use crate::study::sweep::{NumericsSummary, SweepPoint};
use crate::uq::stats::wilson;

use super::result::{design_map, history_rows};
use super::{
    Best, CurveOutcome, CurveOutcomes, FleetOutcome, OptimizeResult, OptimizeSpec, SpeedExceedance,
};

/// Per speed, the fraction of the fleet's `sweeps` (one per car) past `criterion`.
fn exceedance(spec: &OptimizeSpec, sweeps: &[Vec<SweepPoint>]) -> Vec<f64> {
    let criterion = spec.fleet.as_ref().map(|f| f.criterion).unwrap_or_default();
    let n = spec.speeds_mph.len();
    let m = sweeps.len().max(1);
    (0..n)
        .map(|j| {
            let k = sweeps
                .iter()
                .filter(|s| {
                    s.get(j)
                        .is_some_and(|p| criterion.exceeded(p, &spec.criteria))
                })
                .count();
            k as f64 / m as f64
        })
        .collect()
}

/// The point tasks of the fleet around design `x`: each car's variant carries the design
/// and then the car's uncertain values (`Variant::Design` of length design + uncertain).
fn fleet_variants(spec: &OptimizeSpec, vars: &[(String, [f64; 2])], x: &[f64]) -> Vec<Variant> {
    spec.fleet_at(vars, x)
        .cars()
        .into_iter()
        .map(|(car, _)| Variant::Design {
            x: x.iter().copied().chain(car).collect(),
        })
        .collect()
}

/// Driver of an optimization: a batch per objective call holding the sweeps of its
/// feasible trial points (the `before` sweep rides along with the first), then the
/// `after` sweep.
pub(crate) fn drive(spec: &OptimizeSpec, b: &Batches) -> Result<OptimizeResult, StudyError> {
    let vars = spec.design_vars();
    let n = spec.speeds_mph.len();
    let feasible = |x: &[f64]| {
        let (veh, _) = spec.with_design(&vars, x);
        spec.constraints.iter().all(|c| c.satisfied(&veh))
    };
    let x0: Vec<f64> = vars
        .iter()
        .map(|(n, [lo, hi])| param_value(&spec.vehicle, &spec.track, n).clamp(*lo, *hi))
        .collect();
    let bounds: Vec<(f64, f64)> = vars.iter().map(|(_, [lo, hi])| (*lo, *hi)).collect();
    let opts = OptOptions {
        max_evaluations: spec.max_evaluations,
        initial_step: spec.initial_step,
        tolerance: spec.tolerance,
    };
    let fleet = spec.fleet_objective();
    let curves = spec.curve_objective();
    let cars = spec.cars_per_evaluation() as usize;
    // Curve mode: the response curve of every design evaluated.
    let mut curve_log: Vec<(Vec<f64>, CurveOutcome)> = Vec::new();
    // Fleet mode: the exceedance per speed of every design evaluated.
    let mut fleet_log: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
    let mut before: Option<Vec<SweepPoint>> = None;
    let mut feasible_log: Vec<bool> = Vec::new();
    let mut numerics = NumericsSummary::of(&[]);
    let mut best = fanout::BestSoFar::new(vars.iter().map(|(n, _)| n.as_str()).collect());
    let result = minimax::minimize(
        spec.method,
        &bounds,
        &x0,
        spec.starts,
        spec.seed,
        &opts,
        |points: &[Vec<f64>]| {
            let ok: Vec<bool> = points.iter().map(|x| feasible(x)).collect();
            // Explicit constraint: an infeasible design is never simulated, but its sweep
            // counts as done.
            let skipped = ok.iter().filter(|f| !**f).count() as u64;
            let per_design = if curves {
                super::CURVE_SIMULATIONS
            } else {
                (n * cars) as u64
            };
            b.skip(skipped * per_design);
            // The independent trial points of one call (and, the first time, the `before`
            // sweep) make one batch.
            let mut variants = Vec::new();
            if before.is_none() {
                variants.push(Variant::Base);
            }
            for (x, _) in points.iter().zip(&ok).filter(|(_, f)| **f) {
                if fleet {
                    variants.extend(fleet_variants(spec, &vars, x));
                } else {
                    variants.push(Variant::Design { x: x.clone() });
                }
            }
            let mut tasks: Vec<Task> = Vec::new();
            if curves {
                // The `before` sweep's points, then one curve per feasible design.
                let (base, designs) = variants.split_at(usize::from(before.is_none()));
                tasks.extend(base.iter().flat_map(|v| fanout::sweep_tasks(v, n)));
                tasks.extend(designs.iter().map(|v| Task::Curve { variant: v.clone() }));
            } else {
                tasks.extend(variants.iter().flat_map(|v| fanout::sweep_tasks(v, n)));
            }
            let mut outputs = b.run(tasks)?;
            let curve_outputs = if curves {
                let points = if before.is_none() { n } else { 0 };
                fanout::curves(outputs.split_off(points.min(outputs.len())))?
            } else {
                Vec::new()
            };
            let mut curve_outputs = curve_outputs.into_iter();
            let mut sweeps = fanout::sweeps(outputs, n)?.into_iter();
            let mut next = || sweeps.next().ok_or_else(|| fanout::unexpected("point"));
            if before.is_none() {
                let b = next()?;
                numerics.add(&b);
                before = Some(b);
            }
            let mut values = Vec::with_capacity(points.len());
            for (x, &f) in points.iter().zip(&ok) {
                values.push(if !f {
                    f64::INFINITY
                } else if fleet {
                    let fleet_sweeps = (0..cars).map(|_| next()).collect::<Result<Vec<_>, _>>()?;
                    for s in &fleet_sweeps {
                        numerics.add(s);
                    }
                    let p = exceedance(spec, &fleet_sweeps);
                    let worst = p.iter().copied().fold(0.0, f64::max);
                    fleet_log.push((x.clone(), p));
                    worst
                } else if curves {
                    let c = curve_outputs
                        .next()
                        .ok_or_else(|| fanout::unexpected("curve"))?;
                    let f = c.objective();
                    curve_log.push((x.clone(), c));
                    f
                } else {
                    let sweep = next()?;
                    numerics.add(&sweep);
                    spec.objective.of(&sweep)
                });
            }
            feasible_log.extend(ok);
            best.observe(b, points, &values);
            Ok::<_, StudyError>(values)
        },
    )?;
    let before = match before {
        Some(p) => p,
        // The objective was never called: `before` gets a batch of its own.
        None => {
            let p = fanout::one_sweep(b.run(fanout::sweep_tasks(&Variant::Base, n).collect())?, n)?;
            numerics.add(&p);
            p
        }
    };
    let best_x = result.best_x.clone();
    let mut fleet_outcome = None;
    let mut curve_outcomes = None;
    let baseline_objective = if curves {
        let logged = |x: &[f64]| {
            curve_log
                .iter()
                .find(|(y, _)| y.as_slice() == x)
                .map(|(_, c)| c.clone())
        };
        // The baseline's curve: from the search, or a task of its own.
        let base = match logged(&x0) {
            Some(c) => c,
            None => {
                let task = Task::Curve {
                    variant: Variant::Design { x: x0.clone() },
                };
                fanout::curves(b.run(vec![task])?)?
                    .pop()
                    .ok_or_else(|| fanout::unexpected("curve"))?
            }
        };
        let best_c = logged(&best_x).unwrap_or_else(|| base.clone());
        let f = base.objective();
        curve_outcomes = Some(CurveOutcomes {
            baseline: base,
            best: best_c,
        });
        f
    } else if fleet {
        let logged = |x: &[f64], log: &[(Vec<f64>, Vec<f64>)]| {
            log.iter()
                .find(|(y, _)| y.as_slice() == x)
                .map(|(_, p)| p.clone())
        };
        // The baseline fleet: from the search, or a batch of its own (the search may have
        // started elsewhere, or x0 may be infeasible).
        let base_p = match logged(&x0, &fleet_log) {
            Some(p) => p,
            None => {
                let tasks = fleet_variants(spec, &vars, &x0)
                    .iter()
                    .flat_map(|v| fanout::sweep_tasks(v, n).collect::<Vec<_>>())
                    .collect();
                let sweeps = fanout::sweeps(b.run(tasks)?, n)?;
                for s in &sweeps {
                    numerics.add(s);
                }
                exceedance(spec, &sweeps)
            }
        };
        let best_p = logged(&best_x, &fleet_log).unwrap_or_else(|| base_p.clone());
        let f = spec.fleet.clone().unwrap_or_default();
        let speeds = spec.speeds_mph.speeds();
        let rows = |p: &[f64]| -> Vec<SpeedExceedance> {
            speeds
                .iter()
                .zip(p)
                .map(|(&speed_mph, &p)| SpeedExceedance {
                    speed_mph,
                    p,
                    ci: wilson((p * f.samples as f64).round() as usize, f.samples),
                })
                .collect()
        };
        let worst = base_p.iter().copied().fold(0.0, f64::max);
        fleet_outcome = Some(FleetOutcome {
            criterion: f.criterion,
            samples: f.samples,
            sampling: f.sampling,
            seed: f.seed,
            baseline: rows(&base_p),
            best: rows(&best_p),
        });
        worst
    } else {
        spec.objective.of(&before)
    };
    let after_tasks = fanout::sweep_tasks(&Variant::Design { x: best_x.clone() }, n).collect();
    let after = fanout::one_sweep(b.run(after_tasks)?, n)?;
    numerics.add(&after);
    let mut reported = NumericsSummary::of(&before);
    reported.add(&after);
    let history = history_rows(&result.history, &vars)
        .into_iter()
        .enumerate()
        .map(|(i, row)| row.with_feasible(feasible_log.get(i).copied().unwrap_or(true)))
        .collect();
    let reduction_pct = if baseline_objective != 0.0 {
        100.0 * (baseline_objective - result.best_objective) / baseline_objective.abs()
    } else {
        0.0
    };
    Ok(OptimizeResult {
        method: spec.method,
        objective_measure: spec.objective,
        best: Best {
            params: design_map(&vars, &best_x),
            objective: result.best_objective,
        },
        baseline: Best {
            params: design_map(&vars, &x0),
            objective: baseline_objective,
        },
        baseline_objective,
        reduction_pct,
        evaluations: result.evaluations,
        stopped: serde_json::to_value(result.stopped)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        history,
        before,
        after,
        numerics: reported,
        search_numerics: numerics,
        fleet: fleet_outcome,
        curves: curve_outcomes,
    })
}
