//! Car body – bolster contact geometry shared by both models, and the seven
//! contact configurations of the MCM (Fig. 2.3, Fig. 4.1(b), eqs. 4.1.1–4.1.4) as data.
//!
//! Coordinates of the car body and bolster: x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t]
//! (vertical up, lateral towards the right rail, roll positive when the right side rises:
//! a point at lateral offset y moves vertically by +yθ, a point a distance z below the
//! c.g. moves laterally by +zθ). Sign choices are argued in docs/MODEL.md § Conventions.

use crate::params::VehicleParams;

/// A unilateral vertical contact between car body and bolster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    /// Right edge of the centre plate (y = +d); its force is L1.
    CentrePlateRight,
    /// Left edge of the centre plate (y = −d); its force is L2.
    CentrePlateLeft,
    /// Right side bearing (y = +e, clearance ε); its force is L3.
    SideBearingRight,
    /// Left side bearing (y = −e, clearance ε); its force is L4.
    SideBearingLeft,
}

impl Contact {
    pub const ALL: [Contact; 4] = [
        Contact::CentrePlateRight,
        Contact::CentrePlateLeft,
        Contact::SideBearingRight,
        Contact::SideBearingLeft,
    ];

    /// Bit of this contact in a contact set.
    pub fn bit(self) -> u8 {
        1 << (self as u8)
    }

    /// Lateral position y and clearance of the contact.
    fn geometry(self, p: &VehicleParams) -> (f64, f64) {
        match self {
            Contact::CentrePlateRight => (p.d, 0.0),
            Contact::CentrePlateLeft => (-p.d, 0.0),
            Contact::SideBearingRight => (p.e, p.side_bearing_clearance),
            Contact::SideBearingLeft => (-p.e, p.side_bearing_clearance),
        }
    }

    /// Gap function g(x) = a·x + g0 (≥ 0 open, = 0 in contact); the contact force λ ≥ 0
    /// acts along a (up on the car, down on the bolster).
    pub fn gap_row(self, p: &VehicleParams) -> ([f64; 6], f64) {
        let (y, g0) = self.geometry(p);
        ([1.0, 0.0, y, -1.0, 0.0, -y], g0)
    }
}

/// Level at which the car body is held laterally to the bolster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LateralLevel {
    /// At the centre plate (b1 above the car c.g., C1 below the bolster c.g.).
    CentrePlate,
    /// At the side bearing (b2, C2), once the car has left the centre plate.
    SideBearing,
}

impl LateralLevel {
    /// Lateral constraint row: (Y_c + bθ_c) − (Y_t − Cθ_t) = 0; its multiplier is L5.
    pub fn row(self, p: &VehicleParams) -> [f64; 6] {
        let (b, c) = match self {
            LateralLevel::CentrePlate => (p.b1, p.c1),
            LateralLevel::SideBearing => (p.b2, p.c2),
        };
        [0.0, 1.0, b, 0.0, -1.0, c]
    }
}

/// One contact configuration of the MCM.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Configuration {
    /// The seed's label: 1, 2a, 2b, 3a, 3b, 4a, 4b.
    pub label: &'static str,
    /// Active contacts.
    pub contacts: &'static [Contact],
    /// Where the lateral constraint acts.
    pub lateral: LateralLevel,
}

impl Configuration {
    /// Contact set as a bit mask.
    pub fn mask(&self) -> u8 {
        self.contacts.iter().fold(0, |m, c| m | c.bit())
    }

    /// Rows of the active constraints: the vertical contacts in order, then the lateral one.
    pub fn constraint_rows(&self, p: &VehicleParams) -> Vec<([f64; 6], f64)> {
        let mut rows: Vec<([f64; 6], f64)> = self.contacts.iter().map(|c| c.gap_row(p)).collect();
        rows.push((self.lateral.row(p), 0.0));
        rows
    }

    /// Number of independent coordinates.
    pub fn dof(&self) -> usize {
        6 - self.contacts.len() - 1
    }
}

use Contact::*;

