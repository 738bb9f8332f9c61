//! Speed sweeps (Figs. 4.10, 5.11, 6.2–6.8): transient (each speed from rest, in parallel)
//! and steady state (continuation up then down the speed range, with jump detection).

use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::simulate::SimulateSpec;
use crate::simulate::{self, ModelState, SimulateResult};
use crate::spec::{default_duration, CriteriaSpec, ModelKind, SolverSpec};
use crate::study::fanout::{self, Batches, Variant};
use crate::study::{Counter, RunContext, Study};
use crate::track::TrackSpec;

/// An inclusive range of speeds [mph].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
#[schemars(deny_unknown_fields)]
pub struct SpeedRange {
    #[schemars(range(min = 0.5, max = 150.0))]
    pub from: f64,
    #[schemars(range(min = 0.5, max = 150.0))]
    pub to: f64,
    pub step: f64,
}

/// Only the object form `{"from", "to", "step"}`: serde's derived form would also read
/// an array such as `[10, 11, 12]` by position as from/to/step.
impl<'de> Deserialize<'de> for SpeedRange {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Fields {
            from: f64,
            to: f64,
            step: f64,
        }
        let f: Fields = crate::spec::object_only(d, "an object {from, to, step}")?;
        Ok(SpeedRange {
            from: f.from,
            to: f.to,
            step: f.step,
        })
    }
}

/// Most speeds one sweep may have.
pub const MAX_SPEEDS: usize = 2000;

impl Default for SpeedRange {
    /// The seed's critical range, 8–25 mph in 0.5 mph steps (35 speeds).
    fn default() -> Self {
        Self {
            from: 8.0,
            to: 25.0,
            step: 0.5,
        }
    }
}

impl SpeedRange {
    pub fn validate(&self, v: &mut Validator) {
        v.range("from", self.from, 0.5, 150.0);
        v.range("to", self.to, 0.5, 150.0);
        if self.from.is_finite() && self.to.is_finite() && self.to < self.from {
            v.error(
                "to",
                format!("must be >= from ({}), got {}", self.from, self.to),
            );
        }
        if !(self.step.is_finite() && self.step > 0.0) {
            v.error(
                "step",
                format!("must be a finite number > 0, got {}", self.step),
            );
        } else if self.to >= self.from {
            let n = ((self.to - self.from) / self.step).floor() + 1.0;
            if n > MAX_SPEEDS as f64 {
                v.error(
                    "step",
                    format!("range has {n:.0} speeds; at most {MAX_SPEEDS} (raise step)"),
                );
            }
        }
    }

    /// The speeds, from `from` up to `to` (inclusive within rounding).
    pub fn speeds(&self) -> Vec<f64> {
        if !(self.step > 0.0) || self.to < self.from {
            return vec![];
        }
        let n = (((self.to - self.from) / self.step) + 1e-9).floor() as usize + 1;
        (0..n.min(MAX_SPEEDS))
            .map(|i| ((self.from + i as f64 * self.step) * 1e9).round() / 1e9)
            .collect()
    }

