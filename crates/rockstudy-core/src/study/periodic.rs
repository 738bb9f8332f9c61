//! `kind: "periodic_response"`: the periodic response curve over speed by shooting and
//! pseudo-arclength continuation, with Floquet stability and located bifurcations
//! (issue 15; the core is `crate::periodic`, the method docs/MODEL.md §13).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::periodic::{
    self, BasinBoundary, Bifurcation, ContinuationOptions, Direction, McmAt, ModelAt, Orbit,
    PeriodicModel, ScmAt, ShootingOptions,
};
use crate::spec::ModelKind;
use crate::study::{RunContext, Study};
use crate::track::TrackSpec;

/// Speeds of the curve [mph]: it starts from the settled response at `from` and ends once
/// past `to` (or back below `from`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CurveSpeeds {
    pub from: f64,
    pub to: f64,
}

impl Default for CurveSpeeds {
    fn default() -> Self {
        Self {
            from: 8.0,
            to: 25.0,
        }
    }
}

/// Shooting options (`shooting` in the spec).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ShootingSpec {
    /// RK4 step [s]; default the model's (SCM 1 ms, MCM 5 ms), rounded down to fill kT
    /// exactly.
    pub step_s: Option<f64>,
    /// Subharmonic order k: orbits of period kT.
    pub period_multiple: u32,
    /// Newton tolerance on the weighted shooting residual [in] (angles × 40 in, rates / ω).
    pub tolerance_in: f64,
    pub max_iterations: u32,
    /// Forward-difference increment of the monodromy [in, weighted as the residual].
    pub fd_step_in: f64,
}

impl Default for ShootingSpec {
    fn default() -> Self {
        let d = ShootingOptions::default();
        Self {
            step_s: None,
            period_multiple: d.period_multiple,
            tolerance_in: d.tol_in,
            max_iterations: d.max_iter,
            fd_step_in: d.fd_step_in,
        }
    }
}

/// Continuation options (`continuation` in the spec).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ContinuationSpec {
    /// Arclength steps in weighted inches ⊕ mph: first, smallest, largest.
    pub initial_step: f64,
    pub min_step: f64,
    pub max_step: f64,
    pub max_points: u32,
    /// Corrector iterations before a step is cut.
    pub max_corrector_iterations: u32,
    /// Folds, period doublings and Neimark–Sacker points are located until the speeds of
    /// the bracket lie within this of the estimate [mph].
    pub locate_tolerance_mph: f64,
    /// Forcing periods of the settling run at `speeds_mph.from`.
    pub start_periods: u32,
    /// "arclength" (pseudo-arclength through the folds) or "stable_branches" (the stable
    /// responses up from `from` and down from `to` by natural-parameter steps of
    /// `step_mph`, each branch's end bisected to `locate_tolerance_mph`, the severe branch
    /// and the branches past their ends; docs/MODEL.md §13). Default (null) the model's:
    /// "stable_branches" for the SCM (the arclength curve stops near 12 mph on its rough
    /// map), "arclength" for the MCM ("stable_branches" is the SCM's only).
    pub method: Option<CurveMethod>,
    /// Speed step of "stable_branches" [mph].
    pub step_mph: f64,
    /// With "stable_branches": also find the unstable middle branch and the basin boundary
    /// by edge tracking (about 80 % of the curve's one-period runs on the baseline);
    /// `false` gives the stable branches, their folds and `worst_stable` only.
    pub middle_branch: bool,
}

/// How the curve is traced (`continuation.method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CurveMethod {
    Arclength,
    StableBranches,
}

impl Default for ContinuationSpec {
    fn default() -> Self {
        let d = ContinuationOptions::default();
        Self {
            initial_step: d.initial_step,
            min_step: d.min_step,
            max_step: d.max_step,
            max_points: d.max_points as u32,
            max_corrector_iterations: d.max_corrector,
            locate_tolerance_mph: d.locate_tol_mph,
            start_periods: d.start_periods,
            method: None,
            step_mph: 0.5,
            middle_branch: d.middle_branch,
        }
    }
}

/// `kind: "periodic_response"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PeriodicSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default)]
    pub speeds_mph: CurveSpeeds,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track: TrackSpec,
    #[serde(default)]
    pub shooting: ShootingSpec,
    #[serde(default)]
    pub continuation: ContinuationSpec,
}

fn scm() -> ModelKind {
    ModelKind::Scm
}

fn count(v: &mut Validator, field: &str, n: u32, lo: u32, hi: u32) {
    if !(lo..=hi).contains(&n) {
        v.error(field, format!("must be between {lo} and {hi}, got {n}"));
    }
}

