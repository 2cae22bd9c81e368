//! Where roep finds the files `scripts/setup.sh` installs and the repository commits (the
//! `.venv` wheels, models, prompts): an environment variable naming the file, else the
//! repository found from the running executable's own location.
//!
//! The working directory is never searched. A `.venv` or `vision/models` planted in a parent of
//! wherever the user happens to stand (a shared temporary directory, say) would otherwise be
//! loaded, and for native code that means running a stranger's code inside roep.
//! [`check_trusted`] adds the checks for native libraries: the file and every directory above it
//! must not be writable by other users.
#![warn(missing_docs)]

use std::path::{Path, PathBuf};

/// Directories that may hold a repository-relative path, nearest first: the running
/// executable's directory and its ancestors (so `target/release/roep` and the test binaries in
/// `target/debug/deps` find the repository root), then the repository this crate was built in
/// (a fixed path compiled into the binary, for builds whose target directory lies elsewhere).
pub fn roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    let mut push_ancestors = |start: &Path| {
        for a in start.ancestors() {
            if !roots.iter().any(|r| r == a) {
                roots.push(a.to_path_buf());
            }
        }
    };
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        push_ancestors(&dir);
    }
    if let Some(repo) = build_repository() {
        push_ancestors(&repo);
    }
    roots
}

/// Only the executable's directory and its ancestors: where native code may come from.
pub fn executable_roots() -> Vec<PathBuf> {
    std::env::current_exe().ok().and_then(|e| e.parent().map(|d| d.ancestors().map(Path::to_path_buf).collect())).unwrap_or_default()
}

/// The repository this crate was compiled in, when it still exists.
fn build_repository() -> Option<PathBuf> {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().filter(|p| p.is_dir()).map(Path::to_path_buf)
}

/// The directory `$env` names, else the first `root/rel` of [`roots`] that holds `marker`.
/// `Err` lists the places tried, nearest first.
pub fn find_dir(env: &str, rel: &Path, marker: &str) -> Result<PathBuf, Vec<PathBuf>> {
    if let Some(p) = std::env::var_os(env).filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let tried: Vec<PathBuf> = roots().into_iter().map(|r| r.join(rel)).collect();
    tried.iter().find(|d| d.join(marker).is_file()).cloned().ok_or(tried)
}

/// Python site-packages directories of `root/.venv` (`lib*/python3*/site-packages`).
pub fn venv_site_packages(root: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for lib in ["lib", "lib64"] {
        let Ok(entries) = std::fs::read_dir(root.join(".venv").join(lib)) else { continue };
        let mut pys: Vec<PathBuf> = entries
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
            .map(|e| e.path().join("site-packages"))
            .filter(|p| p.is_dir())
            .collect();
        pys.sort();
        for p in pys {
            if !found.contains(&p) {
                found.push(p);
            }
        }
    }
    found
}

/// Why a file may not be loaded as native code.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Untrusted {
    /// The file, or a directory above it, fails a check.
    #[error("{path}: {reason}")]
    Unsafe {
        /// The file or directory that failed the check (resolved through symbolic links once it could be).
        path: PathBuf,
        /// What is wrong with it, in words (e.g. "writable by group or others (mode 666)").
        reason: String,
    },
}

