//! The elements of the SCM and their laws (Table 5.1): contact springs, suspension
//! springs and dampers, friction elements; `elements_of` lists them for a vehicle.

use crate::config::{Contact, LateralLevel};
use crate::model::friction_sign;
use crate::params::{ScmGib, VehicleParams};
use crate::track::RailState;

use super::compiled::Row;
use super::{THC, THT, THW, YT, YW, ZC, ZT, ZW};

/// Rail input an element's deflection is measured against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    None,
    /// Right rail vertical Z_R.
    ZR,
    /// Left rail vertical Z_L.
    ZL,
    /// Right rail lateral Y_R.
    YR,
    /// Left rail lateral Y_L.
    YL,
}

impl Channel {
    #[inline]
    pub(super) fn of(self, rail: &RailState) -> (f64, f64) {
        match self {
            Channel::None => (0.0, 0.0),
            Channel::ZR => (rail.z_r, rail.dz_r),
            Channel::ZL => (rail.z_l, rail.dz_l),
            Channel::YR => (rail.y_r, rail.dy_r),
            Channel::YL => (rail.y_l, rail.dy_l),
        }
    }
}

/// Force law of an element along its row (positive force pushes δ up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    /// F = −k δ.
    Linear { k: f64 },
    /// F = −c δ̇.
    Viscous { c: f64 },
    /// Coulomb friction F = −F₀ sgn δ̇, regularized as −F₀ sat(δ̇ / width).
    Friction { f: f64 },
    /// Contact acting in compression only: F = −k (δ + clearance) when δ + clearance < 0.
    Compression { k: f64, clearance: f64 },
    /// Symmetric stop beyond a clearance: F = −k (|δ| − clearance) sgn δ when |δ| > clearance.
    Gap { k: f64, clearance: f64 },
}

/// Where an element's force is reported in [`Elements`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    None,
    /// L1..L5 by index.
    L(usize),
    WheelRight,
    WheelLeft,
    /// The lateral suspension deflection (reported as δ, not a force).
    LateralDeflection,
}

/// One force element of the SCM (Table 5.1 / 7.1, eqs. 5.3–5.5): δ = row·x − sign·input.
#[derive(Debug, Clone, Copy)]
pub struct Element {
    pub name: &'static str,
    pub row: Row,
    pub input: Channel,
    pub input_sign: f64,
    pub law: Law,
    pub slot: Slot,
}

impl Element {
    /// Deflection and its rate.
    #[inline]
    pub fn deflection(&self, x: &[f64], xd: &[f64], rail: &RailState) -> (f64, f64) {
        let (u, du) = self.input.of(rail);
        (
            self.row.dot(x) - self.input_sign * u,
            self.row.dot(xd) - self.input_sign * du,
        )
    }

    /// Force along the row for deflection δ and rate v.
    #[inline]
    pub fn force(&self, d: f64, v: f64, width: f64) -> f64 {
        match self.law {
            Law::Linear { k } => -k * d,
            Law::Viscous { c } => -c * v,
            Law::Friction { f } => -f * friction_sign(v, width),
            Law::Compression { k, clearance } => {
                let u = d + clearance;
                if u < 0.0 {
                    -k * u
                } else {
                    0.0
                }
            }
            Law::Gap { k, clearance } => {
                let over = d.abs() - clearance;
                if over > 0.0 {
                    -k * over * d.signum()
                } else {
                    0.0
                }
            }
        }
    }

    /// Elastic energy stored at deflection δ.
    pub fn energy(&self, d: f64) -> f64 {
        match self.law {
            Law::Linear { k } => 0.5 * k * d * d,
            Law::Compression { k, clearance } => {
                let u = (d + clearance).min(0.0);
                0.5 * k * u * u
            }
            Law::Gap { k, clearance } => {
                let over = (d.abs() - clearance).max(0.0);
                0.5 * k * over * over
            }
            Law::Viscous { .. } | Law::Friction { .. } => 0.0,
        }
    }
}

/// Element forces at one instant (for outputs and energy checks).
#[derive(Debug, Clone, Copy, Default)]
pub struct Elements {
    /// Contact forces L1–L4 (compression positive) and lateral centre plate force L5.
    pub l: [f64; 5],
    /// Wheel loads (compression positive).
    pub r_r: f64,
    pub r_l: f64,
    /// Lateral suspension deflection.
    pub delta_h: f64,
}

