//! Vehicle parameters of the planar rocking models, in the seed's units
//! (inch, lbf, second, radian; masses in lbf·s²/in, inertias in lbf·in·s²).
//!
//! The default is the 100-ton car of Appendix IV, Table IV.1; where the table is
//! silent or the listings disagree, `docs/MODEL.md` (§ Parameters) records the choice.

use serde::{Deserialize, Serialize};

use crate::error::Validator;

/// Where the SCM's gib stop (Table 5.1 spring 6) acts.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ScmGib {
    /// Between car body and bolster at the side-bearing level, z₆ = Y_c + b2θ_c − Y_t + C2θ_t
    /// (Table 5.1, Table 7.1, eq. 7.24, the g₂ vector): the seed's SCM.
    #[default]
    CarBolster,
    /// On the bolster – side frame lateral suspension deflection Y_t − hθ_t − Y_w + r2θ_w,
    /// where the App. II (MCM) listing puts its gib.
    Suspension,
}

/// Parameters of the car, trucks and suspension. JSON names are the seed's symbols in snake_case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParams {
    /// Car body mass M_c [lbf·s²/in] (per truck: the planar model carries half the car).
    pub m_c: f64,
    /// Car body roll inertia I_c [lbf·in·s²].
    pub i_c: f64,
    /// Bolster mass M_t [lbf·s²/in].
    pub m_t: f64,
    /// Bolster roll inertia I_t [lbf·in·s²].
    pub i_t: f64,
    /// Wheelset + side frame mass M_w [lbf·s²/in] (SCM; MCM uses it only for static wheel load).
    pub m_w: f64,
    /// Wheelset + side frame roll inertia I_w [lbf·in·s²] (SCM).
    pub i_w: f64,
    /// Car c.g. height above the centre plate b1 [in].
    pub b1: f64,
    /// Car c.g. height above the side bearing b2 [in].
    pub b2: f64,
    /// Bolster c.g. depth below the centre plate C1 [in].
    pub c1: f64,
    /// Bolster c.g. depth below the side bearing C2 [in].
    pub c2: f64,
    /// Centre plate radius d [in].
    pub d: f64,
    /// King pin to side bearing e [in].
    pub e: f64,
    /// King pin to spring group f [in].
    pub f: f64,
    /// Bolster c.g. to friction shoe centre h [in] (lever of the lateral suspension).
    #[schemars(range(min = -100.0, max = 100.0))]
    pub h: f64,
    /// Half distance of the wheel-rail contact points W_B [in].
    pub w_b: f64,
    /// Wheel radius r1 [in].
    pub r1: f64,
    /// Bolster c.g. to axle r2 [in].
    pub r2: f64,
    /// Vertical spring group stiffness K, each side [lbf/in].
    pub k: f64,
    /// Lateral suspension stiffness K_h [lbf/in].
    pub k_h: f64,
    /// Lateral suspension stiffness once the bolster is on the gib stop [lbf/in] (App. II: 197000).
    pub k_h_gib: f64,
    /// Centre plate contact stiffness K_p, each edge (SCM) [lbf/in].
    pub k_p: f64,
    /// Side bearing contact stiffness K_b, each side (SCM) [lbf/in].
    pub k_b: f64,
    /// Gib stop contact stiffness K_G (SCM) [lbf/in].
    pub k_g: f64,
    /// Lateral centre plate stiffness K_pL (SCM) [lbf/in].
    pub k_pl: f64,
    /// Rail vertical stiffness K_r, each rail (SCM) [lbf/in].
    pub k_r: f64,
    /// Rail lateral stiffness K_rL, each rail (SCM) [lbf/in].
    pub k_rl: f64,
    /// Truck viscous damping C_t, each side [lbf·s/in].
    pub c_t: f64,
    /// Stabilizer viscous damping C_c (car body to side frame), each side [lbf·s/in].
    pub c_c: f64,
    /// Truck friction force F_t (friction shoes) [lbf].
    pub f_t: f64,
    /// Stabilizer friction force F_c (car body to side frame) [lbf].
    pub f_c: f64,
    /// Side bearing clearance ε [in].
    pub side_bearing_clearance: f64,
    /// Gib clearance [in] (App. II: 0.375).
    pub gib_clearance: f64,
    /// Lateral flangeway clearance of the wheelset between the rails (SCM) [in]; 0 = none.
    pub flangeway_clearance: f64,
    /// Gravitational acceleration g [in/s²].
    pub g: f64,
    /// Placement of the SCM's gib stop (the MCM's is always on the lateral suspension).
    pub scm_gib: ScmGib,
}

