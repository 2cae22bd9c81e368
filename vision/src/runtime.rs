//! ONNX Runtime, loaded once from the shared library that scripts/setup.sh installs.
//!
//! `ort` panics at its first call when it cannot load the library, so the path is found and
//! checked here first and a missing library becomes a [`VisionError`] that says what to run.
//! Any ONNX detector in this crate (OWL-ViT now, the project's trained detector later) builds
//! its sessions through [`session`].

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{TensorElementType, ValueType};

use crate::error::VisionError;

/// Environment variable that names the ONNX Runtime shared library explicitly.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// Directories that may hold a repository-relative path (see [`roep_locate::roots`]: the
/// executable's directory and its ancestors, never the working directory).
pub fn search_roots() -> Vec<PathBuf> {
    roep_locate::roots()
}

/// A directory named by the environment variable `env`, else the first `rel` under
/// [`search_roots`] that holds `marker`. `Err` lists the places tried, first the nearest.
pub fn locate_dir(env: &str, rel: &Path, marker: &str) -> Result<PathBuf, Vec<PathBuf>> {
    roep_locate::find_dir(env, rel, marker)
}

/// Candidate library files under `root/.venv/lib/python3*/site-packages/onnxruntime/capi/`,
/// newest version first.
fn venv_candidates(root: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(pys) = std::fs::read_dir(root.join(".venv").join("lib")) else {
        return found;
    };
    for py in pys.flatten() {
        if !py.file_name().to_string_lossy().starts_with("python3") {
            continue;
        }
        let capi = py.path().join("site-packages").join("onnxruntime").join("capi");
        let Ok(files) = std::fs::read_dir(&capi) else {
            continue;
        };
        for f in files.flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            let dylib = name.starts_with("libonnxruntime.") && name.ends_with(".dylib");
            if name.starts_with("libonnxruntime.so") || dylib {
                found.push(f.path());
            }
        }
    }
    // `libonnxruntime.so.1.32.0` sorts after `libonnxruntime.so.1.31.1`; compare versions numerically.
    found.sort_by_key(|p| {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        std::cmp::Reverse(name.split('.').filter_map(|s| s.parse::<u32>().ok()).collect::<Vec<_>>())
    });
    found
}

/// The ONNX Runtime shared library: `$ORT_DYLIB_PATH` if set, else the onnxruntime wheel in
/// the `.venv` of the repository found from the executable's own location (never from the
/// working directory: a `.venv` planted above it would run its code inside roep). Either way
/// the file must pass [`roep_locate::check_trusted`]. Errors name every path tried.
pub fn locate_library() -> Result<PathBuf, VisionError> {
    let trusted = |p: &Path| roep_locate::check_trusted(p).map_err(|e| VisionError::RuntimeUntrusted { reason: e.to_string() });
    if let Some(p) = std::env::var_os(ORT_DYLIB_ENV).filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            // Canonical, so ort never has to resolve it against the executable's directory.
            trusted(&p)
        } else {
            Err(VisionError::RuntimeNotFound { tried: format!("{}={} (not a file)", ORT_DYLIB_ENV, p.display()) })
        };
    }
    let roots = roep_locate::executable_roots();
    for root in &roots {
        if let Some(p) = venv_candidates(root).into_iter().find(|p| p.is_file()) {
            return trusted(&p);
        }
    }
    let tried: Vec<String> =
        roots.iter().map(|r| format!("{}/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*", r.display())).collect();
    Err(VisionError::RuntimeNotFound { tried: format!("${ORT_DYLIB_ENV} unset; {}", tried.join(", ")) })
}

static ENVIRONMENT: OnceLock<Result<(ort::environment::Environment, PathBuf), VisionError>> = OnceLock::new();

/// Loads ONNX Runtime once per process and returns the library path it came from.
pub fn init() -> Result<&'static Path, VisionError> {
    environment().map(|(_, p)| p.as_path())
}

fn environment() -> Result<&'static (ort::environment::Environment, PathBuf), VisionError> {
    let r = ENVIRONMENT.get_or_init(|| {
        let path = locate_library()?;
        let builder = ort::init_from(&path).map_err(|e| VisionError::RuntimeLoad { path: path.clone(), reason: e.to_string() })?;
        let env =
            builder.with_name("roep-vision").build().map_err(|e| VisionError::RuntimeLoad { path: path.clone(), reason: e.to_string() })?;
        tracing::info!(library = %path.display(), "ONNX Runtime loaded");
        Ok((env, path))
    });
    r.as_ref().map_err(Clone::clone)
}

/// How to run a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RuntimeOptions {
    /// Threads for the operators inside one inference (ONNX Runtime's intra-op pool).
    pub threads: usize,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions { threads: 2 }
    }
}

/// An inference session for the model at `path`, with a clear error for a missing,
/// unreadable or malformed file.
pub fn session(path: &Path, options: RuntimeOptions) -> Result<Session, VisionError> {
    let fix = "export the model with `optimum-cli export onnx` (see vision/README.md) or pass the right --model-dir";
    if !path.exists() {
        return Err(VisionError::ModelFile { path: path.into(), reason: "no such file".into(), fix: fix.into() });
    }
    if !path.is_file() {
        return Err(VisionError::ModelFile { path: path.into(), reason: "not a regular file".into(), fix: fix.into() });
    }
    let bytes = std::fs::read(path).map_err(|e| VisionError::ModelFile {
        path: path.into(),
        reason: format!("cannot read it: {e}"),
        fix: "check the file's permissions".into(),
    })?;
    let (env, _) = environment()?;
    let model_err = |reason: String| VisionError::ModelFile {
        path: path.into(),
        reason,
        fix: "is it an ONNX model? re-export it with `optimum-cli export onnx` (vision/README.md)".into(),
    };
    let builder = Session::builder(env).map_err(|e| model_err(format!("cannot create a session: {e}")))?;
    let configure = |e: ort::Error<_>| model_err(format!("cannot configure the session: {e}"));
    let mut builder = builder
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(configure)?
        .with_intra_threads(options.threads.max(1))
        .map_err(configure)?
        .with_inter_threads(1)
        .map_err(configure)?;
    builder.commit_from_memory(&bytes).map_err(|e| model_err(format!("ONNX Runtime rejected it: {e}")))
}