    pub fn len(&self) -> usize {
        self.speeds().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Sweep mode.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SweepMode {
    #[default]
    Transient,
    SteadyState,
}

/// Settling and jump criteria of steady-state sweeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SteadyOptions {
    /// Input cycles per block; the amplitude of consecutive blocks is compared.
    #[schemars(range(min = 1, max = 100))]
    pub block_cycles: u32,
    /// Relative change of the block amplitude below which the point has settled.
    #[schemars(range(min = 1e-6, max = 1.0))]
    pub tolerance: f64,
    /// Simulated time per speed before the settling test starts [s].
    #[schemars(range(min = 0.0, max = 600.0))]
    pub min_duration_s: f64,
    /// Cap of simulated time per speed [s]; a point that has not settled is flagged.
    #[schemars(range(min = 0.1, max = 600.0))]
    pub max_duration_s: f64,
    /// A jump is an amplitude change between neighbouring speeds of more than this ratio…
    #[schemars(range(min = 1.0, max = 100.0))]
    pub jump_ratio: f64,
    /// …and more than this many degrees.
    #[schemars(range(min = 0.0, max = 90.0))]
    pub jump_min_deg: f64,
}

impl Default for SteadyOptions {
    fn default() -> Self {
        Self {
            block_cycles: 4,
            tolerance: 0.02,
            min_duration_s: 10.0,
            max_duration_s: 60.0,
            jump_ratio: 1.5,
            jump_min_deg: 0.5,
        }
    }
}

impl SteadyOptions {
    fn validate(&self, v: &mut Validator) {
        if !(1..=100).contains(&self.block_cycles) {
            v.error(
                "block_cycles",
                format!("must be between 1 and 100, got {}", self.block_cycles),
            );
        }
        v.range("tolerance", self.tolerance, 1e-6, 1.0);
        v.range("min_duration_s", self.min_duration_s, 0.0, 600.0);
        v.range("max_duration_s", self.max_duration_s, 0.1, 600.0);
        if self.max_duration_s < self.min_duration_s {
            v.error("max_duration_s", "must be >= min_duration_s");
        }
        v.range("jump_ratio", self.jump_ratio, 1.0, 100.0);
        v.range("jump_min_deg", self.jump_min_deg, 0.0, 90.0);
    }
}

/// `kind: "sweep"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    #[serde(default)]
    pub model: ModelKind,
    #[serde(default)]
    pub mode: SweepMode,
    #[serde(default)]
    pub speeds_mph: SpeedRange,
    /// Simulated time per speed (transient mode) [s].
    #[serde(default = "default_duration")]
    #[schemars(range(min = 0.01, max = crate::spec::MAX_DURATION_S))]
    pub duration_s: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track: TrackSpec,
    #[serde(default)]
    pub solver: SolverSpec,
    #[serde(default)]
    pub criteria: CriteriaSpec,
    #[serde(default)]
    pub steady: SteadyOptions,
    /// Start state of each run (transient) or of the first speed (steady state).
    #[serde(default)]
    pub initial: Option<crate::spec::InitialCondition>,
}

impl SweepSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.nested("speeds_mph", |v| self.speeds_mph.validate(v));
        v.range(
            "duration_s",
            self.duration_s,
            0.01,
            crate::spec::MAX_DURATION_S,
        );
        v.nested("vehicle", |v| self.vehicle.validate(v));
        v.nested("track", |v| self.track.validate(v));
        v.nested("solver", |v| self.solver.validate(v));
        v.nested("criteria", |v| self.criteria.validate(v));
        v.nested("steady", |v| self.steady.validate(v));
    }

    pub fn total_simulations(&self) -> u64 {
        let n = self.speeds_mph.len() as u64;
        match self.mode {
            SweepMode::Transient => n,
            SweepMode::SteadyState => 2 * n,
        }
    }

    /// The single-run spec at one speed.
    pub fn run_spec(&self, speed_mph: f64) -> SimulateSpec {
        SimulateSpec {
            model: self.model,
            speed_mph,
            duration_s: self.duration_s,
            vehicle: self.vehicle.clone(),
            track: self.track.clone(),
            solver: self.solver.clone(),
            criteria: self.criteria.clone(),
            initial: self.initial.clone(),
            time_series: false,
        }
    }
}

/// One speed of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SweepPoint {
    pub speed_mph: f64,
    pub omega_rad_s: f64,
    pub max_abs_rock_angle_deg: f64,
    pub max_abs_rock_angle_rad: f64,
    pub peak_to_peak_rock_angle_deg: f64,
    pub max_side_bearing_force_lbf: f64,
    pub max_centre_plate_force_lbf: f64,
    pub min_wheel_load_fraction: f64,
    pub wheel_lift: bool,
    pub criteria_pass: bool,
    /// Steady state only: amplitude of the θ_c fundamental and its phase lag.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub amplitude_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase_lag_rad: Option<f64>,
    /// Steady state only: simulated time at this speed and whether it settled.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simulated_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settled: Option<bool>,
    /// How sure the point is (the run's convergence check).
    pub numerics: PointNumerics,
}

