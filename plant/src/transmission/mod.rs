//! The planetary gear train: topology, lever analysis, friction elements and shifting.
//!
//! Gear ratio and element torques come from the lever analysis of the paper (Sec. 3.1): every
//! planetary set obeys the Willis equation (see [`planetary`]), every engaged element adds one
//! speed constraint, and a gear is a chart entry that leaves exactly one degree of freedom. Per
//! gear the solver yields `r = w_in / w_out`, each shaft's `w_s / w_in` and each engaged
//! element's signed torque ratio `N_i = T_i / T_in` (paper eq. 5). Friction elements carry
//! `T_i <= C_i * max(P_i - Pkiss_i, 0)` (paper eqs. 3-4, 11; see [`friction`]). The topology,
//! tooth counts and geometry come from `plant/config/gear_train.toml`; nothing about the A6MF2H
//! is in code.

pub mod dynamics;
pub mod friction;
pub mod gear_train;
pub mod lever;
pub mod planetary;
pub mod shift;

pub use friction::{ElementKind, FrictionElement, FrictionGeometry, RegulatorLimits};
pub use gear_train::{
    ElementConfig, GearConfig, GearSolution, GearTrain, GearTrainConfig, MapGridConfig,
    ModeClutchConfig, OneWayClutch, OneWayClutchConfig, PlanetaryConfig,
};
pub use planetary::PlanetaryKind;

/// Why a gear-train (or regulator-limit) configuration cannot be used. Every variant names the
/// file (`origin`), the key and the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GearTrainError {
    /// The file is not valid TOML or does not match the schema (includes unknown keys).
    #[error("{origin}: {message}")]
    Parse {
        /// File or source name.
        origin: String,
        /// Parser message (names the key and the line).
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("{origin}: key `{key}` = {value}: {reason}")]
    Invalid {
        /// File or source name.
        origin: String,
        /// Dotted key path.
        key: String,
        /// The value found.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// A shaft name that is not in `shafts`.
    #[error("{origin}: key `{key}` = \"{value}\": unknown shaft (known shafts: {known})")]
    UnknownShaft {
        /// File or source name.
        origin: String,
        /// Dotted key path.
        key: String,
        /// The unknown name.
        value: String,
        /// The declared shafts.
        known: String,
    },
    /// An element name that is not among the `[[element]]` entries.
    #[error("{origin}: key `{key}` = \"{value}\": unknown element (known elements: {known})")]
    UnknownElement {
        /// File or source name.
        origin: String,
        /// Dotted key path.
        key: String,
        /// The unknown name.
        value: String,
        /// The declared elements.
        known: String,
    },
    /// The engaged elements leave the gear with more than one degree of freedom.
    #[error(
        "{origin}: key `{key}` = {engaged}: gear {gear} is underdetermined: {degrees_of_freedom} \
         degrees of freedom remain, a gear needs exactly 1 (engage more elements)"
    )]
    Underdetermined {
        /// File or source name.
        origin: String,
        /// Dotted key path of the chart entry.
        key: String,
        /// Gear name.
        gear: String,
        /// Engaged element names as written.
        engaged: String,
        /// Degrees of freedom left.
        degrees_of_freedom: usize,
    },
    /// The engaged elements lock the train or constrain it redundantly.
    #[error("{origin}: key `{key}` = {engaged}: gear {gear} is over-constrained: {detail}")]
    OverConstrained {
        /// File or source name.
        origin: String,
        /// Dotted key path of the chart entry.
        key: String,
        /// Gear name.
        gear: String,
        /// Engaged element names as written.
        engaged: String,
        /// What exactly is wrong.
        detail: String,
    },
}
