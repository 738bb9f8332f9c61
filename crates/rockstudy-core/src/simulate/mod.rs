//! One time-domain run: model + vehicle + track + solver → time series and response measures.

mod convergence;
mod spec;

pub use convergence::verify;
pub use spec::SimulateSpec;

use std::sync::atomic::AtomicBool;

use serde::Serialize;

use crate::config;
use crate::error::StudyError;
use crate::integrate::{integrate, Scheme};
use crate::mcm::Mcm;
use crate::model::{Sample, VehicleModel};
use crate::scm::Scm;
use crate::spec::{
    CriteriaSpec, FrictionModel, InitialCondition, Method, ModelKind, SolverSpec, StartKind,
};
use crate::stick_slip::{FrictionLaw, Phases};

/// Time series of one run, decimated to the output step; equal-length columns, `t_s` first.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct TimeSeries {
    pub t_s: Vec<f64>,
    pub theta_c_rad: Vec<f64>,
    pub y_c_in: Vec<f64>,
    pub z_c_in: Vec<f64>,
    pub theta_t_rad: Vec<f64>,
    pub configuration: Vec<String>,
    pub l1_lbf: Vec<f64>,
    pub l2_lbf: Vec<f64>,
    pub l3_lbf: Vec<f64>,
    pub l4_lbf: Vec<f64>,
    pub l5_lbf: Vec<f64>,
    pub r_r_lbf: Vec<f64>,
    pub r_l_lbf: Vec<f64>,
    pub cross_level_in: Vec<f64>,
}

impl TimeSeries {
    fn push(&mut self, t: f64, s: &Sample) {
        self.t_s.push(t);
        self.theta_c_rad.push(s.theta_c);
        self.y_c_in.push(s.y_c);
        self.z_c_in.push(s.z_c);
        self.theta_t_rad.push(s.theta_t);
        self.configuration.push(config::label(s.config).to_string());
        self.l1_lbf.push(s.l[0]);
        self.l2_lbf.push(s.l[1]);
        self.l3_lbf.push(s.l[2]);
        self.l4_lbf.push(s.l[3]);
        self.l5_lbf.push(s.l[4]);
        self.r_r_lbf.push(s.r_r);
        self.r_l_lbf.push(s.r_l);
        self.cross_level_in.push(s.cross_level);
    }
}

/// Where and when an extreme of the response happened.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Extreme {
    /// The extreme value (deg for roll angles, fraction of static for wheel loads).
    pub value: f64,
    pub time_s: f64,
    /// Configuration label at that instant (SCM: the contact set's nearest configuration).
    pub configuration: String,
    /// Whether it fell inside the settling time (t < `criteria.settle_s`).
    pub in_settling: bool,
}

/// Extremes behind the criteria.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Extremes {
    /// Largest θ_c [deg].
    pub max_rock_angle: Extreme,
    /// Smallest θ_c [deg].
    pub min_rock_angle: Extreme,
    /// Smallest wheel load / static wheel load, either wheel.
    pub min_wheel_load: Extreme,
    /// Wheel of `min_wheel_load`: "right" or "left".
    pub min_wheel_load_wheel: String,
}

/// Pass/fail of the run criteria (docs/MODEL.md §7), on the response after the settling
/// time; the whole run's verdict is kept beside it.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Criteria {
    /// Start of the evaluated window [s] (0 = the whole run).
    pub settle_s: f64,
    pub max_roll_peak_to_peak_deg: f64,
    pub roll_peak_to_peak_deg: f64,
    pub roll_pass: bool,
    pub min_wheel_load_fraction_limit: f64,
    pub min_wheel_load_fraction: f64,
    pub wheel_load_pass: bool,
    pub pass: bool,
    /// First instant after the settling time at which the roll peak to peak (from the
    /// settling time on) exceeded the limit.
    pub roll_violation_s: Option<f64>,
    /// First instant after the settling time at which a wheel load fell below the limit.
    pub wheel_load_violation_s: Option<f64>,
    /// The verdict over the whole run, settling time included.
    pub whole_run_pass: bool,
    /// The whole run fails only because of excursions inside the settling time.
    pub excursion_only_in_settling: bool,
}