/// The convergence verdict of one point (see `simulate::Numerics`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PointNumerics {
    /// The check ran and the measures agree within `solver.convergence_tol`.
    pub converged: bool,
    /// Largest relative difference to the check run (null: not checked).
    pub error_estimate: Option<f64>,
}

/// The convergence verdicts of a study's points, aggregated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct NumericsSummary {
    /// Every point was checked and converged.
    pub converged: bool,
    pub points: usize,
    /// Points not shown to be converged (not converged, or not checked).
    pub not_converged: usize,
    /// Speeds of those points (of the first sweep they occur in) [mph].
    pub not_converged_speeds_mph: Vec<f64>,
    /// Largest error estimate over the points (null: none checked).
    pub max_error_estimate: Option<f64>,
}

impl NumericsSummary {
    /// Aggregate the verdicts of `points`.
    pub fn of<'a>(points: impl IntoIterator<Item = &'a SweepPoint>) -> Self {
        let mut s = NumericsSummary {
            converged: true,
            points: 0,
            not_converged: 0,
            not_converged_speeds_mph: Vec::new(),
            max_error_estimate: None,
        };
        for p in points {
            s.points += 1;
            if !p.numerics.converged {
                s.converged = false;
                s.not_converged += 1;
                if !s.not_converged_speeds_mph.contains(&p.speed_mph) {
                    s.not_converged_speeds_mph.push(p.speed_mph);
                }
            }
            if let Some(e) = p.numerics.error_estimate {
                s.max_error_estimate = Some(s.max_error_estimate.map_or(e, |m: f64| m.max(e)));
            }
        }
        s.not_converged_speeds_mph.sort_by(f64::total_cmp);
        s
    }

    /// Fold in the verdicts of `points` (another sweep of the same study).
    pub fn add<'a>(&mut self, points: impl IntoIterator<Item = &'a SweepPoint>) {
        let o = Self::of(points);
        self.converged &= o.converged;
        self.points += o.points;
        self.not_converged += o.not_converged;
        for v in o.not_converged_speeds_mph {
            if !self.not_converged_speeds_mph.contains(&v) {
                self.not_converged_speeds_mph.push(v);
            }
        }
        self.not_converged_speeds_mph.sort_by(f64::total_cmp);
        self.max_error_estimate = match (self.max_error_estimate, o.max_error_estimate) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
}

impl SweepPoint {
    fn from_run(r: &SimulateResult) -> Self {
        let m = &r.measures;
        SweepPoint {
            speed_mph: r.speed_mph,
            omega_rad_s: r.omega_rad_s,
            max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
            max_abs_rock_angle_rad: m.max_abs_rock_angle_rad,
            peak_to_peak_rock_angle_deg: m.peak_to_peak_rock_angle_deg,
            max_side_bearing_force_lbf: m.max_side_bearing_force_lbf,
            max_centre_plate_force_lbf: m.max_centre_plate_force_lbf,
            min_wheel_load_fraction: m.min_wheel_load_fraction,
            wheel_lift: m.wheel_lift,
            criteria_pass: r.criteria.pass,
            amplitude_rad: None,
            phase_lag_rad: None,
            simulated_s: None,
            settled: None,
            numerics: PointNumerics {
                converged: r.numerics.converged,
                error_estimate: r.numerics.error_estimate,
            },
        }
    }
}

/// The highest point of a sweep curve.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Peak {
    #[serde(deserialize_with = "crate::study::nonfinite::nan")]
    pub speed_mph: f64,
    #[serde(deserialize_with = "crate::study::nonfinite::nan")]
    pub omega_rad_s: f64,
    pub max_abs_rock_angle_deg: f64,
    pub max_abs_rock_angle_rad: f64,
}

/// Steady-state branches.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Branches {
    pub up: Vec<SweepPoint>,
    pub down: Vec<SweepPoint>,
}

/// An amplitude discontinuity between neighbouring speeds of a branch.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Jump {
    pub branch: String,
    pub from_speed_mph: f64,
    pub to_speed_mph: f64,
    pub from_omega_rad_s: f64,
    pub to_omega_rad_s: f64,
    pub from_deg: f64,
    pub to_deg: f64,
}

