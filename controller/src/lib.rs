//! The vehicle's control units as pure update functions over a [`shm_schema::PlantState`]:
//! HPCU (mode selection, power split, regeneration), TCU (shift schedule, shift execution, line
//! pressure) and EMS (engine torque, start and stop). Depends on the wire contract and its
//! calibration files only, never on the plant model.