/// Amplitude and phase of the fundamental of θ_c relative to the cross level.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SteadyState {
    /// Cycles of the input the estimate is taken over (the last ones of the run).
    pub cycles: u32,
    /// Amplitude of the θ_c component at the input frequency [rad].
    pub amplitude_rad: f64,
    /// Half the peak-to-peak θ_c over those cycles [rad].
    pub half_peak_to_peak_rad: f64,
    /// Phase lag of θ_c behind the cross level's fundamental, in [0, 2π) [rad].
    pub phase_lag_rad: f64,
}

/// Summary measures of one run over a window (computed over every integration step).
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Measures {
    pub max_abs_rock_angle_rad: f64,
    pub max_abs_rock_angle_deg: f64,
    pub peak_to_peak_rock_angle_deg: f64,
    pub max_side_bearing_force_lbf: f64,
    pub max_centre_plate_force_lbf: f64,
    pub min_wheel_load_fraction: f64,
    pub wheel_lift: bool,
    pub wheel_lift_count: u32,
    pub wheel_lift_time_s: f64,
    pub gib_contact_time_s: f64,
    /// Time spent in each configuration, by label [s].
    pub configuration_time_s: std::collections::BTreeMap<String, f64>,
    /// When and where the roll and wheel-load extremes happened.
    pub extremes: Extremes,
}

/// The convergence check: a second run with a coarser solver, and how far apart they are.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ConvergenceCheck {
    /// The check run: "rk4 at twice the step" or "dopri5 at ten times the tolerances"; when
    /// that disagrees, "rk4 at half the step" or "dopri5 at a tenth of the tolerances"
    /// decides.
    pub reference: String,
    /// Relative differences of the roll measures between the two runs (floors: 0.05° for
    /// angles, 0.1° for the peak to peak).
    pub max_abs_rock_angle: f64,
    pub peak_to_peak_rock_angle: f64,
    pub steady_amplitude: Option<f64>,
    /// Difference of the minimum wheel load [fraction of static].
    pub min_wheel_load: f64,
    /// The criteria verdicts (roll and wheel load) are the same in both runs.
    pub same_verdict: bool,
    /// Steps of the check run.
    pub steps: u64,
}

/// How the run was integrated and how sure its numbers are.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Numerics {
    pub method: Method,
    pub friction: FrictionModel,
    /// RK4's step [s] (null for Dopri5).
    pub step_s: Option<f64>,
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evaluations: u64,
    pub events_located: u64,
    /// Stick–slip transitions of the exact friction law.
    pub friction_switches: u32,
    /// Largest relative difference of the roll measures (max |θ_c|, peak to peak, steady
    /// amplitude) to the check run: an estimate, from above for a convergent method, of
    /// this run's error (docs/MODEL.md §6); null when `solver.verify` is off.
    pub error_estimate: Option<f64>,
    /// `error_estimate` ≤ `convergence_tol` and the check run gives the same criteria
    /// verdict; false when not checked.
    pub converged: bool,
    pub convergence_tol: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check: Option<ConvergenceCheck>,
    /// Why the check run failed, if it did (then `converged` is false).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check_error: Option<String>,
}

/// Result of `kind: "simulate"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SimulateResult {
    pub model: ModelKind,
    pub speed_mph: f64,
    pub omega_rad_s: f64,
    pub duration_s: f64,
    /// Measures over the response after the settling time (`criteria.settle_s`).
    #[serde(flatten)]
    pub measures: Measures,
    /// The same measures over the whole run, start transient included.
    pub whole_run: Measures,
    pub steady_state: Option<SteadyState>,
    pub criteria: Criteria,
    pub numerics: Numerics,
    pub solver: SolverSpec,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_series: Option<TimeSeries>,
    /// Final state (for continuation in steady-state sweeps); not serialized.
    #[serde(skip)]
    pub final_state: Option<ModelState>,
}

/// A model's state at the end of a run, to start the next run of a continuation from.
#[derive(Debug, Clone)]
pub enum ModelState {
    Mcm {
        mode: usize,
        y: Vec<f64>,
        phases: Phases,
    },
    Scm {
        y: Vec<f64>,
        phases: Phases,
    },
}

