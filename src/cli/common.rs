//! Arguments and helpers shared by several subcommands.

use anyhow::Context;
use roep_sim::catalog::ObjectSet;
use roep_sim::generator::{held_out_classes, ClassFilter, Generator, GeneratorConfig, Holdout, Level, PairFilter};
use roep_sim::visibility::Thresholds;
use roep_sim::Catalog;
use std::path::PathBuf;

/// A seed: a non-negative integer.
pub fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| format!("`{s}` is not a seed: expected a non-negative integer such as 0 or 42"))
}

/// A count of at least one.
pub fn parse_count(s: &str) -> Result<u64, String> {
    match s.trim().parse::<u64>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a count: expected a positive integer")),
    }
}

/// A fraction in [0, 1].
pub fn parse_fraction(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a fraction: expected a number between 0 and 1")),
    }
}

/// How scenes are generated: object set, visibility thresholds, holdout pairs.
#[derive(clap::Args, Debug, Clone)]
pub struct WorldArgs {
    /// Objects in play: `thesis` (table 5.1's 21, comparable with the thesis) or `all`
    /// (appendix A's demo objects too).
    #[arg(long, default_value = "thesis")]
    pub objects: ObjectSet,
    /// Visible fraction at or above which an object counts as seen.
    #[arg(long, default_value = "0.5", value_parser = parse_fraction)]
    pub visible: f32,
    /// Visible fraction below which an object counts as occluded (type-3 scenes).
    #[arg(long, default_value = "0.25", value_parser = parse_fraction)]
    pub occluded: f32,
    /// Use a catalog file instead of the embedded one.
    #[arg(long, value_name = "TOML")]
    pub catalog: Option<PathBuf>,
    /// Table 5.5's holdout split: 21 or 42 cross-category pairs.
    #[arg(long, value_name = "21|42")]
    pub holdout: Option<usize>,
    /// Seed that picks the holdout pairs.
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub holdout_seed: u64,
    /// Classes held out of training entirely (comma-separated names, e.g. `pitcher,mug,dice`), as
    /// `roep train --holdout-class` held them.
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    pub holdout_class: Vec<String>,
    /// With --holdout: `test` uses only the held-out pairs, `train` never uses them. With
    /// --holdout-class: `test` draws only tables that involve a held-out class (asked about or
    /// on the table), `asked` only questions about one, `beside` only tables where one stands
    /// beside the object asked about, `train` never one.
    #[arg(long, default_value = "test", value_parser = ["test", "train", "asked", "beside"])]
    pub holdout_split: String,
}

impl WorldArgs {
    pub fn thresholds(&self) -> anyhow::Result<Thresholds> {
        let t = Thresholds { visible: self.visible, occluded: self.occluded };
        t.validate().map_err(anyhow::Error::msg)?;
        Ok(t)
    }

    /// The catalog: the embedded one, or the user's file (leaked: it lives for the process).
    pub fn catalog(&self) -> anyhow::Result<&'static Catalog> {
        match &self.catalog {
            None => Ok(Catalog::embedded()),
            Some(p) => {
                let c = Catalog::load(p).with_context(|| format!("loading the catalog {}", p.display()))?;
                Ok(Box::leak(Box::new(c)))
            }
        }
    }

    /// What the holdout flags select, for a report's set-up line: empty without them.
    pub fn describe_holdout(&self) -> String {
        let mut out = String::new();
        if let Some(n) = self.holdout {
            out += &format!(", {n} held-out pairs (seed {}, {} split)", self.holdout_seed, self.holdout_split);
        }
        if !self.holdout_class.is_empty() {
            out += &format!(", held-out classes {} ({} split)", self.holdout_class.join(", "), self.holdout_split);
        }
        out
    }

    /// The generator's settings, checked to draw every one of `levels`.
    pub fn generator_config(&self, catalog: &Catalog, levels: &[Level]) -> anyhow::Result<GeneratorConfig> {
        let pairs = match self.holdout {
            None => PairFilter::Any,
            Some(n) => {
                let h = Holdout::thesis(catalog, self.objects, n, self.holdout_seed)?;
                match self.holdout_split.as_str() {
                    "train" => PairFilter::Exclude(h),
                    "test" => PairFilter::Only(h),
                    other => anyhow::bail!("--holdout-split {other} applies to --holdout-class; held-out pairs split `test` or `train`"),
                }
            }
        };
        let classes = if self.holdout_class.is_empty() {
            if matches!(self.holdout_split.as_str(), "asked" | "beside") {
                anyhow::bail!("--holdout-split {} needs --holdout-class NAMES", self.holdout_split);
            }
            ClassFilter::Any
        } else {
            let held = held_out_classes(catalog, self.objects, &self.holdout_class)?;
            match self.holdout_split.as_str() {
                "train" => ClassFilter::Exclude(held),
                "asked" => ClassFilter::Asked(held),
                "beside" => ClassFilter::Beside(held),
                _ => ClassFilter::Involve(held),
            }
        };
        let config = GeneratorConfig { objects: self.objects, thresholds: self.thresholds()?, pairs, classes };
        let g = Generator::new(catalog, config.clone());
        for &level in levels {
            g.check_level(level).map_err(anyhow::Error::msg)?;
        }
        Ok(config)
    }
}

/// How the simulated robot moves between views.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// Jump between the 12 poses (the thesis's simulator).
    Teleport,
    /// Drive with the simulated base, LiDAR and locomotion controller; each view is taken from
    /// where the base really ended up.
    Drive,
}

/// Ends a command with this exit status after it has said why itself (a question roep does
/// not answer, say): `main` prints nothing more.
#[derive(Debug)]
pub struct Exit(pub u8);

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "exit status {}", self.0)
    }
}

impl std::error::Error for Exit {}

/// Set by the first SIGINT / SIGTERM.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// A flag set by the first SIGINT or SIGTERM, so that long work can finish what is in flight,
/// save what is done and exit; a second signal ends the process at once (exit 130).
pub fn stop_on_signals() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    use std::sync::atomic::Ordering;
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    #[cfg(unix)]
    {
        extern "C" fn on_signal(_: libc::c_int) {
            if STOP.swap(true, Ordering::SeqCst) {
                // SAFETY: _exit is async-signal-safe; the user asked twice.
                unsafe { libc::_exit(130) };
            }
        }
        // SAFETY: the handler only touches an atomic and calls _exit, both async-signal-safe.
        unsafe {
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        }
        let f = flag.clone();
        std::thread::spawn(move || loop {
            if STOP.load(Ordering::SeqCst) {
                f.store(true, Ordering::SeqCst);
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        });
    }
    flag
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename, so
/// that a reader (or a crash) never sees half a file.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let name = path.file_name().with_context(|| format!("{} names no file", path.display()))?;
    let tmp = dir.join(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut f, bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write()
        .inspect_err(|_| {
            std::fs::remove_file(&tmp).ok();
        })
        .with_context(|| format!("writing {}", path.display()))
}