/// The SCM's elements for a parameter set (zero-coefficient dampers and frictions omitted).
pub fn elements_of(p: &VehicleParams) -> Vec<Element> {
    let f = p.f;
    let el = |name, row, law, slot| Element {
        name,
        row,
        input: Channel::None,
        input_sign: 0.0,
        law,
        slot,
    };
    let mut v = Vec::new();
    for (k, c) in Contact::ALL.iter().enumerate() {
        let (row, clearance) = c.gap_row(p);
        let (name, stiff) = match c {
            Contact::CentrePlateRight => ("centre_plate_right", p.k_p),
            Contact::CentrePlateLeft => ("centre_plate_left", p.k_p),
            Contact::SideBearingRight => ("side_bearing_right", p.k_b),
            Contact::SideBearingLeft => ("side_bearing_left", p.k_b),
        };
        // Table 5.1 springs 1–4.
        v.push(el(
            name,
            Row::from6(row),
            Law::Compression {
                k: stiff,
                clearance,
            },
            Slot::L(k),
        ));
    }
    // Spring 5: lateral centre plate.
    v.push(el(
        "centre_plate_lateral",
        Row::from6(LateralLevel::CentrePlate.row(p)),
        Law::Linear { k: p.k_pl },
        Slot::L(4),
    ));
    // eq. 5.3: spring groups between bolster and side frames (on the wheelset), C_t, F_t (s1, s2).
    let spring_r = Row::new(&[(ZT, 1.0), (THT, f), (ZW, -1.0), (THW, -f)]);
    let spring_l = Row::new(&[(ZT, 1.0), (THT, -f), (ZW, -1.0), (THW, f)]);
    for (name, row) in [("spring_right", spring_r), ("spring_left", spring_l)] {
        v.push(el(name, row, Law::Linear { k: p.k }, Slot::None));
        v.push(el(name, row, Law::Viscous { c: p.c_t }, Slot::None));
        v.push(el(name, row, Law::Friction { f: p.f_t }, Slot::None));
    }
    // Lateral suspension K_h and its friction s4; the gib stop (spring 6) either between car
    // body and bolster at the b2/C2 level (Table 5.1, eq. 7.24) or on this deflection (App. II).
    let lateral = Row::new(&[(YT, 1.0), (THT, -p.h), (YW, -1.0), (THW, p.r2)]);
    v.push(el(
        "lateral_suspension",
        lateral,
        Law::Linear { k: p.k_h },
        Slot::None,
    ));
    let gib_row = match p.scm_gib {
        ScmGib::CarBolster => Row::from6(LateralLevel::SideBearing.row(p)),
        ScmGib::Suspension => lateral,
    };
    v.push(el(
        "gib_stop",
        gib_row,
        Law::Gap {
            k: p.k_g,
            clearance: p.gib_clearance,
        },
        Slot::LateralDeflection,
    ));
    v.push(el(
        "lateral_suspension",
        lateral,
        Law::Friction { f: p.f_t },
        Slot::None,
    ));
    // eq. 5.4: stabilizer dampers car body to side frame; F_c on their relative roll (s3).
    v.push(el(
        "stabilizer_right",
        Row::new(&[(ZC, 1.0), (THC, f), (ZW, -1.0), (THW, -f)]),
        Law::Viscous { c: p.c_c },
        Slot::None,
    ));
    v.push(el(
        "stabilizer_left",
        Row::new(&[(ZC, 1.0), (THC, -f), (ZW, -1.0), (THW, f)]),
        Law::Viscous { c: p.c_c },
        Slot::None,
    ));
    v.push(el(
        "stabilizer_friction",
        Row::new(&[(THC, 2.0 * f), (THW, -2.0 * f)]),
        Law::Friction { f: p.f_c },
        Slot::None,
    ));
    // Springs 7, 8: wheel–rail vertical, compression only (wheel lift).
    let mut w = el(
        "wheel_right",
        Row::new(&[(ZW, 1.0), (THW, p.w_b)]),
        Law::Compression {
            k: p.k_r,
            clearance: 0.0,
        },
        Slot::WheelRight,
    );
    w.input = Channel::ZR;
    w.input_sign = 1.0;
    v.push(w);
    let mut w = el(
        "wheel_left",
        Row::new(&[(ZW, 1.0), (THW, -p.w_b)]),
        Law::Compression {
            k: p.k_r,
            clearance: 0.0,
        },
        Slot::WheelLeft,
    );
    w.input = Channel::ZL;
    w.input_sign = 1.0;
    v.push(w);
    // Springs 9, 10: each rail resists the flange (r1 below the axle) moving onto it.
    let flange = Row::new(&[(YW, 1.0), (THW, p.r1)]);
    let rail_law = Law::Compression {
        k: p.k_rl,
        clearance: p.flangeway_clearance,
    };
    let mut r = el(
        "rail_lateral_right",
        flange.scaled(-1.0),
        rail_law,
        Slot::None,
    );
    r.input = Channel::YR;
    r.input_sign = -1.0;
    v.push(r);
    let mut r = el("rail_lateral_left", flange, rail_law, Slot::None);
    r.input = Channel::YL;
    r.input_sign = 1.0;
    v.push(r);
    v.retain(|e| match e.law {
        Law::Viscous { c } => c != 0.0,
        Law::Friction { f } => f != 0.0,
        _ => true,
    });
    v
}

/// A friction element handled by the stick–slip layer (exact Coulomb law).
#[derive(Debug, Clone, Copy)]
pub(super) struct FrictionRow {
    pub(super) row: Row,
    pub(super) f0: f64,
}
