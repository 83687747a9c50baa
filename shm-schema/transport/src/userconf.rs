//! The iceoryx2 configuration of this process: built in code, private to the user who runs.
//!
//! iceoryx2's own `Config::global_config()` reads `./config/iceoryx2.toml` from the working
//! directory (then the home directory, then /etc) and otherwise puts everything under the
//! shared root `/tmp/iceoryx2` with the shared-memory prefix `iox2_`, so another local user
//! could block or join a run. [`user_config`] reads no file: its root is
//! `$XDG_RUNTIME_DIR/iceoryx2` when that directory is set, absolute and the user's own
//! (a directory owned by this uid, no group or other permission bits), otherwise
//! `/tmp/iceoryx2-<uid>`; the root is created with mode 0700 if missing and refused when it
//! is a symlink, not a directory, owned by another uid or open to group or others. The
//! shared-memory names in /dev/shm get the prefix `iox2_<uid>_`, so two users' segments cannot
//! collide. Every node, the stale-resource listing and cleanup use it.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path as StdPath, PathBuf};
use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path, SemanticString};

use crate::TransportError;

fn uid() -> u32 {
    // SAFETY: getuid has no failure mode and touches no memory.
    unsafe { libc::getuid() }
}

/// The prefix of this user's iceoryx2 shared-memory names in /dev/shm: `iox2_<uid>_`.
pub fn user_prefix() -> String {
    format!("iox2_{}_", uid())
}

/// True when `p` is a directory (not a symlink) owned by `uid` with no group or other bits.
fn private_dir(p: &StdPath, uid: u32) -> bool {
    match std::fs::symlink_metadata(p) {
        Ok(m) => m.file_type().is_dir() && m.uid() == uid && m.mode() & 0o077 == 0,
        Err(_) => false,
    }
}

/// Where this user's iceoryx2 root goes: under $XDG_RUNTIME_DIR when that is the user's own
/// private directory, otherwise `/tmp/iceoryx2-<uid>`.
pub fn user_root_path() -> PathBuf {
    let uid = uid();
    if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR") {
        let x = PathBuf::from(x);
        if x.is_absolute() && private_dir(&x, uid) {
            return x.join("iceoryx2");
        }
    }
    PathBuf::from(format!("/tmp/iceoryx2-{uid}"))
}

/// Creates `root` with mode 0700 if missing, then checks that it is a directory (not a
/// symlink) owned by `uid` with no group or other permission bits.
fn ensure_private_root(root: &StdPath, uid: u32) -> Result<(), String> {
    match std::fs::DirBuilder::new().mode(0o700).create(root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(format!(
                "iceoryx2 root {}: cannot create it: {e}",
                root.display()
            ))
        }
    }
    let m = std::fs::symlink_metadata(root)
        .map_err(|e| format!("iceoryx2 root {}: {e}", root.display()))?;
    let kind = if m.file_type().is_symlink() {
        Some("a symlink")
    } else if !m.file_type().is_dir() {
        Some("not a directory")
    } else {
        None
    };
    let mode = m.mode() & 0o7777;
    if kind.is_some() || m.uid() != uid || mode & 0o077 != 0 {
        return Err(format!(
            "iceoryx2 root {} is not ours{}: owned by uid {}, mode {mode:04o} (this process \
             runs as uid {uid} and needs a directory of its own with mode 0700); remove it or \
             set XDG_RUNTIME_DIR to a private directory of this user",
            root.display(),
            kind.map(|k| format!(" ({k})")).unwrap_or_default(),
            m.uid(),
        ));
    }
    Ok(())
}

fn build() -> Result<Config, String> {
    let uid = uid();
    let root = user_root_path();
    ensure_private_root(&root, uid)?;
    let mut root_s = root.to_string_lossy().into_owned();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    let root_path = Path::new(root_s.as_bytes())
        .map_err(|e| format!("iceoryx2 root {root_s}: not a usable path: {e:?}"))?;
    let prefix = user_prefix();
    let prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| format!("iceoryx2 prefix {prefix}: {e:?}"))?;
    let mut config = Config::default();
    config.global.set_root_path(&root_path);
    config.global.prefix = prefix;
    Ok(config)
}

/// Closes this user's iceoryx2 global management segment (`/dev/shm/iox2_<uid>_*.global_mgmt`,
/// a node counter) to group and others. iceoryx2 0.10 creates it with mode 0666 whatever the
/// caller wants; it persists, so after the first node of a user it stays 0600. Only regular
/// files owned by this uid are touched. Returns how many were changed.
pub fn close_global_mgmt_segment() -> usize {
    let uid = uid();
    let prefix = user_prefix();
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    let mut changed = 0;
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with(&prefix) || !name.ends_with(".global_mgmt") {
            continue;
        }
        let Ok(m) = std::fs::symlink_metadata(e.path()) else {
            continue;
        };
        if !m.file_type().is_file() || m.uid() != uid || m.mode() & 0o077 == 0 {
            continue;
        }
        let p = std::fs::Permissions::from_mode(m.mode() & 0o700);
        if std::fs::set_permissions(e.path(), p).is_ok() {
            changed += 1;
        }
    }
    changed
}

/// This user's iceoryx2 configuration (see the module documentation), built once per process.
/// Never reads a configuration file. An error names the root, its owner and mode.
pub fn user_config() -> Result<&'static Config, TransportError> {
    static CONFIG: OnceLock<Result<Config, String>> = OnceLock::new();
    CONFIG
        .get_or_init(build)
        .as_ref()
        .map_err(|e| TransportError::Config(e.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "userconf-test-{}-{name}-{}",
            std::process::id(),
            crate::clock::now_ns()
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_missing_root_is_created_0700_and_accepted_again() {
        let d = scratch("missing");
        let root = d.join("root");
        ensure_private_root(&root, uid()).unwrap();
        let m = std::fs::symlink_metadata(&root).unwrap();
        assert_eq!(m.mode() & 0o777, 0o700);
        ensure_private_root(&root, uid()).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_open_root_a_symlink_or_a_foreign_owner_is_refused_naming_owner_and_mode() {
        let d = scratch("bad");
        let open = d.join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private_root(&open, uid()).unwrap_err();
        assert!(e.contains("not ours") && e.contains("mode 0777"), "{e}");
        assert!(e.contains(&format!("owned by uid {}", uid())), "{e}");

        let link = d.join("link");
        let target = d.join("target");
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&target)
            .unwrap();
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = ensure_private_root(&link, uid()).unwrap_err();
        assert!(e.contains("symlink"), "{e}");

        let e = ensure_private_root(&target, uid() + 1).unwrap_err();
        assert!(e.contains("not ours"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_config_has_a_per_user_root_and_prefix() {
        let c = user_config().unwrap();
        assert_eq!(c.global.prefix.to_string(), user_prefix());
        let root = c.global.root_path().to_string();
        assert!(
            root.starts_with(&user_root_path().to_string_lossy().into_owned()),
            "{root}"
        );
    }
}