impl PeriodicSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.nested("speeds_mph", |v| {
            v.range("from", self.speeds_mph.from, 0.5, 150.0);
            v.range("to", self.speeds_mph.to, 0.5, 150.0);
            if self.speeds_mph.to <= self.speeds_mph.from {
                v.error(
                    "to",
                    format!(
                        "must be > from ({}), got {}",
                        self.speeds_mph.from, self.speeds_mph.to
                    ),
                );
            }
        });
        v.nested("vehicle", |v| self.vehicle.validate(v));
        v.nested("track", |v| self.track.validate(v));
        v.nested("shooting", |v| {
            let s = &self.shooting;
            if let Some(h) = s.step_s {
                v.range("step_s", h, 1e-5, 0.005);
            }
            count(v, "period_multiple", s.period_multiple, 1, 8);
            v.range("tolerance_in", s.tolerance_in, 1e-11, 1e-3);
            count(v, "max_iterations", s.max_iterations, 1, 100);
            v.range("fd_step_in", s.fd_step_in, 1e-10, 1e-4);
        });
        v.nested("continuation", |v| {
            let c = &self.continuation;
            v.range("initial_step", c.initial_step, 1e-4, 5.0);
            v.range("min_step", c.min_step, 1e-6, 1.0);
            v.range("max_step", c.max_step, 1e-3, 5.0);
            if c.min_step > c.max_step {
                v.error("min_step", "must be <= max_step");
            }
            count(v, "max_points", c.max_points, 2, 5000);
            count(
                v,
                "max_corrector_iterations",
                c.max_corrector_iterations,
                2,
                50,
            );
            v.range("locate_tolerance_mph", c.locate_tolerance_mph, 1e-4, 1.0);
            count(v, "start_periods", c.start_periods, 0, 1000);
            v.range("step_mph", c.step_mph, 0.01, 5.0);
            if self.model == ModelKind::Mcm && c.method == Some(CurveMethod::StableBranches) {
                v.error(
                    "method",
                    "\"stable_branches\" supports the scm only: its middle branch is found by \
                     edge tracking between section states that for the mcm may lie in \
                     different configurations; use \"arclength\" (docs/MODEL.md §13)",
                );
            }
        });
    }

    /// The unit of progress: curve points. For "arclength" the bound is `max_points`; for
    /// "stable_branches" the orbits expected on the speed grid: about three per grid speed
    /// (the light, severe and down branches, where two coexist), one more with the middle
    /// branch (the progress stays below it until the curve is done).
    pub fn total_simulations(&self) -> u64 {
        if self.method() == CurveMethod::StableBranches {
            let c = &self.continuation;
            let span = (self.speeds_mph.to - self.speeds_mph.from).max(0.0);
            let grid = (span / c.step_mph.max(1e-3) + 1e-9).floor() as u64 + 1;
            let per_speed = if c.middle_branch { 4 } else { 3 };
            return (per_speed * grid).max(2);
        }
        self.continuation.max_points as u64
    }

    /// The curve method: the spec's, else the model's default.
    pub fn method(&self) -> CurveMethod {
        self.continuation.method.unwrap_or(match self.model {
            ModelKind::Scm => CurveMethod::StableBranches,
            ModelKind::Mcm => CurveMethod::Arclength,
        })
    }

    pub fn shooting_options(&self) -> ShootingOptions {
        ShootingOptions {
            step_s: self.shooting.step_s.unwrap_or(match self.model {
                ModelKind::Scm => 1e-3,
                ModelKind::Mcm => crate::mcm::DEFAULT_STEP_S,
            }),
            period_multiple: self.shooting.period_multiple,
            tol_in: self.shooting.tolerance_in,
            max_iter: self.shooting.max_iterations,
            fd_step_in: self.shooting.fd_step_in,
        }
    }

    pub fn continuation_options(&self) -> ContinuationOptions {
        let c = &self.continuation;
        ContinuationOptions {
            from: self.speeds_mph.from,
            to: self.speeds_mph.to,
            initial_step: c.initial_step,
            min_step: c.min_step,
            max_step: c.max_step.max(c.min_step),
            max_points: c.max_points as usize,
            max_corrector: c.max_corrector_iterations,
            locate_tol_mph: c.locate_tolerance_mph,
            start_periods: c.start_periods,
            middle_branch: c.middle_branch,
            ..ContinuationOptions::default()
        }
    }
}

