//! Loading of the plant's TOML configuration files, with errors that name the file, the key,
//! the value and what is allowed.