impl Default for VehicleParams {
    /// The 100-ton car of Appendix IV (Table IV.1), completed from the App. II/III listings.
    fn default() -> Self {
        Self {
            m_c: 615.0,
            i_c: 1.86e6,
            m_t: 5.12,
            i_t: 3400.0,
            m_w: 40.0,
            i_w: 24000.0,
            b1: 70.0,
            b2: 65.7,
            c1: 6.7,
            c2: 11.0,
            d: 7.0,
            e: 25.0,
            f: 39.5,
            h: 2.7,
            w_b: 28.25,
            r1: 11.0,
            r2: 15.0,
            k: 45200.0,
            k_h: 40000.0,
            k_h_gib: 197000.0,
            k_p: 1.32e6,
            k_b: 1.32e6,
            k_g: 1.32e6,
            k_pl: 50000.0,
            k_r: 2.64e6,
            k_rl: 550000.0,
            c_t: 200.0,
            c_c: 0.0,
            f_t: 8000.0,
            f_c: 0.0,
            side_bearing_clearance: 0.25,
            gib_clearance: 0.375,
            flangeway_clearance: 0.0,
            g: 386.1,
            scm_gib: ScmGib::CarBolster,
        }
    }
}

/// A named parameter set of the seed (`"vehicle_preset"` in a spec, `GET /v1/vehicles/{preset}`).
/// The `vehicle` object of a spec overrides single fields on top of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum VehiclePreset {
    /// Table IV.1, the 100-ton car of the deterministic chapters 4–6 ([`VehicleParams::default`]).
    AppendixIv,
    /// The car of the App. VIII listing, which chapters 7–8 analyse ([`VehicleParams::appendix_viii`]).
    AppendixViii,
}

impl VehiclePreset {
    /// Every preset, in the order of [`VehiclePreset::NAMES`].
    pub const ALL: [VehiclePreset; 2] = [VehiclePreset::AppendixIv, VehiclePreset::AppendixViii];
    /// The JSON names of the presets.
    pub const NAMES: [&'static str; 2] = ["appendix_iv", "appendix_viii"];

    /// The JSON name.
    pub fn name(self) -> &'static str {
        match self {
            VehiclePreset::AppendixIv => "appendix_iv",
            VehiclePreset::AppendixViii => "appendix_viii",
        }
    }

    /// The preset of a JSON name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Its parameters.
    pub fn params(self) -> VehicleParams {
        match self {
            VehiclePreset::AppendixIv => VehicleParams::default(),
            VehiclePreset::AppendixViii => VehicleParams::appendix_viii(),
        }
    }
}

/// `get_mut` and `get` over one list of the parameters' JSON names (the field names).
macro_rules! by_name {
    ($($name:ident),* $(,)?) => {
        /// Mutable access to a parameter by its JSON name (for sweeps, sensitivity and
        /// optimization).
        pub fn get_mut(&mut self, name: &str) -> Option<&mut f64> {
            Some(match name {
                $(stringify!($name) => &mut self.$name,)*
                _ => return None,
            })
        }

        /// Value of a parameter by its JSON name.
        pub fn get(&self, name: &str) -> Option<f64> {
            Some(match name {
                $(stringify!($name) => self.$name,)*
                _ => return None,
            })
        }
    };
}