/// One periodic orbit of the curve.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ResponsePoint {
    pub speed_mph: f64,
    pub omega_rad_s: f64,
    /// Amplitude of the θ_c fundamental (at the forcing frequency) [deg].
    pub amplitude_deg: f64,
    pub max_abs_rock_angle_deg: f64,
    pub peak_to_peak_rock_angle_deg: f64,
    pub min_wheel_load_fraction: f64,
    pub stable: bool,
    pub max_abs_multiplier: f64,
    /// The four largest Floquet multipliers [re, im].
    pub multipliers: Vec<[f64; 2]>,
    /// Zero multipliers: directions stuck friction removes at the section.
    pub constrained_directions: usize,
    /// Time per configuration over the orbit (the contact set's nearest) [s].
    pub configuration_time_s: BTreeMap<String, f64>,
    /// Arclength along the curve (weighted inches ⊕ mph).
    pub arclength: f64,
    /// Weighted shooting residual [in].
    pub residual_in: f64,
    /// The Jacobian here straddles a kink of the map (a change of the stick–slip sequence
    /// within the finite-difference increments): `stable` is the previous point's, the
    /// multipliers are not trusted.
    pub at_kink: bool,
}

/// A run of points of equal stability.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ResponseBranch {
    pub stable: bool,
    /// Friction-locked orbits (every friction element stuck through the period: one of a
    /// family, found by shooting at speeds in 0.5-mph steps, not continued).
    pub friction_locked: bool,
    /// "curve" (arclength), or with `method: "stable_branches"` "up" / "down" (the stable
    /// branches from `from` and `to`), "severe" (the branch past the up fold, followed both
    /// ways) and "middle" (the unstable saddles between, by edge tracking).
    pub direction: Direction,
    pub points: Vec<ResponsePoint>,
}

/// The largest stable response in the range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WorstStable {
    pub speed_mph: f64,
    pub amplitude_deg: f64,
    pub max_abs_rock_angle_deg: f64,
}

/// Result of `kind: "periodic_response"`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PeriodicResult {
    pub model: ModelKind,
    pub period_multiple: u32,
    pub branches: Vec<ResponseBranch>,
    pub bifurcations: Vec<Bifurcation>,
    /// Largest max |θ_c| over the stable orbits with from ≤ v ≤ to (null: none stable).
    pub worst_stable: Option<WorstStable>,
    pub points: usize,
    /// Why the continuation ended, and whether the curve got past `speeds_mph.to` (if not,
    /// `worst_stable` and `bifurcations` cover only the speeds it reached).
    pub stop: String,
    pub reached_to: bool,
    /// One-period runs made (finite-difference columns included).
    pub flow_runs: u64,
    /// Multiplier sign changes set aside as kinks of the map (a change of the stick–slip
    /// sequence between the finite-difference increments), not reported as bifurcations.
    pub kinks_skipped: usize,
    /// Per speed of the middle branch: where the basin boundary crosses the segment from
    /// the light orbit's section state to the severe one's — how far a disturbance must
    /// push the car before it jumps (`method: "stable_branches"`; empty otherwise).
    #[serde(default)]
    pub basin_boundary: Vec<BasinBoundary>,
    /// Speeds where the middle branch's saddle was found by edge tracking (elsewhere by
    /// Newton from the neighbouring speed's saddle).
    #[serde(default)]
    pub edge_tracked_mph: Vec<f64>,
}

fn point_of(o: &Orbit<impl Copy>, s: f64, at_kink: bool, track: &TrackSpec) -> ResponsePoint {
    let m = &o.measures;
    let configuration_time_s = m
        .configuration_time
        .iter()
        .enumerate()
        .filter(|(_, t)| **t > 0.0)
        .map(|(i, t)| (crate::config::label(i).to_string(), *t))
        .collect();
    ResponsePoint {
        speed_mph: o.speed_mph,
        omega_rad_s: track.omega(o.speed_mph),
        amplitude_deg: m.amplitude_deg,
        max_abs_rock_angle_deg: m.max_abs_rock_angle_deg,
        peak_to_peak_rock_angle_deg: m.peak_to_peak_rock_angle_deg,
        min_wheel_load_fraction: m.min_wheel_load_fraction,
        stable: o.floquet.stable,
        max_abs_multiplier: o.floquet.max_abs_multiplier,
        multipliers: o.floquet.multipliers.iter().take(4).copied().collect(),
        constrained_directions: o.floquet.constrained_directions,
        configuration_time_s,
        arclength: s,
        residual_in: o.residual_in,
        at_kink,
    }
}

