//! What an external controller needs to attach to a run: `connection.json` in the run
//! directory.
//!
//! A controller written outside this repository (Python, C, another Rust program) must open the
//! run's four services with the same iceoryx2 configuration as the plant, whose root path and
//! shared-memory prefix are private to the user (chosen by [`shm_transport::userconf`]). The plant writes
//! the values it uses, as it uses them, so that a client never re-derives the rule: it reads
//! this file (or the lines `hil run --controller external` prints) and sets its own iceoryx2
//! configuration from them.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shm_schema::{ControlCommand, PlantState, ServiceNames, SCHEMA_VERSION, STEP_NS};

use crate::{LoopError, Pacing};

/// File name of the connection file in the run directory.
pub const CONNECTION_FILE: &str = "connection.json";

/// The iceoryx2 configuration values a client must set before it creates its node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Iceoryx2Config {
    /// `config.global.root_path`, with its trailing `/`.
    pub root_path: String,
    /// `config.global.prefix` (shared-memory names in /dev/shm start with it).
    pub prefix: String,
    /// The iceoryx2 version the plant was built with; a client must use the same.
    pub version: String,
}

/// The settings of the run's publish-subscribe services; a client opening them with other
/// values gets an incompatible-service error from iceoryx2.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PubSubSettings {
    /// Publishers per service (one writer per direction).
    pub max_publishers: usize,
    /// Subscribers of the state service (the controller and one observer).
    pub state_max_subscribers: usize,
    /// Subscribers of the command service (the plant).
    pub command_max_subscribers: usize,
    /// `subscriber_max_buffer_size` of both services, and the subscriber buffer size.
    pub subscriber_max_buffer_size: usize,
    /// `history_size` of both services.
    pub history_size: usize,
    /// `enable_safe_overflow` of both services.
    pub safe_overflow: bool,
}

/// connection.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConnectionInfo {
    /// Run id.
    pub run_id: String,
    /// The tag every header of this run carries ([`ServiceNames::run_tag`]).
    pub run_tag: u32,
    /// Wire contract version ([`SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// Lockstep or real time.
    pub pacing: Pacing,
    /// Step length, ns.
    pub step_ns: u64,
    /// Steps the slice has.
    pub total_steps: u64,
    /// How long the plant waits for a controller to attach, ms.
    pub connect_timeout_ms: u64,
    /// No good command within this long sends the plant fail-safe, ms.
    pub watchdog_ms: u64,
    /// The run's service names.
    pub services: Services,
    /// The iceoryx2 type names of the payloads (size and alignment must match too).
    pub type_names: TypeNames,
    /// The payload sizes, bytes.
    pub sizes: Sizes,
    /// The publish-subscribe settings.
    pub pubsub: PubSubSettings,
    /// The iceoryx2 configuration.
    pub iceoryx2: Iceoryx2Config,
}

/// Service names of a run, as [`ServiceNames`] has them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Services {
    /// PlantState, plant to controller.
    pub state: String,
    /// ControlCommand, controller to plant.
    pub command: String,
    /// Event the plant notifies after each state.
    pub state_event: String,
    /// Event the controller notifies after each command.
    pub command_event: String,
}

/// iceoryx2 type names of the payloads.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TypeNames {
    /// PlantState's.
    pub plant_state: String,
    /// ControlCommand's.
    pub control_command: String,
}

/// Payload sizes, bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sizes {
    /// size_of::<PlantState>().
    pub plant_state: usize,
    /// size_of::<ControlCommand>().
    pub control_command: usize,
}

impl ConnectionInfo {
    /// The connection of run `run_id` whose plant node uses iceoryx2 root `root_path` and
    /// prefix `prefix` (take them from the plant's link, [`shm_transport::Duplex::root_and_prefix`],
    /// so that the file says what the plant really uses, whatever rule chose them).
    pub fn for_run(
        run_id: &str,
        (root_path, prefix): (String, String),
        pacing: Pacing,
        total_steps: u64,
        connect_timeout_ms: u64,
        watchdog_ms: u64,
    ) -> Result<Self, LoopError> {
        let n = ServiceNames::for_run(run_id).map_err(LoopError::BadInput)?;
        let p = shm_transport::PUBSUB;
        Ok(Self {
            run_id: run_id.to_string(),
            run_tag: ServiceNames::run_tag(run_id),
            schema_version: SCHEMA_VERSION,
            pacing,
            step_ns: STEP_NS,
            total_steps,
            connect_timeout_ms,
            watchdog_ms,
            services: Services {
                state: n.state,
                command: n.command,
                state_event: n.state_event,
                command_event: n.command_event,
            },
            type_names: TypeNames {
                plant_state: type_name::<PlantState>(),
                control_command: type_name::<ControlCommand>(),
            },
            sizes: Sizes {
                plant_state: std::mem::size_of::<PlantState>(),
                control_command: std::mem::size_of::<ControlCommand>(),
            },
            pubsub: PubSubSettings {
                max_publishers: p.max_publishers,
                state_max_subscribers: p.state_max_subscribers,
                command_max_subscribers: p.command_max_subscribers,
                subscriber_max_buffer_size: p.subscriber_buffer,
                history_size: p.history_size,
                safe_overflow: p.safe_overflow,
            },
            iceoryx2: Iceoryx2Config {
                root_path,
                prefix,
                version: shm_transport::iceoryx2_version(),
            },
        })
    }

    /// Writes the file (mode 0600: it names the user's private root) atomically, through a
    /// temporary file renamed into place, so that a client polling for it never reads half.
    pub fn write(&self, path: &Path) -> Result<(), LoopError> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let fault = |e: std::io::Error| LoopError::Fault(format!("{}: {e}", path.display()));
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| LoopError::Fault(format!("{}: {e}", path.display())))?;
        let tmp = path.with_extension("json.tmp");
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(fault)?;
        f.write_all(text.as_bytes()).map_err(fault)?;
        f.write_all(b"\n").map_err(fault)?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(fault)
    }

    /// Writes `config/iceoryx2.toml` under `dir` with the root path and prefix: iceoryx2 reads
    /// `$PWD/config/iceoryx2.toml` first, so a client in any language started in `dir` gets
    /// this run's configuration without code (the C example relies on it).
    pub fn write_iceoryx2_toml(&self, dir: &Path) -> Result<PathBuf, LoopError> {
        let cfg = dir.join("config");
        let path = cfg.join("iceoryx2.toml");
        let fault = |e: std::io::Error| LoopError::Fault(format!("{}: {e}", path.display()));
        std::fs::create_dir_all(&cfg).map_err(fault)?;
        let text = format!(
            "# Written by hil-plant for run {}: this user's iceoryx2 root and prefix.\n[global]\nroot-path = {:?}\nprefix = {:?}\n",
            self.run_id, self.iceoryx2.root_path, self.iceoryx2.prefix
        );
        std::fs::write(&path, text).map_err(fault)?;
        Ok(path)
    }

    /// Reads a connection file.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }
}

fn type_name<T: shm_schema::ZeroCopySend>() -> String {
    // SAFETY: the payloads are repr(C) and their layout is pinned by shm-schema's layout test
    // and the generated bindings' layout test; the call only returns the derive's name.
    unsafe { <T as shm_schema::ZeroCopySend>::type_name() }.to_string()
}