/// The seven configurations (Fig. 2.3). "a" is rocking onto the right (+y) side, "b" onto
/// the left; the seed's constraint equations 4.1.2–4.1.4 fix this reading (docs/MODEL.md).
pub const CONFIGURATIONS: [Configuration; 7] = [
    Configuration {
        label: "1",
        contacts: &[CentrePlateRight, CentrePlateLeft],
        lateral: LateralLevel::CentrePlate,
    },
    Configuration {
        label: "2a",
        contacts: &[CentrePlateRight],
        lateral: LateralLevel::CentrePlate,
    },
    Configuration {
        label: "2b",
        contacts: &[CentrePlateLeft],
        lateral: LateralLevel::CentrePlate,
    },
    Configuration {
        label: "3a",
        contacts: &[CentrePlateRight, SideBearingRight],
        lateral: LateralLevel::CentrePlate,
    },
    Configuration {
        label: "3b",
        contacts: &[CentrePlateLeft, SideBearingLeft],
        lateral: LateralLevel::CentrePlate,
    },
    Configuration {
        label: "4a",
        contacts: &[SideBearingRight],
        lateral: LateralLevel::SideBearing,
    },
    Configuration {
        label: "4b",
        contacts: &[SideBearingLeft],
        lateral: LateralLevel::SideBearing,
    },
];

/// Index in [`CONFIGURATIONS`] of the configuration with exactly this contact set.
pub fn configuration_of(mask: u8) -> Option<usize> {
    CONFIGURATIONS.iter().position(|c| c.mask() == mask)
}

/// Configuration whose contacts best describe a contact set seen in the SCM
/// (an empty set — car momentarily airborne — is reported as its own index 7).
pub fn classify(mask: u8) -> usize {
    if let Some(i) = configuration_of(mask) {
        return i;
    }
    if mask == 0 {
        return 7;
    }
    // Both centre plate edges and a side bearing: a 3-configuration on that side.
    if mask & SideBearingRight.bit() != 0 {
        3
    } else if mask & SideBearingLeft.bit() != 0 {
        4
    } else {
        0
    }
}

/// Index of the configuration labelled `label` (`"1"`, `"2a"`, …).
pub fn index_of(label: &str) -> Option<usize> {
    CONFIGURATIONS.iter().position(|c| c.label == label)
}

/// The seven labels.
pub fn labels() -> Vec<&'static str> {
    CONFIGURATIONS.iter().map(|c| c.label).collect()
}

/// Label of a configuration index (7 = airborne, SCM only).
pub fn label(index: usize) -> &'static str {
    CONFIGURATIONS.get(index).map(|c| c.label).unwrap_or("0")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_configuration_has_three_or_four_degrees_of_freedom() {
        for c in CONFIGURATIONS {
            assert!(c.dof() == 3 || c.dof() == 4, "{}", c.label);
        }
        assert_eq!(CONFIGURATIONS.iter().filter(|c| c.dof() == 3).count(), 3);
    }

    #[test]
    fn contact_sets_are_distinct_and_classified_back() {
        for (i, c) in CONFIGURATIONS.iter().enumerate() {
            assert_eq!(configuration_of(c.mask()), Some(i));
            assert_eq!(classify(c.mask()), i);
        }
        assert_eq!(classify(0), 7);
    }

    #[test]
    fn configuration_3a_matches_the_seed_constraint_4_1_3a() {
        // Eq. 4.1.3a: Z_t = Z_c − dε/(e−d), θ_t = θ_c + ε/(e−d). Check both gap rows vanish.
        let p = VehicleParams::default();
        let (zc, yc, thc) = (0.3, 0.2, 0.01);
        let r = p.side_bearing_clearance / (p.e - p.d);
        let zt = zc - p.d * r;
        let tht = thc + r;
        let yt = yc + (p.b1 + p.c1) * thc + p.c1 * r;
        let x = [zc, yc, thc, zt, yt, tht];
        for (row, g0) in CONFIGURATIONS[3].constraint_rows(&p) {
            let g: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() + g0;
            assert!(g.abs() < 1e-12, "{g}");
        }
    }
}
