//! Helpers for the integration tests: locating and spawning the built binaries.