/// Running extremes and totals over one window.
#[derive(Debug, Clone)]
struct Acc {
    from: f64,
    max_abs: f64,
    max_th: (f64, f64, usize),
    min_th: (f64, f64, usize),
    max_sb: f64,
    max_cp: f64,
    min_wheel: (f64, f64, usize, bool),
    lift_time: f64,
    lift_count: u32,
    lifted: bool,
    gib_time: f64,
    config_time: [f64; 8],
    roll_violation: Option<f64>,
    wheel_violation: Option<f64>,
}

impl Acc {
    fn new(from: f64) -> Self {
        Acc {
            from,
            max_abs: 0.0,
            max_th: (f64::NEG_INFINITY, 0.0, 0),
            min_th: (f64::INFINITY, 0.0, 0),
            max_sb: 0.0,
            max_cp: 0.0,
            min_wheel: (f64::INFINITY, 0.0, 0, true),
            lift_time: 0.0,
            lift_count: 0,
            lifted: false,
            gib_time: 0.0,
            config_time: [0.0; 8],
            roll_violation: None,
            wheel_violation: None,
        }
    }

    fn observe(
        &mut self,
        t: f64,
        dt: f64,
        s: &Sample,
        last: &Sample,
        static_load: f64,
        c: &CriteriaSpec,
    ) {
        if t < self.from {
            return;
        }
        let lifted_now = s.r_r <= 0.0 || s.r_l <= 0.0;
        if dt > 0.0 && t - dt >= self.from - 1e-12 {
            if lifted_now {
                self.lift_time += dt;
            }
            if last.gib_contact {
                self.gib_time += dt;
            }
            self.config_time[last.config.min(7)] += dt;
        }
        if lifted_now && !self.lifted {
            self.lift_count += 1;
        }
        self.lifted = lifted_now;
        self.max_abs = self.max_abs.max(s.theta_c.abs());
        if s.theta_c > self.max_th.0 {
            self.max_th = (s.theta_c, t, s.config);
        }
        if s.theta_c < self.min_th.0 {
            self.min_th = (s.theta_c, t, s.config);
        }
        self.max_sb = self.max_sb.max(s.l[2]).max(s.l[3]);
        self.max_cp = self.max_cp.max(s.l[0] + s.l[1]);
        let (w, right) = if s.r_r <= s.r_l {
            (s.r_r / static_load, true)
        } else {
            (s.r_l / static_load, false)
        };
        if w < self.min_wheel.0 {
            self.min_wheel = (w, t, s.config, right);
        }
        if self.roll_violation.is_none()
            && (self.max_th.0 - self.min_th.0).to_degrees() > c.max_roll_peak_to_peak_deg
        {
            self.roll_violation = Some(t);
        }
        if self.wheel_violation.is_none() && w < c.min_wheel_load_fraction {
            self.wheel_violation = Some(t);
        }
    }

    fn measures(&self, settle_s: f64) -> Measures {
        let extreme = |(_, t, c): (f64, f64, usize), value: f64| Extreme {
            value,
            time_s: t,
            configuration: config::label(c).to_string(),
            in_settling: t < settle_s,
        };
        let found = self.max_th.0.is_finite();
        let (max_th, min_th) = if found {
            (self.max_th, self.min_th)
        } else {
            ((0.0, self.from, 0), (0.0, self.from, 0))
        };
        let min_wheel = if self.min_wheel.0.is_finite() {
            self.min_wheel
        } else {
            (1.0, self.from, 0, true)
        };
        let mut configuration_time_s = std::collections::BTreeMap::new();
        for (i, t) in self.config_time.iter().enumerate() {
            if *t > 0.0 {
                configuration_time_s.insert(config::label(i).to_string(), *t);
            }
        }
        Measures {
            max_abs_rock_angle_rad: self.max_abs,
            max_abs_rock_angle_deg: self.max_abs.to_degrees(),
            peak_to_peak_rock_angle_deg: (max_th.0 - min_th.0).max(0.0).to_degrees(),
            max_side_bearing_force_lbf: self.max_sb,
            max_centre_plate_force_lbf: self.max_cp,
            min_wheel_load_fraction: min_wheel.0,
            wheel_lift: self.lift_count > 0,
            wheel_lift_count: self.lift_count,
            wheel_lift_time_s: self.lift_time,
            gib_contact_time_s: self.gib_time,
            configuration_time_s,
            extremes: Extremes {
                max_rock_angle: extreme(max_th, max_th.0.to_degrees()),
                min_rock_angle: extreme(min_th, min_th.0.to_degrees()),
                min_wheel_load: extreme((min_wheel.0, min_wheel.1, min_wheel.2), min_wheel.0),
                min_wheel_load_wheel: if min_wheel.3 { "right" } else { "left" }.to_string(),
            },
        }
    }
}

