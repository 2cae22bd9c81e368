//! The scenario files a client may put on the table, by name: the directory's `*.toml` files,
//! read when the server starts. A client names a scenario; it never gives a path, so it can
//! read and load nothing else.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::ServeError;
use crate::tools::MAX_NAME_CHARS;

/// Scenario files by name (the file stem).
#[derive(Debug, Clone, Default)]
pub struct Scenarios {
    files: BTreeMap<String, PathBuf>,
}

/// A scenario file's size limit: the three shipped are under 1 KiB.
pub const MAX_SCENARIO_BYTES: u64 = 64 * 1024;

impl Scenarios {
    /// The `*.toml` files in `dir` whose stems are plain names (letters, digits, `_`, `-`).
    pub fn from_dir(dir: &Path) -> Result<Self, ServeError> {
        let entries = std::fs::read_dir(dir).map_err(|source| ServeError::Io { what: format!("reading {}", dir.display()), source })?;
        let mut files = BTreeMap::new();
        for e in entries.flatten() {
            let path = e.path();
            let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else { continue };
            if path.extension().and_then(|x| x.to_str()) == Some("toml") && plain(stem) && path.is_file() {
                files.insert(stem.to_string(), path);
            }
        }
        Ok(Scenarios { files })
    }

    /// The repository's `scenarios/` (or `$ROEP_SCENARIOS`), found from the executable, never
    /// from the working directory.
    pub fn shipped_dir() -> Result<PathBuf, ServeError> {
        roep_locate::find_dir("ROEP_SCENARIOS", Path::new("scenarios"), "table_a1_1.toml").map_err(|tried| ServeError::Io {
            what: format!("finding the scenarios (tried {})", tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")),
            source: std::io::ErrorKind::NotFound.into(),
        })
    }

    /// The names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.files.keys().map(String::as_str)
    }

    /// The file `name` stands for: `table_a1_2`, `table_a1_2.toml` or `scenarios/table_a1_2.toml`.
    pub fn find(&self, name: &str) -> Option<&Path> {
        let stem = name.strip_prefix("scenarios/").unwrap_or(name);
        let stem = stem.strip_suffix(".toml").unwrap_or(stem);
        self.files.get(stem).map(PathBuf::as_path)
    }

    /// The text of the scenario `name`.
    pub fn read(&self, name: &str) -> Option<std::io::Result<String>> {
        let path = self.find(name)?;
        Some(std::fs::metadata(path).and_then(|m| {
            if m.len() > MAX_SCENARIO_BYTES {
                return Err(std::io::Error::other(format!("{} is over {MAX_SCENARIO_BYTES} bytes", path.display())));
            }
            std::fs::read_to_string(path)
        }))
    }
}

fn plain(name: &str) -> bool {
    !name.is_empty() && name.len() <= MAX_NAME_CHARS && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_in_the_directory_are_found() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("table_a1_2.toml"), "title = 'x'").unwrap();
        std::fs::write(dir.path().join("notes.txt"), "").unwrap();
        std::fs::write(dir.path().join("odd name.toml"), "").unwrap();
        let s = Scenarios::from_dir(dir.path()).unwrap();
        assert_eq!(s.names().collect::<Vec<_>>(), ["table_a1_2"]);
        for name in ["table_a1_2", "table_a1_2.toml", "scenarios/table_a1_2.toml"] {
            assert!(s.find(name).is_some(), "{name}");
        }
        for name in ["../table_a1_2", "/etc/passwd", "notes", "odd name", "scenarios/../table_a1_2.toml"] {
            assert!(s.find(name).is_none(), "{name}");
        }
        assert_eq!(s.read("table_a1_2").unwrap().unwrap(), "title = 'x'");
    }
}