/// The element type and shape an input or output must have; `None` dims accept anything.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Input or output name in the graph, e.g. `pixel_values`.
    pub name: &'static str,
    /// Element type it must have, e.g. float32.
    pub elem: TensorElementType,
    /// Required size of each dimension; the length is the rank, `None` accepts any size.
    pub dims: Vec<Option<i64>>,
}

impl TensorSpec {
    /// A spec for the outlet `name`; `None` in `dims` accepts any size there.
    pub fn new(name: &'static str, elem: TensorElementType, dims: &[Option<i64>]) -> Self {
        TensorSpec { name, elem, dims: dims.to_vec() }
    }
    fn describe(&self) -> String {
        let dims: Vec<String> = self.dims.iter().map(|d| d.map_or("?".into(), |d| d.to_string())).collect();
        format!("`{}` {} [{}]", self.name, elem_name(self.elem), dims.join(","))
    }
}

fn elem_name(e: TensorElementType) -> String {
    match e {
        TensorElementType::Float32 => "float32".into(),
        TensorElementType::Int64 => "int64".into(),
        TensorElementType::Int32 => "int32".into(),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// "`name` float32 [1,3,768,768]" for each outlet; dynamic dims print as `?`.
pub fn describe_outlets(outlets: &[ort::value::Outlet]) -> String {
    let parts: Vec<String> = outlets
        .iter()
        .map(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => {
                let dims: Vec<String> = shape.iter().map(|d| if *d < 0 { "?".into() } else { d.to_string() }).collect();
                format!("`{}` {} [{}]", o.name(), elem_name(*ty), dims.join(","))
            }
            other => format!("`{}` {other:?}", o.name()),
        })
        .collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// The model's shape for each spec, checked: the outlet must exist, be a tensor of the right
/// element type and rank, and agree with every fixed dim (a dynamic model dim, -1, agrees).
pub fn check_outlets(
    path: &Path,
    kind: &str,
    outlets: &[ort::value::Outlet],
    specs: &[TensorSpec],
    fix: &str,
) -> Result<Vec<Vec<i64>>, VisionError> {
    let mut shapes = Vec::with_capacity(specs.len());
    for spec in specs {
        let mismatch = |found: String| VisionError::ModelSignature {
            path: path.into(),
            what: format!("{kind} `{}`", spec.name),
            expected: spec.describe(),
            found,
            fix: fix.into(),
        };
        let Some(o) = outlets.iter().find(|o| o.name() == spec.name) else {
            return Err(mismatch(format!("no such {kind}; the model's {kind}s are {}", describe_outlets(outlets))));
        };
        let ValueType::Tensor { ty, shape, .. } = o.dtype() else {
            return Err(mismatch(format!("{:?}", o.dtype())));
        };
        let found = describe_outlets(std::slice::from_ref(o));
        if *ty != spec.elem || shape.len() != spec.dims.len() {
            return Err(mismatch(found));
        }
        for (have, want) in shape.iter().zip(&spec.dims) {
            if let Some(w) = want {
                if *have >= 0 && have != w {
                    return Err(mismatch(found));
                }
            }
        }
        shapes.push(shape.to_vec());
    }
    Ok(shapes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn venv_candidates_prefer_the_newest_version() {
        let root = std::env::temp_dir().join(format!("roep-vision-venv-{}", std::process::id()));
        let capi = root.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        for v in ["libonnxruntime.so.1.9.0", "libonnxruntime.so.1.32.0", "libonnxruntime.so.1.31.1", "other.so"] {
            std::fs::write(capi.join(v), b"").unwrap();
        }
        let c = venv_candidates(&root);
        std::fs::remove_dir_all(&root).ok();
        let names: Vec<String> = c.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["libonnxruntime.so.1.32.0", "libonnxruntime.so.1.31.1", "libonnxruntime.so.1.9.0"]);
    }

    #[test]
    fn the_repository_venv_library_is_found_and_loads() {
        // Needs scripts/setup.sh to have run; it is the library every ONNX test uses.
        let path = init().expect("ONNX Runtime should load from the repo venv");
        assert!(path.to_string_lossy().contains("libonnxruntime.so"), "{}", path.display());
    }

    #[test]
    fn a_missing_model_file_is_an_error_naming_it() {
        let err = session(Path::new("/nonexistent/owlvit/model.onnx"), RuntimeOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/nonexistent/owlvit/model.onnx") && msg.contains("no such file"), "{msg}");
    }

    #[test]
    fn a_file_that_is_not_onnx_is_an_error_not_a_panic() {
        let path = std::env::temp_dir().join(format!("roep-vision-garbage-{}.onnx", std::process::id()));
        std::fs::write(&path, b"this is not a protobuf").unwrap();
        let err = session(&path, RuntimeOptions::default()).unwrap_err();
        std::fs::remove_file(&path).ok();
        assert!(matches!(err, VisionError::ModelFile { .. }), "{err}");
        assert!(err.to_string().contains("rejected"), "{err}");
    }
}