impl VehicleParams {
    /// The car of the App. VIII listing (the response-PSD program of chapters 7–8), read
    /// value by value; docs/MODEL.md §2.1 lists each value and the garbled ones. Fields the
    /// listing does not set (g, the MCM-only K_h in gib contact, the flangeway clearance)
    /// keep the Table IV.1 car's values.
    pub fn appendix_viii() -> Self {
        Self {
            // WB=28.5 (Table IV.1: 28.25).
            w_b: 28.5,
            // B2=69.7 in the main program, B2=65.5 in its subroutine NAWAL; 69.7 breaks
            // b1 + C1 = b2 + C2 (76.7 vs 80.7 in), 65.5 keeps it within 0.2 in.
            b2: 65.5,
            // KR=6000000 (Table IV.1: 2.64e6), KPL=55000 (App. III: 50000).
            k_r: 6.0e6,
            k_pl: 55000.0,
            // CT=300 (Table IV.1: 200); the stabilizer CC=100, FC=1000 (Table IV.1: none).
            c_t: 300.0,
            c_c: 100.0,
            f_c: 1000.0,
            // Equal to Table IV.1: MC, IC, MT, IT, MW, IW, B1, C1, C2, D1 (d), E1 (e), F, H,
            // R1, R2, KV (k), KH, KP, KB, KBL (k_g), KL (k_rl), FT, Z30 = Z40 (ε), Z60 (gib).
            ..Self::default()
        }
    }
}

/// Names of every numeric vehicle parameter, as used in JSON and by studies that vary them.
pub const PARAM_NAMES: &[&str] = &[
    "m_c",
    "i_c",
    "m_t",
    "i_t",
    "m_w",
    "i_w",
    "b1",
    "b2",
    "c1",
    "c2",
    "d",
    "e",
    "f",
    "h",
    "w_b",
    "r1",
    "r2",
    "k",
    "k_h",
    "k_h_gib",
    "k_p",
    "k_b",
    "k_g",
    "k_pl",
    "k_r",
    "k_rl",
    "c_t",
    "c_c",
    "f_t",
    "f_c",
    "side_bearing_clearance",
    "gib_clearance",
    "flangeway_clearance",
    "g",
];

impl VehicleParams {
    by_name! {
        m_c,
        i_c,
        m_t,
        i_t,
        m_w,
        i_w,
        b1,
        b2,
        c1,
        c2,
        d,
        e,
        f,
        h,
        w_b,
        r1,
        r2,
        k,
        k_h,
        k_h_gib,
        k_p,
        k_b,
        k_g,
        k_pl,
        k_r,
        k_rl,
        c_t,
        c_c,
        f_t,
        f_c,
        side_bearing_clearance,
        gib_clearance,
        flangeway_clearance,
        g,
    }

    /// Copy with one parameter set; `None` if the name is unknown.
    pub fn with(&self, name: &str, value: f64) -> Option<Self> {
        let mut p = self.clone();
        *p.get_mut(name)? = value;
        Some(p)
    }