struct Recorder<'a> {
    output_step: f64,
    next_output: f64,
    series: Option<TimeSeries>,
    last_t: f64,
    last: Sample,
    static_load: f64,
    criteria: &'a CriteriaSpec,
    window: Acc,
    whole: Acc,
    // Steady-state window: samples of the last cycles.
    steady_start: f64,
    steady: Vec<(f64, f64, f64)>,
}

impl Recorder<'_> {
    fn observe(&mut self, t: f64, s: Sample) {
        let dt = t - self.last_t;
        let last = self.last;
        self.window
            .observe(t, dt, &s, &last, self.static_load, self.criteria);
        self.whole
            .observe(t, dt, &s, &last, self.static_load, self.criteria);
        if t >= self.steady_start {
            self.steady.push((t, s.theta_c, s.cross_level));
        }
        if let Some(series) = &mut self.series {
            while t + 1e-9 >= self.next_output {
                // Linear interpolation between the previous and this step.
                let to = self.next_output;
                let a = if dt > 0.0 {
                    ((to - self.last_t) / dt).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let lerp = |u: f64, v: f64| u + a * (v - u);
                let prev = self.last;
                let mut m = s;
                m.theta_c = lerp(prev.theta_c, s.theta_c);
                m.y_c = lerp(prev.y_c, s.y_c);
                m.z_c = lerp(prev.z_c, s.z_c);
                m.theta_t = lerp(prev.theta_t, s.theta_t);
                m.cross_level = lerp(prev.cross_level, s.cross_level);
                m.r_r = lerp(prev.r_r, s.r_r);
                m.r_l = lerp(prev.r_l, s.r_l);
                for k in 0..5 {
                    m.l[k] = lerp(prev.l[k], s.l[k]);
                }
                series.push((to * 1e9).round() / 1e9, &m);
                self.next_output += self.output_step;
            }
        }
        self.last_t = t;
        self.last = s;
    }
}

/// Fundamental components of θ_c and the cross level over the window; returns
/// (amplitude, phase lag) of θ_c relative to the cross level.
fn fundamental(window: &[(f64, f64, f64)], omega: f64) -> (f64, f64) {
    let mut a = [0.0; 4];
    for w in window.windows(2) {
        let (t0, th0, z0) = w[0];
        let (t1, th1, z1) = w[1];
        let dt = t1 - t0;
        let tm = 0.5 * (t0 + t1);
        let (s, c) = (omega * tm).sin_cos();
        let th = 0.5 * (th0 + th1);
        let z = 0.5 * (z0 + z1);
        a[0] += th * c * dt;
        a[1] += th * s * dt;
        a[2] += z * c * dt;
        a[3] += z * s * dt;
    }
    let span =
        window.last().map(|w| w.0).unwrap_or(0.0) - window.first().map(|w| w.0).unwrap_or(0.0);
    if span <= 0.0 {
        return (0.0, 0.0);
    }
    let k = 2.0 / span;
    let th = (a[0] * k, a[1] * k);
    let z = (a[2] * k, a[3] * k);
    let amp = th.0.hypot(th.1);
    // x(t) = Re[(A − iB) e^{iωt}] with A = ∫x cos, B = ∫x sin: phase = atan2(−B, A).
    let ph_th = (-th.1).atan2(th.0);
    let ph_z = (-z.1).atan2(z.0);
    let lag = (ph_z - ph_th).rem_euclid(2.0 * std::f64::consts::PI);
    (amp, lag)
}

/// Run one simulation.
pub fn run(spec: &SimulateSpec, cancel: &AtomicBool) -> Result<SimulateResult, StudyError> {
    run_from(spec, None, cancel)
}

/// Run one simulation starting from `start` (a previous run's final state) or from the
/// spec's initial condition; with `solver.verify`, check it against a coarser run.
pub fn run_from(
    spec: &SimulateSpec,
    start: Option<&ModelState>,
    cancel: &AtomicBool,
) -> Result<SimulateResult, StudyError> {
    let mut result = run_once(spec, &spec.solver, start, cancel)?;
    if spec.solver.verify {
        verify(spec, start, &mut result, cancel)?;
    }
    Ok(result)
}

