//! The plant as an FMI 3.0 co-simulation FMU.
//!
//! The same plant code every run steps (`plant::runner::PlantRunner`), behind the FMI 3.0 C
//! functions: inputs are the [`shm_schema::ControlCommand`] signals, outputs the
//! [`shm_schema::PlantState`] fields, with the fixed internal step of 1 ms; `doStep` takes any
//! whole multiple of it. The variables and modelDescription.xml are generated from the wire
//! contract's field tables, so the FMU and the contract cannot name, place or type a field
//! differently. `hil fmu` packs the library and the description into `hev_plant.fmu`.

#![deny(missing_docs)]

pub mod abi;
pub mod model;
pub mod package;
pub mod variables;

pub use model::{FmuError, FmuPlant, Mode, StepEnd};
pub use package::{write_fmu, PackageError};
pub use variables::{model_description_xml, variables, MODEL_IDENTIFIER};