/// Result of `kind: "sweep"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SweepResult {
    pub model: ModelKind,
    pub mode: SweepMode,
    pub points: Vec<SweepPoint>,
    pub peak: Peak,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub branches: Option<Branches>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub jumps: Vec<Jump>,
    /// Speed range where the up and down branches differ by more than the jump threshold.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hysteresis_mph: Option<[f64; 2]>,
    /// Convergence verdicts of every point (both branches of a steady-state sweep).
    pub numerics: NumericsSummary,
    /// Where the criteria fail: one entry per failing criterion and point, in speed
    /// order per branch (empty when every point passes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub violations: Vec<Violation>,
}

/// A criterion that fails at one speed of a sweep.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Violation {
    /// `roll_peak_to_peak` (settled p-p roll above its maximum) or `wheel_load` (settled
    /// minimum wheel load below its fraction of static).
    pub criterion: String,
    /// `up` / `down` of a steady-state sweep; absent for a transient one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub branch: Option<String>,
    pub speed_mph: f64,
    pub value: f64,
    pub limit: f64,
}

/// The criteria failures of one branch's points.
pub fn violations(
    points: &[SweepPoint],
    criteria: &CriteriaSpec,
    branch: Option<&'static str>,
) -> Vec<Violation> {
    let mut out = Vec::new();
    for p in points {
        if p.peak_to_peak_rock_angle_deg > criteria.max_roll_peak_to_peak_deg {
            out.push(Violation {
                criterion: "roll_peak_to_peak".to_string(),
                branch: branch.map(str::to_string),
                speed_mph: p.speed_mph,
                value: p.peak_to_peak_rock_angle_deg,
                limit: criteria.max_roll_peak_to_peak_deg,
            });
        }
        if p.min_wheel_load_fraction < criteria.min_wheel_load_fraction {
            out.push(Violation {
                criterion: "wheel_load".to_string(),
                branch: branch.map(str::to_string),
                speed_mph: p.speed_mph,
                value: p.min_wheel_load_fraction,
                limit: criteria.min_wheel_load_fraction,
            });
        }
    }
    out
}

/// Peak of a curve (the first maximum).
pub fn peak(points: &[SweepPoint]) -> Peak {
    let best = points.iter().fold(None::<&SweepPoint>, |b, p| match b {
        Some(b) if b.max_abs_rock_angle_rad >= p.max_abs_rock_angle_rad => Some(b),
        _ => Some(p),
    });
    match best {
        Some(p) => Peak {
            speed_mph: p.speed_mph,
            omega_rad_s: p.omega_rad_s,
            max_abs_rock_angle_deg: p.max_abs_rock_angle_deg,
            max_abs_rock_angle_rad: p.max_abs_rock_angle_rad,
        },
        None => Peak {
            speed_mph: f64::NAN,
            omega_rad_s: f64::NAN,
            max_abs_rock_angle_deg: 0.0,
            max_abs_rock_angle_rad: 0.0,
        },
    }
}

/// One transient point: the run at `speed_mph` from the spec's start state.
pub(crate) fn point(
    spec: &SweepSpec,
    speed_mph: f64,
    cancel: &AtomicBool,
) -> Result<SweepPoint, StudyError> {
    Ok(SweepPoint::from_run(&simulate::run(
        &spec.run_spec(speed_mph),
        cancel,
    )?))
}

/// Run a sweep in process.
pub fn run(spec: &SweepSpec, ctx: &RunContext) -> Result<SweepResult, StudyError> {
    match spec.mode {
        SweepMode::Transient => fanout::in_one_piece(spec, ctx, transient),
        SweepMode::SteadyState => steady_state(spec, ctx),
    }
}

/// Driver of a transient sweep: one batch, a point task per speed (each from rest).
pub(crate) fn transient(spec: &SweepSpec, b: &Batches) -> Result<SweepResult, StudyError> {
    let n = spec.speeds_mph.len();
    let points = fanout::one_sweep(b.run(fanout::sweep_tasks(&Variant::Base, n).collect())?, n)?;
    Ok(SweepResult {
        model: spec.model,
        mode: spec.mode,
        peak: peak(&points),
        numerics: NumericsSummary::of(&points),
        violations: violations(&points, &spec.criteria, None),
        points,
        branches: None,
        jumps: vec![],
        hysteresis_mph: None,
    })
}