/// The largest stable response with from ≤ v ≤ to.
fn worst_of(branches: &[ResponseBranch], from: f64, to: f64) -> Option<WorstStable> {
    branches
        .iter()
        .filter(|b| b.stable)
        .flat_map(|b| b.points.iter())
        .filter(|p| p.speed_mph >= from - 1e-9 && p.speed_mph <= to + 1e-9)
        .max_by(|a, b| {
            a.max_abs_rock_angle_deg
                .total_cmp(&b.max_abs_rock_angle_deg)
        })
        .map(|p| WorstStable {
            speed_mph: p.speed_mph,
            amplitude_deg: p.amplitude_deg,
            max_abs_rock_angle_deg: p.max_abs_rock_angle_deg,
        })
}

/// Run the study in process.
pub fn run(spec: &PeriodicSpec, ctx: &RunContext) -> Result<PeriodicResult, StudyError> {
    let (vehicle, track) = (spec.vehicle.clone(), spec.track.clone());
    match spec.model {
        ModelKind::Scm => run_with(spec, &ScmAt { vehicle, track }, ctx),
        ModelKind::Mcm => run_with(spec, &McmAt { vehicle, track }, ctx),
    }
}

/// The study with the model `at` builds.
fn run_with<M: PeriodicModel>(
    spec: &PeriodicSpec,
    at: &dyn ModelAt<M>,
    ctx: &RunContext,
) -> Result<PeriodicResult, StudyError> {
    let total = spec.total_simulations();
    (ctx.progress)(0, total);
    let progress = |n: usize| (ctx.progress)((n as u64).min(total), total);
    if spec.method() == CurveMethod::StableBranches {
        return run_stable(spec, at, ctx);
    }
    let curve = periodic::continue_curve(
        at,
        &spec.shooting_options(),
        &spec.continuation_options(),
        &progress,
        ctx.cancel,
    )?;
    let mut branches: Vec<ResponseBranch> = Vec::new();
    if !curve.locked.is_empty() {
        branches.push(ResponseBranch {
            stable: true,
            friction_locked: true,
            direction: Direction::Curve,
            points: curve
                .locked
                .iter()
                .map(|o| point_of(o, 0.0, false, &spec.track))
                .collect(),
        });
    }
    let first_curve = branches.len();
    for p in &curve.points {
        let rp = point_of(&p.orbit, p.s, p.at_kink, &spec.track);
        let open = branches.len() > first_curve;
        match branches.last_mut() {
            Some(b) if open && b.stable == rp.stable => b.points.push(rp),
            _ => branches.push(ResponseBranch {
                stable: rp.stable,
                friction_locked: false,
                direction: Direction::Curve,
                points: vec![rp],
            }),
        }
    }
    let (from, to) = (spec.speeds_mph.from, spec.speeds_mph.to);
    let worst_stable = worst_of(&branches, from, to);
    (ctx.progress)(total, total);
    Ok(PeriodicResult {
        model: spec.model,
        period_multiple: spec.shooting.period_multiple,
        points: curve.points.len(),
        branches,
        bifurcations: curve.bifurcations,
        worst_stable,
        reached_to: curve.stop.starts_with("passed to"),
        stop: curve.stop,
        flow_runs: curve.flow_runs,
        kinks_skipped: curve.kinks,
        basin_boundary: Vec::new(),
        edge_tracked_mph: Vec::new(),
    })
}