fn friction_law(s: &SolverSpec) -> FrictionLaw {
    match s.friction {
        FrictionModel::Coulomb => FrictionLaw::Coulomb,
        FrictionModel::Regularized => FrictionLaw::Regularized {
            width: s.friction_width_in_s,
        },
    }
}

/// One integration with `solver` (no check).
fn run_once(
    spec: &SimulateSpec,
    solver: &SolverSpec,
    start: Option<&ModelState>,
    cancel: &AtomicBool,
) -> Result<SimulateResult, StudyError> {
    let input = spec.track.at_speed(spec.speed_mph);
    let omega = input.omega;
    let scheme = scheme_for(solver, spec.model);
    let law = friction_law(solver);
    match spec.model {
        ModelKind::Mcm => {
            let mut model = Mcm::with_law(spec.vehicle.clone(), input, law)?;
            let y0 = match start {
                Some(ModelState::Mcm { mode, y, phases }) => {
                    model = model.in_configuration(*mode).with_phases(*phases);
                    y.clone()
                }
                _ => {
                    let (m, y) = mcm_start(model, spec)?;
                    model = m;
                    y
                }
            };
            let (mut res, y) = run_model(&mut model, y0, spec, solver, omega, scheme, cancel)?;
            res.numerics.friction_switches = model.friction_switches;
            Ok(SimulateResult {
                final_state: Some(ModelState::Mcm {
                    mode: model.mode(),
                    y,
                    phases: model.phases(),
                }),
                ..res
            })
        }
        ModelKind::Scm => {
            let mut model = Scm::with_law(spec.vehicle.clone(), input, law);
            let y0 = match start {
                Some(ModelState::Scm { y, phases }) => {
                    model = model.with_phases(*phases);
                    y.clone()
                }
                _ => start_state(&model, spec),
            };
            let (mut res, y) = run_model(&mut model, y0, spec, solver, omega, scheme, cancel)?;
            res.numerics.friction_switches = model.friction_switches;
            Ok(SimulateResult {
                final_state: Some(ModelState::Scm {
                    y,
                    phases: model.phases(),
                }),
                ..res
            })
        }
    }
}

fn initial(spec: &SimulateSpec) -> InitialCondition {
    spec.initial
        .clone()
        .unwrap_or_else(|| InitialCondition::default_for(spec.model))
}

fn start_state<M: VehicleModel>(model: &M, spec: &SimulateSpec) -> Vec<f64> {
    match initial(spec) {
        InitialCondition::Named(StartKind::StaticEquilibrium) => model.initial_state(),
        InitialCondition::Named(StartKind::LevelEquilibrium) => model.level_state(),
        InitialCondition::Named(StartKind::Unloaded) => model.unloaded_state(),
        InitialCondition::State(s) => {
            let mut y = s.x.clone();
            y.resize(s.x.len(), 0.0);
            let mut v = s.v.clone();
            v.resize(s.x.len(), 0.0);
            y.extend(v);
            y
        }
    }
}

/// The MCM's start: an explicit state is given in full coordinates and mapped onto its
/// configuration.
fn mcm_start(model: Mcm, spec: &SimulateSpec) -> Result<(Mcm, Vec<f64>), StudyError> {
    match initial(spec) {
        InitialCondition::State(s) => {
            let index = s
                .configuration
                .as_deref()
                .map(|l| {
                    config::index_of(l)
                        .ok_or_else(|| StudyError::Numerical(format!("unknown configuration {l}")))
                })
                .transpose()?
                .unwrap_or(0);
            let model = model.in_configuration(index);
            let y = model.state_from(&s.x, &s.v);
            Ok((model, y))
        }
        _ => {
            let y = start_state(&model, spec);
            Ok((model, y))
        }
    }
}

/// The integration scheme for a solver spec and model.
pub fn scheme_for(solver: &SolverSpec, model: ModelKind) -> Scheme {
    match solver.method {
        Method::Rk4 => Scheme::Rk4 {
            h: solver.step_for(model),
        },
        Method::Dopri5 => Scheme::Dopri5 {
            rtol: solver.rtol,
            atol: solver.atol,
            h_max: 0.01,
            event_tol: 1e-7,
        },
    }
}

