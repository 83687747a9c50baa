//! One planetary gear set: the Willis equation and its static torque split.
//!
//! Single pinion (sun S, ring R teeth; speeds w_s, w_r, w_c in rad/s):
//! `w_s S + w_r R - w_c (S + R) = 0`, torques on the members `T_s : T_r : T_c = 1 : R/S : -(1 + R/S)`.
//!
//! Double pinion (two meshing planets between sun and ring, so the ring turns the other way):
//! `w_s S - w_r R - w_c (S - R) = 0`, torques `T_s : T_r : T_c = 1 : -R/S : R/S - 1`.
//!
//! In both cases the torque split is the constraint row itself divided by S: the set's reaction
//! on its members is `lambda * row`, which is what the lever solver uses. Source:
//! TARGET_HEV.md (gear-train section); the paper's levers b = R1/S1, c = R2/S2 (single pinion)
//! and a = R3/S3 - 1 (double pinion), Sec. 3.1.

use serde::Deserialize;

/// Kind of planetary set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanetaryKind {
    /// Sun, one planet, ring: ring and sun turn opposite ways about a held carrier.
    SinglePinion,
    /// Sun, two meshing planets, ring: ring and sun turn the same way about a held carrier.
    DoublePinion,
}

/// Coefficients of the kinematic constraint on (sun, ring, carrier) speeds, in tooth units.
pub fn willis_coefficients(kind: PlanetaryKind, sun_teeth: f64, ring_teeth: f64) -> [f64; 3] {
    match kind {
        PlanetaryKind::SinglePinion => [sun_teeth, ring_teeth, -(sun_teeth + ring_teeth)],
        PlanetaryKind::DoublePinion => [sun_teeth, -ring_teeth, ring_teeth - sun_teeth],
    }
}

/// Static torque split `T_s : T_r : T_c` normalised to `T_s = 1`.
pub fn torque_split(kind: PlanetaryKind, sun_teeth: f64, ring_teeth: f64) -> [f64; 3] {
    let w = willis_coefficients(kind, sun_teeth, ring_teeth);
    [w[0] / sun_teeth, w[1] / sun_teeth, w[2] / sun_teeth]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_pinion_split_matches_textbook_ratio() {
        let t = torque_split(PlanetaryKind::SinglePinion, 32.0, 83.0);
        assert_eq!(t[0], 1.0);
        assert!((t[1] - 83.0 / 32.0).abs() < 1e-15);
        assert!((t[2] + 1.0 + 83.0 / 32.0).abs() < 1e-15);
    }

    #[test]
    fn double_pinion_split_matches_textbook_ratio() {
        let t = torque_split(PlanetaryKind::DoublePinion, 25.0, 76.0);
        assert!((t[1] + 76.0 / 25.0).abs() < 1e-15);
        assert!((t[2] - (76.0 / 25.0 - 1.0)).abs() < 1e-15);
    }

    #[test]
    fn held_carrier_turns_ring_with_sun_only_for_double_pinion() {
        // w_c = 0, w_s = 1: the row gives w_r = -S / coefficient_r.
        let w = willis_coefficients(PlanetaryKind::DoublePinion, 25.0, 76.0);
        let w_r = -w[0] * 1.0 / w[1];
        assert!(w_r > 0.0 && (w_r - 25.0 / 76.0).abs() < 1e-15);
        let w = willis_coefficients(PlanetaryKind::SinglePinion, 32.0, 83.0);
        let w_r = -w[0] * 1.0 / w[1];
        assert!(w_r < 0.0);
    }
}