/// `method: "stable_branches"`: the up and down stable branches and the jumps that end
/// them (docs/MODEL.md §13).
fn run_stable<M: PeriodicModel>(
    spec: &PeriodicSpec,
    at: &dyn ModelAt<M>,
    ctx: &RunContext,
) -> Result<PeriodicResult, StudyError> {
    let total = spec.total_simulations();
    let progress = |n: usize| (ctx.progress)((n as u64).min(total - 1), total);
    let c = periodic::stable_branches(
        at,
        &spec.shooting_options(),
        &spec.continuation_options(),
        spec.continuation.step_mph,
        &progress,
        ctx.cancel,
    )?;
    let mut branches = Vec::new();
    let middle = c.middle.as_ref().map(|m| periodic::StableBranch {
        direction: Direction::Middle,
        at_kink: vec![false; m.orbits.len()],
        orbits: m.orbits.clone(),
    });
    let all: Vec<&periodic::StableBranch<_>> = [Some(&c.up), Some(&c.down)]
        .into_iter()
        .flatten()
        .chain(c.severe.as_ref())
        .chain(c.jumps.iter())
        .chain(middle.as_ref())
        .collect();
    for b in &all {
        // Runs of equal stability, each a branch; friction-locked orbits apart.
        let first = branches.len();
        for (o, &kink) in b.orbits.iter().zip(&b.at_kink) {
            let rp = point_of(o, 0.0, kink, &spec.track);
            let locked = o.floquet.neutral_directions > 0;
            let open = branches.len() > first;
            match branches.last_mut() {
                Some(ResponseBranch {
                    stable,
                    friction_locked,
                    points,
                    ..
                }) if open && *stable == rp.stable && *friction_locked == locked => points.push(rp),
                _ => branches.push(ResponseBranch {
                    stable: rp.stable,
                    friction_locked: locked,
                    points: vec![rp],
                    direction: b.direction,
                }),
            }
        }
    }
    let (from, to) = (spec.speeds_mph.from, spec.speeds_mph.to);
    let worst_stable = worst_of(&branches, from, to);
    let points = all.iter().map(|b| b.orbits.len()).sum();
    // The up branch reaches `to` or ends in a jump; the down branch likewise `from`.
    let up_end = c.up.orbits.last().map_or(from, |o| o.speed_mph);
    let down_end = c.down.orbits.last().map_or(to, |o| o.speed_mph);
    let mut stop = format!(
        "stable branches: up from {from} to {up_end:.3} mph, down from {to} to \
         {down_end:.3} mph"
    );
    if let Some(s) = &c.severe {
        let (a, b) = (
            s.orbits.first().map_or(0.0, |o| o.speed_mph),
            s.orbits.last().map_or(0.0, |o| o.speed_mph),
        );
        stop.push_str(&format!("; severe {a:.3}–{b:.3} mph"));
    }
    for j in &c.jumps {
        let (a, b) = (
            j.orbits.first().map_or(0.0, |o| o.speed_mph),
            j.orbits.last().map_or(0.0, |o| o.speed_mph),
        );
        let name = match j.direction {
            Direction::Jump => "jump branch",
            _ => "continued",
        };
        stop.push_str(&format!("; {name} {a:.3}–{b:.3} mph"));
    }
    if let Some(m) = &c.middle {
        let (a, b) = (
            m.orbits.first().map_or(0.0, |o| o.speed_mph),
            m.orbits.last().map_or(0.0, |o| o.speed_mph),
        );
        stop.push_str(&format!("; unstable middle {a:.3}–{b:.3} mph"));
    }
    (ctx.progress)(total, total);
    Ok(PeriodicResult {
        model: spec.model,
        period_multiple: spec.shooting.period_multiple,
        points,
        branches,
        bifurcations: c.folds,
        worst_stable,
        reached_to: true,
        stop,
        flow_runs: c.flow_runs,
        kinks_skipped: all
            .iter()
            .flat_map(|b| b.at_kink.iter())
            .filter(|k| **k)
            .count(),
        basin_boundary: c
            .middle
            .as_ref()
            .map(|m| m.boundary.clone())
            .unwrap_or_default(),
        edge_tracked_mph: c
            .middle
            .as_ref()
            .map(|m| m.edge_tracked.clone())
            .unwrap_or_default(),
    })
}

impl Study for PeriodicSpec {
    const KIND: &'static str = "periodic_response";
    type Output = PeriodicResult;

    fn validate(&self, v: &mut Validator) {
        PeriodicSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        PeriodicSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "continuation.max_points"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn whole(&self, ctx: &RunContext) -> Result<PeriodicResult, StudyError> {
        run(self, ctx)
    }

    /// One row per orbit of every branch, the branch's index and stability first.
    fn table(&self, result: &PeriodicResult) -> Option<String> {
        let mut rows = Vec::new();
        for (i, b) in result.branches.iter().enumerate() {
            let label = if b.stable {
                format!("{i}-stable")
            } else {
                format!("{i}-unstable")
            };
            rows.extend(crate::study::csv::typed_labelled(
                &b.points, "branch", &label,
            )?);
        }
        Some(crate::study::csv::rows_to_csv(&rows))
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["response_curve"]
    }

    /// A curve that did not reach `to` covers part of the range only: its worst stable
    /// response and its bifurcations may miss the design's worst case.
    fn warnings(&self, result: &PeriodicResult) -> Vec<String> {
        if result.reached_to {
            return Vec::new();
        }
        let stop = &result.stop;
        let mut w = format!(
            "the continuation stopped before speeds_mph.to ({stop}): worst_stable and \
             bifurcations cover only the speeds it reached"
        );
        if self.method() == CurveMethod::Arclength {
            w.push_str(
                "; continuation.method \"stable_branches\" follows every stable branch over \
                 the whole range (docs/MODEL.md §13)",
            );
        }
        vec![w]
    }
}