fn run_model<M: VehicleModel>(
    model: &mut M,
    y0: Vec<f64>,
    spec: &SimulateSpec,
    solver: &SolverSpec,
    omega: f64,
    scheme: Scheme,
    cancel: &AtomicBool,
) -> Result<(SimulateResult, Vec<f64>), StudyError> {
    let period = 2.0 * std::f64::consts::PI / omega;
    let cycles = ((spec.duration_s / period).floor() as u32).min(5);
    let steady_start = spec.duration_s - cycles as f64 * period;
    // The settling time never swallows the whole run.
    let settle_s = spec.criteria.settle_s.min(0.5 * spec.duration_s);
    let mut rec = Recorder {
        output_step: solver.output_step_s,
        next_output: 0.0,
        series: spec.time_series.then(TimeSeries::default),
        last_t: 0.0,
        last: Sample::default(),
        static_load: model.static_wheel_load(),
        criteria: &spec.criteria,
        window: Acc::new(settle_s),
        whole: Acc::new(0.0),
        steady_start,
        steady: Vec::new(),
    };
    let mut first = true;
    let (y, stats) = integrate(
        model,
        y0,
        0.0,
        spec.duration_s,
        scheme,
        cancel,
        |t, y, m| {
            let s = m.sample(t, y);
            if first {
                rec.last = s;
                first = false;
            }
            rec.observe(t, s);
        },
    )?;
    let steady_state = (cycles >= 1).then(|| {
        let (amp, lag) = fundamental(&rec.steady, omega);
        let (lo, hi) = rec
            .steady
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), w| {
                (lo.min(w.1), hi.max(w.1))
            });
        SteadyState {
            cycles,
            amplitude_rad: amp,
            half_peak_to_peak_rad: 0.5 * (hi - lo),
            phase_lag_rad: lag,
        }
    });
    let measures = rec.window.measures(settle_s);
    let whole_run = rec.whole.measures(settle_s);
    let criteria = criteria(&spec.criteria, settle_s, &measures, &whole_run, &rec.window);
    let numerics = Numerics {
        method: solver.method,
        friction: solver.friction,
        step_s: (solver.method == Method::Rk4).then(|| solver.step_for(spec.model)),
        steps: stats.steps,
        rejected: stats.rejected,
        rhs_evaluations: stats.rhs_evaluations,
        events_located: stats.events_located,
        friction_switches: 0,
        error_estimate: None,
        converged: false,
        convergence_tol: solver.convergence_tol,
        check: None,
        check_error: None,
    };
    Ok((
        SimulateResult {
            model: spec.model,
            speed_mph: spec.speed_mph,
            omega_rad_s: omega,
            duration_s: spec.duration_s,
            measures,
            whole_run,
            steady_state,
            criteria,
            numerics,
            solver: solver.clone(),
            time_series: rec.series,
            final_state: None,
        },
        y,
    ))
}

fn criteria(
    c: &CriteriaSpec,
    settle_s: f64,
    m: &Measures,
    whole: &Measures,
    acc: &Acc,
) -> Criteria {
    let roll_pass = m.peak_to_peak_rock_angle_deg <= c.max_roll_peak_to_peak_deg;
    let wheel_load_pass = m.min_wheel_load_fraction >= c.min_wheel_load_fraction;
    let pass = roll_pass && wheel_load_pass;
    let whole_run_pass = whole.peak_to_peak_rock_angle_deg <= c.max_roll_peak_to_peak_deg
        && whole.min_wheel_load_fraction >= c.min_wheel_load_fraction;
    Criteria {
        settle_s,
        max_roll_peak_to_peak_deg: c.max_roll_peak_to_peak_deg,
        roll_peak_to_peak_deg: m.peak_to_peak_rock_angle_deg,
        roll_pass,
        min_wheel_load_fraction_limit: c.min_wheel_load_fraction,
        min_wheel_load_fraction: m.min_wheel_load_fraction,
        wheel_load_pass,
        pass,
        roll_violation_s: acc.roll_violation,
        wheel_load_violation_s: acc.wheel_violation,
        whole_run_pass,
        excursion_only_in_settling: pass && !whole_run_pass,
    }
}
