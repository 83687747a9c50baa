//! Two "I am about to block" flags shared by a run's plant and controller, so that a sender
//! notifies (one syscall) only when its peer really sleeps on the event.
//!
//! A waiter raises its flag, re-checks for a sample and only then blocks; a sender publishes,
//! then reads the peer's flag and notifies if it is raised. With a sequentially consistent fence
//! on both sides (the store-then-load pattern of Dekker's algorithm) at least one of them sees
//! the other: either the waiter finds the sample or the sender sees the flag, so no wake-up is
//! lost, and a peer that polls costs the sender no system call.
//!
//! The flags live in a 128-byte file `<root>/runs/<run prefix>.wake` (0600, inside the
//! user's 0700 root, opened without following symlinks), mapped shared by both processes; each
//! flag has its own cache line. The plant creates it before it publishes the run's prefix and
//! removes it when it ends.

use std::fs::OpenOptions;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::PathBuf;
use std::sync::atomic::{fence, AtomicU32, Ordering};

use crate::endpoint::Side;
use crate::TransportError;

/// Size of the mapping: one 64-byte line per side.
const LEN: usize = 128;

/// The mapped flags of one run.
#[derive(Debug)]
pub struct WakeFlags {
    ptr: *mut u8,
    /// The file, removed on drop when this side created it.
    owned: Option<PathBuf>,
}

// SAFETY: the mapping is only accessed through atomics; it is valid until drop.
unsafe impl Send for WakeFlags {}

/// `<root>/runs/<prefix>.wake`.
pub fn wake_path(prefix: &str) -> PathBuf {
    crate::userconf::runs_dir().join(format!("{prefix}.wake"))
}

fn map(file: &std::fs::File, path: &std::path::Path) -> Result<*mut u8, TransportError> {
    // SAFETY: a shared read-write mapping of LEN bytes of an open file of at least LEN bytes.
    let p = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            LEN,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            file.as_raw_fd(),
            0,
        )
    };
    if p == libc::MAP_FAILED {
        return Err(TransportError::Config(format!(
            "mapping {}: {}",
            path.display(),
            std::io::Error::last_os_error()
        )));
    }
    Ok(p.cast())
}

impl WakeFlags {
    /// Creates the flags of the run with `prefix` (the plant), both lowered.
    pub fn create(prefix: &str) -> Result<Self, TransportError> {
        let path = wake_path(prefix);
        let io = |e: std::io::Error| TransportError::Config(format!("{}: {e}", path.display()));
        let _ = std::fs::remove_file(&path);
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io)?;
        f.set_len(LEN as u64).map_err(io)?;
        let ptr = map(&f, &path)?;
        Ok(Self {
            ptr,
            owned: Some(path),
        })
    }

    /// Opens the flags of the run with `prefix` (the controller). The file must be this user's,
    /// 0600 and of the right size.
    pub fn open(prefix: &str) -> Result<Self, TransportError> {
        let path = wake_path(prefix);
        let io = |e: std::io::Error| TransportError::Config(format!("{}: {e}", path.display()));
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io)?;
        let m = f.metadata().map_err(io)?;
        // SAFETY: getuid has no failure mode.
        let uid = unsafe { libc::getuid() };
        if !m.is_file() || m.uid() != uid || m.mode() & 0o077 != 0 || m.len() != LEN as u64 {
            return Err(TransportError::Config(format!(
                "{}: not this user's 0600 {LEN}-byte wake file (uid {}, mode {:04o}, {} bytes)",
                path.display(),
                m.uid(),
                m.mode() & 0o7777,
                m.len()
            )));
        }
        let ptr = map(&f, &path)?;
        Ok(Self { ptr, owned: None })
    }

    fn word(&self, side: Side, index: usize) -> &AtomicU32 {
        let off = match side {
            Side::Plant => 0,
            Side::Controller => 64,
        } + 4 * index;
        // SAFETY: the mapping is LEN bytes, page-aligned, alive while self is; offsets 0, 4, 64
        // and 68 are 4-byte aligned and inside it; only atomics touch it.
        unsafe { &*(self.ptr.add(off) as *const AtomicU32) }
    }

    fn flag(&self, side: Side) -> &AtomicU32 {
        self.word(side, 0)
    }

    /// `side` says it raises its flag before every block. A peer that never says so (a client
    /// written elsewhere, blocking on the event without these flags) is notified after every
    /// send instead.
    pub fn announce(&self, side: Side) {
        self.word(side, 1).store(1, Ordering::SeqCst);
    }

    /// Whether `side` announced that it raises its flag.
    pub fn announced(&self, side: Side) -> bool {
        self.word(side, 1).load(Ordering::SeqCst) == 1
    }

    /// `side` is about to block (raised) or has stopped blocking (lowered). Raising is followed
    /// by a full fence, so the caller's next look for a sample is ordered after it.
    #[inline]
    pub fn set_blocking(&self, side: Side, blocking: bool) {
        self.flag(side).store(blocking as u32, Ordering::SeqCst);
        if blocking {
            fence(Ordering::SeqCst);
        }
    }

    /// Whether `side` may be blocked: called by the other side after it published.
    #[inline]
    pub fn is_blocking(&self, side: Side) -> bool {
        fence(Ordering::SeqCst);
        self.flag(side).load(Ordering::SeqCst) != 0
    }
}

impl Drop for WakeFlags {
    fn drop(&mut self) {
        // SAFETY: unmapping the mapping made in create/open, once.
        unsafe { libc::munmap(self.ptr.cast(), LEN) };
        if let Some(p) = &self.owned {
            let _ = std::fs::remove_file(p);
        }
    }
}
