//! Packs the FMU: a zip holding `modelDescription.xml` (generated, see [`crate::variables`]) and
//! the shared library under `binaries/<platform tuple>/hev_plant.<ext>`, the layout of the FMI
//! 3.0 standard (section 2.5).

use std::io::Write;
use std::path::{Path, PathBuf};

use zip::write::SimpleFileOptions;

use crate::variables::{model_description_xml, MODEL_IDENTIFIER};

/// Why the FMU could not be packed.
#[derive(Debug)]
pub enum PackageError {
    /// The shared library is not where it was looked for.
    LibraryMissing(PathBuf),
    /// Reading the library or writing the FMU failed.
    Io(PathBuf, String),
}

impl std::fmt::Display for PackageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::LibraryMissing(p) => write!(
                f,
                "no FMU library at {}: build it with `cargo build --release -p hev-plant-fmu` \
                 (or give its path with --library)",
                p.display()
            ),
            Self::Io(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for PackageError {}

/// FMI 3.0 platform tuple of this build (`x86_64-linux`, `aarch64-darwin`, ...).
pub fn platform_tuple() -> String {
    let os = match std::env::consts::OS {
        "macos" => "darwin",
        o => o,
    };
    format!("{}-{os}", std::env::consts::ARCH)
}

/// File name the library has in cargo's target folder (`libhev_plant.so` on Linux).
pub fn built_library_name() -> String {
    format!(
        "{}{MODEL_IDENTIFIER}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Where the library is looked for beside a binary of the same build: the target folder or its
/// `deps`, whichever copy is newer (cargo leaves the one built as a dependency in `deps` only).
pub fn library_beside(exe_dir: &Path) -> PathBuf {
    let name = built_library_name();
    let direct = exe_dir.join(&name);
    let deps = exe_dir.join("deps").join(&name);
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    match (mtime(&direct), mtime(&deps)) {
        (Some(a), Some(b)) if b > a => deps,
        (None, Some(_)) => deps,
        _ => direct,
    }
}

/// Writes the FMU to `out` from the shared library at `library`, built for this platform.
pub fn write_fmu(library: &Path, out: &Path) -> Result<(), PackageError> {
    write_fmu_for(library, &platform_tuple(), out)
}

/// Writes the FMU to `out` from a shared library built for `platform` (an FMI 3.0 platform
/// tuple such as `aarch64-linux`, `x86_64-windows`, `aarch64-darwin`); the binary keeps the
/// library's extension.
pub fn write_fmu_for(library: &Path, platform: &str, out: &Path) -> Result<(), PackageError> {
    if !library.is_file() {
        return Err(PackageError::LibraryMissing(library.to_path_buf()));
    }
    let lib =
        std::fs::read(library).map_err(|e| PackageError::Io(library.into(), e.to_string()))?;
    let io = |e: &dyn std::fmt::Display| PackageError::Io(out.to_path_buf(), e.to_string());
    let file = std::fs::File::create(out).map_err(|e| io(&e))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("modelDescription.xml", opts)
        .map_err(|e| io(&e))?;
    zip.write_all(model_description_xml().as_bytes())
        .map_err(|e| io(&e))?;
    let ext = library
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let bin = format!("binaries/{platform}/{MODEL_IDENTIFIER}{ext}");
    zip.start_file(bin, opts.unix_permissions(0o755))
        .map_err(|e| io(&e))?;
    zip.write_all(&lib).map_err(|e| io(&e))?;
    zip.finish().map_err(|e| io(&e))?;
    Ok(())
}