/// Checks that `path` is a regular file that only its owner (root or this user) can change:
/// the file and every directory above it are owned by root or by the effective user and are
/// not writable by group or others (a world-writable directory with the sticky bit, such as
/// `/tmp`, is allowed: others cannot replace what is in it). Symbolic links are followed first,
/// so the checks apply to the file that would really be loaded.
#[cfg(unix)]
pub fn check_trusted(path: &Path) -> Result<PathBuf, Untrusted> {
    use std::os::unix::fs::MetadataExt;
    let unsafe_ = |p: &Path, reason: String| Untrusted::Unsafe { path: p.to_path_buf(), reason };
    let real = std::fs::canonicalize(path).map_err(|e| unsafe_(path, format!("cannot resolve it: {e}")))?;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    let meta = std::fs::metadata(&real).map_err(|e| unsafe_(&real, format!("cannot read its metadata: {e}")))?;
    if !meta.is_file() {
        return Err(unsafe_(&real, "not a regular file".into()));
    }
    let owner_ok = |uid: u32| uid == 0 || uid == me;
    if !owner_ok(meta.uid()) {
        return Err(unsafe_(&real, format!("owned by uid {}, not by root or by this user (uid {me})", meta.uid())));
    }
    if meta.mode() & 0o022 != 0 {
        return Err(unsafe_(&real, format!("writable by group or others (mode {:o})", meta.mode() & 0o7777)));
    }
    for dir in real.ancestors().skip(1) {
        let m = std::fs::metadata(dir).map_err(|e| unsafe_(dir, format!("cannot read its metadata: {e}")))?;
        let sticky = m.mode() & 0o1000 != 0;
        if !owner_ok(m.uid()) {
            return Err(unsafe_(dir, format!("a directory above the library is owned by uid {}, not by root or by this user", m.uid())));
        }
        if m.mode() & 0o022 != 0 && !sticky {
            return Err(unsafe_(
                dir,
                format!("a directory above the library is writable by group or others (mode {:o})", m.mode() & 0o7777),
            ));
        }
    }
    Ok(real)
}

/// On platforms without Unix permissions only the file's existence is checked.
#[cfg(not(unix))]
pub fn check_trusted(path: &Path) -> Result<PathBuf, Untrusted> {
    std::fs::canonicalize(path).map_err(|e| Untrusted::Unsafe { path: path.to_path_buf(), reason: format!("cannot resolve it: {e}") })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_working_directory_is_not_a_root() {
        let dir = tempfile::tempdir().unwrap();
        std::env::set_current_dir(dir.path()).unwrap();
        let roots = roots();
        assert!(!roots.iter().any(|r| r == dir.path()), "{roots:?}");
        // The test binary's own repository is found from the executable.
        assert!(roots.iter().any(|r| r.join("Cargo.toml").is_file() && r.join("locate").is_dir()), "{roots:?}");
    }

    #[cfg(unix)]
    #[test]
    fn files_others_can_write_are_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let lib = dir.path().join("libx.so");
        std::fs::write(&lib, b"\x7fELF").unwrap();
        std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(check_trusted(&lib).is_ok());
        std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o666)).unwrap();
        let e = check_trusted(&lib).unwrap_err().to_string();
        assert!(e.contains("writable by group or others"), "{e}");
        std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o644)).unwrap();
        // A world-writable directory without the sticky bit lets anyone swap the file.
        let sub = dir.path().join("open");
        std::fs::create_dir(&sub).unwrap();
        std::fs::set_permissions(&sub, std::fs::Permissions::from_mode(0o777)).unwrap();
        let inner = sub.join("liby.so");
        std::fs::write(&inner, b"\x7fELF").unwrap();
        std::fs::set_permissions(&inner, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = check_trusted(&inner).unwrap_err().to_string();
        assert!(e.contains("directory above"), "{e}");
        std::fs::set_permissions(&sub, std::fs::Permissions::from_mode(0o1777)).unwrap();
        assert!(check_trusted(&inner).is_ok());
        // A link is judged by what it points to.
        let link = dir.path().join("link.so");
        std::os::unix::fs::symlink(&lib, &link).unwrap();
        assert_eq!(check_trusted(&link).unwrap(), std::fs::canonicalize(&lib).unwrap());
    }

    #[test]
    fn venv_site_packages_lists_python3_directories() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join(".venv/lib/python3.11/site-packages")).unwrap();
        std::fs::create_dir_all(dir.path().join(".venv/lib/other")).unwrap();
        assert_eq!(venv_site_packages(dir.path()), [dir.path().join(".venv/lib/python3.11/site-packages")]);
    }
}