    /// Parameters that must be > 0 (masses, inertias, stiffnesses, lengths, g); the
    /// OpenAPI document's `exclusiveMinimum` of each is read from this list.
    pub const POSITIVE: &'static [&'static str] = &[
        "m_c", "i_c", "m_t", "i_t", "m_w", "i_w", "k", "k_h", "k_h_gib", "k_p", "k_b", "k_g",
        "k_pl", "k_r", "k_rl", "d", "e", "f", "w_b", "r1", "r2", "b1", "b2", "g",
    ];

    /// Parameters that must be >= 0 (damping, friction, clearances); the document's
    /// `minimum` 0 of each is read from this list.
    pub const NON_NEGATIVE: &'static [&'static str] = &[
        "c1",
        "c2",
        "c_t",
        "c_c",
        "f_t",
        "f_c",
        "side_bearing_clearance",
        "gib_clearance",
        "flangeway_clearance",
    ];

    /// Check physical bounds; errors are reported under the current path of `v` (e.g. `vehicle`).
    pub fn validate(&self, v: &mut Validator) {
        for name in Self::POSITIVE {
            v.positive(name, self.get(name).unwrap_or(f64::NAN));
        }
        for name in Self::NON_NEGATIVE {
            v.non_negative(name, self.get(name).unwrap_or(f64::NAN));
        }
        if !self.h.is_finite() || self.h.abs() > 100.0 {
            v.error(
                "h",
                format!(
                    "must be a finite number between -100 and 100, got {}",
                    self.h
                ),
            );
        }
        if self.d.is_finite() && self.e.is_finite() && self.e <= self.d {
            v.error(
                "e",
                format!(
                    "side bearing must lie outboard of the centre plate: e ({}) must be > d ({})",
                    self.e, self.d
                ),
            );
        }
        let gap = (self.b1 + self.c1) - (self.b2 + self.c2);
        if gap.is_finite() && gap.abs() > 0.5 {
            v.error(
                "b2",
                format!(
                    "geometry inconsistent: b1 + c1 ({}) and b2 + c2 ({}) are both the car c.g. to \
                     bolster c.g. distance and must agree within 0.5 in",
                    self.b1 + self.c1,
                    self.b2 + self.c2
                ),
            );
        }
        if self.k_h_gib.is_finite() && self.k_h.is_finite() && self.k_h_gib < self.k_h {
            v.error(
                "k_h_gib",
                format!("must be >= k_h ({}), got {}", self.k_h, self.k_h_gib),
            );
        }
        for (name, hi) in [
            ("m_c", 1e5),
            ("i_c", 1e10),
            ("k", 1e9),
            ("f_t", 1e7),
            ("f_c", 1e7),
        ] {
            if let Some(x) = self.get(name) {
                if x.is_finite() && x > hi {
                    v.error(name, format!("must be <= {hi}, got {x}"));
                }
            }
        }
    }

    /// Static load on one wheel [lbf]: half of the car share, bolster and unsprung weight.
    pub fn static_wheel_load(&self) -> f64 {
        0.5 * (self.m_c + self.m_t + self.m_w) * self.g
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_parameter_is_reachable() {
        let p = VehicleParams::default();
        for name in PARAM_NAMES {
            assert!(p.get(name).is_some(), "{name}");
        }
    }

    #[test]
    fn get_reads_the_field_that_get_mut_writes() {
        let mut p = VehicleParams::default();
        for (i, name) in PARAM_NAMES.iter().enumerate() {
            *p.get_mut(name).unwrap() = 1000.0 + i as f64;
        }
        for (i, name) in PARAM_NAMES.iter().enumerate() {
            assert_eq!(p.get(name), Some(1000.0 + i as f64), "{name}");
        }
        assert_eq!(p.get("nope"), None);
        assert!(p.get_mut("nope").is_none());
    }

    #[test]
    fn the_default_car_is_valid() {
        let mut v = Validator::new();
        VehicleParams::default().validate(&mut v);
        assert!(v.finish().is_ok());
    }

    #[test]
    fn a_negative_mass_is_reported_with_its_field_name() {
        let p = VehicleParams {
            m_c: -1.0,
            ..Default::default()
        };
        let mut v = Validator::new();
        v.nested("vehicle", |v| p.validate(v));
        let errs = v.into_errors();
        assert_eq!(errs[0].field, "vehicle.m_c");
        assert!(errs[0].message.contains("> 0"));
    }

    #[test]
    fn every_preset_is_valid_and_reachable_by_its_name() {
        for (preset, name) in VehiclePreset::ALL.into_iter().zip(VehiclePreset::NAMES) {
            assert_eq!(preset.name(), name);
            assert_eq!(VehiclePreset::from_name(name), Some(preset));
            let mut v = Validator::new();
            preset.params().validate(&mut v);
            assert!(v.finish().is_ok(), "{name}");
        }
        assert_eq!(VehiclePreset::from_name("appendix_ix"), None);
        assert_eq!(VehiclePreset::AppendixIv.params(), VehicleParams::default());
    }

    #[test]
    fn the_appendix_viii_car_differs_from_table_iv_1_where_the_listing_does() {
        // App. VIII listing: WB=28.5, B2=65.5 (NAWAL), KR=6000000, KPL=55000, CT=300,
        // CC=100, FC=1000; everything else as Table IV.1.
        let (a, b) = (VehicleParams::default(), VehicleParams::appendix_viii());
        let differ: Vec<&str> = PARAM_NAMES
            .iter()
            .copied()
            .filter(|n| a.get(n) != b.get(n))
            .collect();
        assert_eq!(differ, ["b2", "w_b", "k_pl", "k_r", "c_t", "c_c", "f_c"]);
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let r: Result<VehicleParams, _> = serde_json::from_str(r#"{"m_c": 600, "mass": 3}"#);
        assert!(r.is_err());
    }
}