/// A steady-state sweep, in one piece: continuation up, then down the speed range.
pub(crate) fn steady_state(spec: &SweepSpec, ctx: &RunContext) -> Result<SweepResult, StudyError> {
    let counter = Counter::new(ctx, spec.total_simulations());
    let speeds = spec.speeds_mph.speeds();
    let (up, state) = continuation(spec, &speeds, None, ctx, &counter)?;
    let down_speeds: Vec<f64> = speeds.iter().rev().copied().collect();
    let (mut down, _) = continuation(spec, &down_speeds, state, ctx, &counter)?;
    down.reverse();
    let mut jumps = detect_jumps("up", &up, &spec.steady);
    let mut down_jumps = detect_jumps("down", &down, &spec.steady);
    for j in &mut down_jumps {
        // Report down-branch jumps in the direction of travel (decreasing speed).
        std::mem::swap(&mut j.from_speed_mph, &mut j.to_speed_mph);
        std::mem::swap(&mut j.from_omega_rad_s, &mut j.to_omega_rad_s);
        std::mem::swap(&mut j.from_deg, &mut j.to_deg);
    }
    jumps.extend(down_jumps);
    let hysteresis_mph = hysteresis(&up, &down, &spec.steady);
    let result = SweepResult {
        model: spec.model,
        mode: spec.mode,
        peak: peak(
            up.iter()
                .chain(down.iter())
                .cloned()
                .collect::<Vec<_>>()
                .as_slice(),
        ),
        numerics: NumericsSummary::of(up.iter().chain(down.iter())),
        violations: {
            let mut v = violations(&up, &spec.criteria, Some("up"));
            v.extend(violations(&down, &spec.criteria, Some("down")));
            v
        },
        points: up.clone(),
        branches: Some(Branches { up, down }),
        jumps,
        hysteresis_mph,
    };
    counter.finish();
    Ok(result)
}

/// One branch of a continuation: each speed starts from the previous speed's final state
/// and runs in blocks of whole input cycles until the block amplitude settles.
fn continuation(
    spec: &SweepSpec,
    speeds: &[f64],
    mut state: Option<ModelState>,
    ctx: &RunContext,
    counter: &Counter,
) -> Result<(Vec<SweepPoint>, Option<ModelState>), StudyError> {
    let opts = &spec.steady;
    let mut points = Vec::with_capacity(speeds.len());
    for &v in speeds {
        ctx.check()?;
        let period = 2.0 * std::f64::consts::PI / spec.track.omega(v);
        let block = period * opts.block_cycles as f64;
        let mut run_spec = spec.run_spec(v);
        run_spec.duration_s = block;
        // Each block continues the previous one: the block test decides what is settled,
        // and only the final block is checked for convergence.
        run_spec.criteria.settle_s = 0.0;
        let verify = run_spec.solver.verify;
        run_spec.solver.verify = false;
        let mut simulated = 0.0;
        let mut last_amp: Option<f64> = None;
        let mut settled = false;
        let mut last: Option<(SimulateResult, Option<ModelState>)> = None;
        while simulated < opts.max_duration_s {
            let block_start = state.clone();
            let r = simulate::run_from(&run_spec, state.as_ref(), ctx.cancel)?;
            simulated += block;
            state = r.final_state.clone();
            let amp = r.measures.max_abs_rock_angle_rad;
            if simulated >= opts.min_duration_s {
                if let Some(a) = last_amp {
                    if (amp - a).abs() <= opts.tolerance * a.max(1e-6) {
                        settled = true;
                        last = Some((r, block_start));
                        break;
                    }
                }
            }
            last_amp = Some(amp);
            last = Some((r, block_start));
        }
        let (mut r, block_start) =
            last.ok_or_else(|| StudyError::Internal("empty continuation block".into()))?;
        if verify {
            run_spec.solver.verify = true;
            simulate::verify(&run_spec, block_start.as_ref(), &mut r, ctx.cancel)?;
        }
        let mut p = SweepPoint::from_run(&r);
        if let Some(ss) = &r.steady_state {
            p.amplitude_rad = Some(ss.amplitude_rad);
            p.phase_lag_rad = Some(ss.phase_lag_rad);
        }
        p.simulated_s = Some(simulated);
        p.settled = Some(settled);
        points.push(p);
        counter.tick(1);
    }
    Ok((points, state))
}

