//! One live process per run id and role: a lock file per run, taken with `flock` at start-up.
//!
//! `hil-plant` locks `<tmp>/hil-runs-<uid>/<run-id>.lock` and `hil-controller`
//! `<run-id>.controller.lock` before opening any shared-memory service, and write their process
//! id into it. A second process of the same role and run id finds the lock held and is refused
//! at once, naming the holder's pid. The kernel releases a `flock` when its holder dies, however
//! it dies, so a run id works again right after a crash; the files themselves stay (removing
//! them would race with the next run taking them). Only start-up touches the lock: the 1 ms step
//! never does.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::PathBuf;
use std::time::Duration;

/// Which process of a run holds a lock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// hil-plant.
    Plant,
    /// hil-controller.
    Controller,
}

impl Role {
    /// The binary's name.
    pub fn binary(self) -> &'static str {
        match self {
            Role::Plant => "hil-plant",
            Role::Controller => "hil-controller",
        }
    }

    fn suffix(self) -> &'static str {
        match self {
            Role::Plant => "lock",
            Role::Controller => "controller.lock",
        }
    }
}

/// Why a lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds it.
    #[error("run id '{run_id}' is in use by {} pid {}", .role.binary(), .pid.map_or("unknown".to_string(), |p| p.to_string()))]
    InUse {
        /// The run id.
        run_id: String,
        /// Whose lock.
        role: Role,
        /// The holder's pid, as written in the file.
        pid: Option<u32>,
    },
    /// The lock file could not be created or locked.
    #[error("run lock {path}: {detail}")]
    Io {
        /// The lock file.
        path: String,
        /// What failed.
        detail: String,
    },
}

/// The directory of the lock files: `<tmp>/hil-runs-<uid>`.
pub fn lock_dir() -> PathBuf {
    // SAFETY: getuid has no failure mode and touches no memory.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("hil-runs-{uid}"))
}

/// The lock file of `run_id` for `role`.
pub fn lock_path(run_id: &str, role: Role) -> PathBuf {
    lock_dir().join(format!("{run_id}.{}", role.suffix()))
}

/// A held run lock; released when dropped or when the process ends.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// The lock file's path.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

fn try_flock(f: &File, op: libc::c_int) -> std::io::Result<bool> {
    // SAFETY: flock on an open file descriptor owned by `f`.
    let r = unsafe { libc::flock(f.as_raw_fd(), op | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

fn read_pid(f: &mut File) -> Option<u32> {
    // The holder writes its pid right after locking: give it a moment.
    for _ in 0..20 {
        let mut s = String::new();
        if f.seek(SeekFrom::Start(0)).is_ok() && f.read_to_string(&mut s).is_ok() {
            if let Ok(p) = s.trim().parse() {
                return Some(p);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// Takes the lock of `run_id` for `role`, writing this process's pid into it; refused with
/// [`LockError::InUse`] while a live process holds it.
pub fn acquire(run_id: &str, role: Role) -> Result<RunLock, LockError> {
    let path = lock_path(run_id, role);
    let io = |e: std::io::Error| LockError::Io {
        path: path.display().to_string(),
        detail: e.to_string(),
    };
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(lock_dir())
        .map_err(io)?;
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(&path)
        .map_err(io)?;
    // A prober (`holder`) holds the lock for microseconds: retry briefly before refusing.
    let mut locked = false;
    for _ in 0..5 {
        if try_flock(&file, libc::LOCK_EX).map_err(io)? {
            locked = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if !locked {
        return Err(LockError::InUse {
            run_id: run_id.to_string(),
            role,
            pid: read_pid(&mut file),
        });
    }
    file.set_len(0).map_err(io)?;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    file.flush().map_err(io)?;
    Ok(RunLock { _file: file, path })
}

/// The pid of the live process holding `run_id`'s lock for `role`, if one does (Some(None):
/// held, but the pid could not be read).
pub fn holder(run_id: &str, role: Role) -> Option<Option<u32>> {
    let mut file = File::open(lock_path(run_id, role)).ok()?;
    match try_flock(&file, libc::LOCK_SH) {
        Ok(true) => {
            // SAFETY: unlock of the descriptor just locked.
            unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_UN) };
            None
        }
        Ok(false) => Some(read_pid(&mut file)),
        Err(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_run_id_is_refused_naming_the_pid_and_freed_on_drop() {
        let id = format!("unit-lock-{}", std::process::id());
        let lock = acquire(&id, Role::Plant).expect("first lock");
        assert_eq!(holder(&id, Role::Plant), Some(Some(std::process::id())));
        // flock locks belong to the open file description: a second open is refused.
        let e = acquire(&id, Role::Plant).expect_err("second lock refused");
        assert_eq!(
            e.to_string(),
            format!(
                "run id '{id}' is in use by hil-plant pid {}",
                std::process::id()
            )
        );
        assert!(holder(&id, Role::Controller).is_none());
        drop(lock);
        assert_eq!(holder(&id, Role::Plant), None);
        let again = acquire(&id, Role::Plant).expect("free again");
        let _ = std::fs::remove_file(again.path());
    }
}