fn is_jump(a: f64, b: f64, opts: &SteadyOptions) -> bool {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    hi - lo > opts.jump_min_deg && hi > opts.jump_ratio * lo.max(1e-9)
}

/// Jumps along a branch ordered by increasing speed.
pub fn detect_jumps(
    branch: &'static str,
    points: &[SweepPoint],
    opts: &SteadyOptions,
) -> Vec<Jump> {
    points
        .windows(2)
        .filter(|w| {
            is_jump(
                w[0].max_abs_rock_angle_deg,
                w[1].max_abs_rock_angle_deg,
                opts,
            )
        })
        .map(|w| Jump {
            branch: branch.to_string(),
            from_speed_mph: w[0].speed_mph,
            to_speed_mph: w[1].speed_mph,
            from_omega_rad_s: w[0].omega_rad_s,
            to_omega_rad_s: w[1].omega_rad_s,
            from_deg: w[0].max_abs_rock_angle_deg,
            to_deg: w[1].max_abs_rock_angle_deg,
        })
        .collect()
}

fn hysteresis(up: &[SweepPoint], down: &[SweepPoint], opts: &SteadyOptions) -> Option<[f64; 2]> {
    let differing: Vec<f64> = up
        .iter()
        .zip(down)
        .filter(|(u, d)| is_jump(u.max_abs_rock_angle_deg, d.max_abs_rock_angle_deg, opts))
        .map(|(u, _)| u.speed_mph)
        .collect();
    match (differing.first(), differing.last()) {
        (Some(a), Some(b)) => Some([*a, *b]),
        _ => None,
    }
}

impl Study for SweepSpec {
    const KIND: &'static str = "sweep";
    type Output = SweepResult;

    fn validate(&self, v: &mut Validator) {
        SweepSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        SweepSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "speeds_mph"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn whole(&self, ctx: &RunContext) -> Result<SweepResult, StudyError> {
        run(self, ctx)
    }

    /// A transient sweep's speeds are independent runs; a steady-state sweep is one
    /// continuation (each speed starts from the last).
    fn fans_out(&self) -> bool {
        self.mode == SweepMode::Transient
    }

    fn drive(&self, b: &Batches) -> Result<SweepResult, StudyError> {
        transient(self, b)
    }

    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        (self.mode == SweepMode::Transient && *variant == Variant::Base).then(|| self.clone())
    }

    /// One row per speed; a steady-state sweep gives both branches, told apart by the
    /// first column `branch` (the worst case is often on the down branch).
    fn table(&self, result: &SweepResult) -> Option<String> {
        use crate::study::csv;
        match &result.branches {
            Some(b) => {
                let mut rows = csv::typed_labelled(&b.up, "branch", "up")?;
                rows.extend(csv::typed_labelled(&b.down, "branch", "down")?);
                Some(csv::rows_to_csv(&rows))
            }
            None => csv::typed_rows(&result.points),
        }
    }

    fn plots(&self) -> Vec<&'static str> {
        match self.mode {
            SweepMode::SteadyState => vec!["sweep", "branches", "wheel_load"],
            SweepMode::Transient => vec!["sweep", "wheel_load"],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_range_has_35_speeds() {
        assert_eq!(SpeedRange::default().len(), 35);
    }

    #[test]
    fn an_inverted_range_is_rejected() {
        let mut v = Validator::new();
        SpeedRange {
            from: 20.0,
            to: 10.0,
            step: 1.0,
        }
        .validate(&mut v);
        assert_eq!(v.into_errors()[0].field, "to");
    }
}
