//! The flow + uncertainty network through ONNX Runtime (the `ort` crate, loaded at run time:
//! `load-dynamic`, API level 17, so ONNX Runtime 1.17 and newer work).
//!
//! # Finding the runtime
//! The first of these that exists is loaded (once per process):
//! 1. config `flow.onnx_runtime_path`, if not empty;
//! 2. the `ORT_DYLIB_PATH` environment variable, if set;
//! 3. `.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*` (what
//!    `scripts/setup-debian.sh` installs from the `onnxruntime` wheel) under the working
//!    directory, under the executable's directory and its parents (so `target/release/minnav`
//!    finds the repository's `.venv`), and under the source tree the binary was built from;
//! 4. `libonnxruntime.so` next to the executable, then in `/usr/local/lib` and `/usr/lib`.
//!
//! Otherwise the error lists every place tried and how to fix it.
//!
//! # The model contract (read from the model's metadata)
//! - `minnav.input_normalisation`: `gray/255` or `rgb/255` (`<space>/<divisor>`): input values
//!   are the 8-bit intensities divided by the divisor. The sensor is monochrome: for `rgb` and
//!   for a 3-channels-per-frame `gray` model, the gray frame is replicated into 3 channels.
//! - `minnav.output_layout`: the output's channel names, comma-separated, e.g.
//!   `flow_x,flow_y,log_sigma_x,log_sigma_y`. Needs `flow_x`, `flow_y` (pixels of the input,
//!   frame 1 to frame 2) and either `log_sigma_x`, `log_sigma_y` (sigma = exp) or `sigma_x`,
//!   `sigma_y` (pixels). Optional `moving_logit` (a motion head): its sigmoid is the flow's
//!   probability of independent motion per pixel ([`FlowField::moving`]).
//! - optional `minnav.size_multiple` (default 32): H and W are padded (edge pixels repeated, at
//!   the bottom and right) to a multiple of it, and the output is cropped back.
//!
//! Other `minnav.*` keys (variant, parameter count, training steps, validation EPE, units) are
//! descriptive and not read.
//!
//! Input: one float32 NCHW tensor `[1, 2 * c, H, W]` with frame 1's `c` channels first, `c` = 1
//! or 3 from the model's input shape; H and W dynamic. Output (the first): `[1, channels of the
//! layout, H, W]` at the padded size. Anything else, and any NaN or infinite value, is an error,
//! never a flow field.

use super::{FlowError, FlowEstimator, FlowField, FramePair};
use crate::config::FlowConfig;
use ort::ep::ExecutionProvider;
use ort::session::Session;
use ort::value::Tensor;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Metadata keys.
pub const KEY_NORMALISATION: &str = "minnav.input_normalisation";
pub const KEY_LAYOUT: &str = "minnav.output_layout";
pub const KEY_SIZE_MULTIPLE: &str = "minnav.size_multiple";

#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    #[error("flow model {path} not found (looked in: {tried}). Fix: the repository ships models/minnav_flow_motion_twin_cl.onnx (the default), models/minnav_flow_motion_twin_far.onnx, models/minnav_flow_motion_twin.onnx and models/minnav_flow.onnx: run from the source tree or set flow.onnx_model_path to one, or use --flow dis (in the simulator also --flow oracle)")]
    ModelMissing { path: String, tried: String },
    #[error("ONNX Runtime not found; tried: {tried}. Fix: run scripts/setup-debian.sh (installs the onnxruntime wheel into .venv), or set ORT_DYLIB_PATH or flow.onnx_runtime_path to a libonnxruntime.so of ONNX Runtime 1.17 or newer")]
    RuntimeMissing { tried: String },
    #[error("cannot load ONNX Runtime from {path}: {message}. Fix: point ORT_DYLIB_PATH or flow.onnx_runtime_path at libonnxruntime.so of ONNX Runtime 1.17 or newer")]
    RuntimeLoad { path: String, message: String },
    #[error("ONNX Runtime was already loaded from {loaded}; this process cannot load another ({wanted})")]
    RuntimeConflict { loaded: String, wanted: String },
    #[error("execution provider {provider:?} is not available in the loaded ONNX Runtime ({build}). Fix: {fix}")]
    Provider { provider: String, build: String, fix: String },
    #[error("flow model {path}: metadata key `{key}` is missing. Fix: export the model with it (e.g. `{key}` = \"{example}\"); see src/flow/onnx.rs for the contract")]
    MetadataMissing {
        path: String,
        key: &'static str,
        example: &'static str,
    },
    #[error("flow model {path}: metadata `{key}` = {value:?} is invalid: {why}")]
    MetadataInvalid {
        path: String,
        key: &'static str,
        value: String,
        why: String,
    },
    #[error("flow model {path}: {what}. Fix: the model must take one float32 [1, 6 (or 2), H, W] input and give [1, C, H, W]; see src/flow/onnx.rs")]
    Interface { path: String, what: String },
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
}

fn ort_err<E: std::fmt::Display>(e: E) -> OnnxError {
    OnnxError::Runtime(e.to_string())
}

/// How the network's input is made from 8-bit intensities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    pub rgb: bool,
    pub divisor: f32,
}

impl Normalisation {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (space, div) = s.trim().split_once('/').ok_or("expected <gray|rgb>/<divisor>, e.g. gray/255")?;
        let rgb = match space.trim() {
            "gray" | "grey" => false,
            "rgb" => true,
            other => return Err(format!("colour space {other:?}: expected gray or rgb")),
        };
        let divisor: f32 = div.trim().parse().map_err(|_| format!("divisor {div:?} is not a number"))?;
        if !(divisor.is_finite() && divisor > 0.0) {
            return Err(format!("divisor {divisor} must be a positive number"));
        }
        Ok(Self { rgb, divisor })
    }
}

/// Where flow and uncertainty sit in the output's channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    pub channels: usize,
    pub flow_x: usize,
    pub flow_y: usize,
    pub sigma_x: usize,
    pub sigma_y: usize,
    /// The sigma channels hold log(sigma).
    pub log_sigma: bool,
    /// The motion head's channel (`moving_logit`: the logit that the pixel lies on an object
    /// that moves on its own), where the model has one.
    pub moving_logit: Option<usize>,
}

impl Layout {
    pub fn parse(s: &str) -> Result<Self, String> {
        let names: Vec<&str> = s.split(',').map(str::trim).collect();
        let find = |n: &str| names.iter().position(|x| *x == n);
        let fx = find("flow_x").ok_or("no flow_x channel")?;
        let fy = find("flow_y").ok_or("no flow_y channel")?;
        let (sx, sy, log) = match (find("log_sigma_x"), find("log_sigma_y"), find("sigma_x"), find("sigma_y")) {
            (Some(a), Some(b), _, _) => (a, b, true),
            (_, _, Some(a), Some(b)) => (a, b, false),
            _ => return Err("needs log_sigma_x and log_sigma_y (or sigma_x and sigma_y)".into()),
        };
        let mut seen = names.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != names.len() {
            return Err("a channel name appears twice".into());
        }
        Ok(Self {
            channels: names.len(),
            flow_x: fx,
            flow_y: fy,
            sigma_x: sx,
            sigma_y: sy,
            log_sigma: log,
            moving_logit: find("moving_logit"),
        })
    }
}

/// What was read from a model.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    pub path: PathBuf,
    pub normalisation: Normalisation,
    pub layout: Layout,
    pub size_multiple: usize,
    /// Channels per frame the model takes (1 or 3).
    pub frame_channels: usize,
    pub input_name: String,
    pub output_name: String,
    /// The ONNX Runtime library in use and its build string.
    pub runtime: String,
    pub provider: String,
}

/// Places a relative path may be relative to: the working directory, the executable's
/// directory and its parents, and the source tree the binary was built from.
fn bases() -> Vec<PathBuf> {
    let mut b = vec![std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."))];
    if let Ok(exe) = std::env::current_exe() {
        b.extend(exe.ancestors().skip(1).take(4).map(Path::to_path_buf));
    }
    b.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    let mut seen = std::collections::HashSet::new();
    b.retain(|p| seen.insert(std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())));
    b
}

/// Resolve the model path (absolute, or relative to one of [`bases`]).
pub fn resolve_model(path: &str) -> Result<PathBuf, OnnxError> {
    let p = Path::new(path);
    let candidates: Vec<PathBuf> = if p.is_absolute() {
        vec![p.to_path_buf()]
    } else {
        bases().into_iter().map(|b| b.join(p)).collect()
    };
    candidates
        .iter()
        .find(|c| c.is_file())
        .cloned()
        .ok_or_else(|| OnnxError::ModelMissing {
            path: path.into(),
            tried: candidates.iter().map(|c| c.display().to_string()).collect::<Vec<_>>().join(", "),
        })
}

/// `libonnxruntime.so` or a versioned `libonnxruntime.so.1.x.y` in `dir`.
fn runtime_in(dir: &Path) -> Option<PathBuf> {
    let plain = dir.join("libonnxruntime.so");
    if plain.is_file() {
        return Some(plain);
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so."))
        })
        .collect();
    v.sort();
    v.pop()
}

/// Where the runtime is, per the search order in the module docs.
pub fn find_runtime(cfg: &FlowConfig) -> Result<PathBuf, OnnxError> {
    let mut tried = Vec::new();
    let explicit = |p: &str, what: &str, tried: &mut Vec<String>| {
        let pb = PathBuf::from(p);
        if pb.is_file() {
            Some(pb)
        } else {
            tried.push(format!("{what} {p} (no such file)"));
            None
        }
    };
    if !cfg.onnx_runtime_path.trim().is_empty() {
        return explicit(cfg.onnx_runtime_path.trim(), "flow.onnx_runtime_path", &mut tried)
            .ok_or(OnnxError::RuntimeMissing { tried: tried.join("; ") });
    }
    if let Ok(p) = std::env::var("ORT_DYLIB_PATH") {
        if !p.trim().is_empty() {
            return explicit(p.trim(), "ORT_DYLIB_PATH", &mut tried).ok_or(OnnxError::RuntimeMissing { tried: tried.join("; ") });
        }
    }
    for base in bases() {
        let lib = base.join(".venv/lib");
        tried.push(format!("{}/python3*/site-packages/onnxruntime/capi/", lib.display()));
        if let Ok(rd) = std::fs::read_dir(&lib) {
            let mut pys: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
            pys.sort();
            for py in pys.iter().rev() {
                if let Some(p) = runtime_in(&py.join("site-packages/onnxruntime/capi")) {
                    return Ok(p);
                }
            }
        }
    }
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        dirs.push(d);
    }
    dirs.push("/usr/local/lib".into());
    dirs.push("/usr/lib".into());
    for d in dirs {
        tried.push(format!("{}/libonnxruntime.so", d.display()));
        if let Some(p) = runtime_in(&d) {
            return Ok(p);
        }
    }
    Err(OnnxError::RuntimeMissing { tried: tried.join("; ") })
}

struct Runtime {
    path: PathBuf,
    env: ort::environment::Environment,
}

static RUNTIME: OnceLock<Result<Runtime, String>> = OnceLock::new();

/// Load ONNX Runtime once for the process.
fn runtime(cfg: &FlowConfig) -> Result<&'static Runtime, OnnxError> {
    let wanted = find_runtime(cfg);
    if let Some(Ok(rt)) = RUNTIME.get() {
        if let Ok(w) = &wanted {
            if std::fs::canonicalize(w).ok() != std::fs::canonicalize(&rt.path).ok() {
                return Err(OnnxError::RuntimeConflict {
                    loaded: rt.path.display().to_string(),
                    wanted: w.display().to_string(),
                });
            }
        }
        return Ok(rt);
    }
    let path = wanted?;
    let r = RUNTIME.get_or_init(|| {
        let builder = ort::init_from(&path).map_err(|e| {
            OnnxError::RuntimeLoad {
                path: path.display().to_string(),
                message: e.to_string(),
            }
            .to_string()
        })?;
        let env = builder.with_name("minnav").build().map_err(|e| ort_err(e).to_string())?;
        Ok(Runtime { path: path.clone(), env })
    });
    r.as_ref().map_err(|e| OnnxError::Runtime(e.clone()))
}

/// The network as a [`FlowEstimator`].
pub struct OnnxFlow {
    session: Session,
    info: ModelInfo,
}

impl std::fmt::Debug for OnnxFlow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxFlow").field("info", &self.info).finish()
    }
}

fn provider_fix(name: &str) -> String {
    format!(
        "the PyPI onnxruntime wheel is CPU only; on the Jetson install an ONNX Runtime built with {name} (e.g. JetPack's onnxruntime-gpu) and point flow.onnx_runtime_path or ORT_DYLIB_PATH at its libonnxruntime.so, or set flow.onnx_execution_provider = \"cpu\""
    )
}

impl OnnxFlow {
    /// Load the model named by `cfg.onnx_model_path` with the configured runtime and
    /// execution provider, and check its metadata and interface.
    pub fn new(cfg: &FlowConfig) -> Result<Self, OnnxError> {
        let model = resolve_model(&cfg.onnx_model_path)?;
        Self::load(cfg, &model)
    }

    pub fn load(cfg: &FlowConfig, model: &Path) -> Result<Self, OnnxError> {
        if !model.is_file() {
            return Err(OnnxError::ModelMissing {
                path: model.display().to_string(),
                tried: model.display().to_string(),
            });
        }
        let rt = runtime(cfg)?;
        let build = ort::info().split(',').next().unwrap_or("").trim().to_string();
        let mut builder = Session::builder(&rt.env).map_err(ort_err)?;
        if cfg.onnx_threads > 0 {
            builder = builder.with_intra_threads(cfg.onnx_threads).map_err(ort_err)?;
        }
        let provider = cfg.onnx_execution_provider.as_str();
        builder = match provider {
            "cpu" => builder,
            "cuda" => {
                if !ort::ep::CUDA::is_available().map_err(ort_err)? {
                    return Err(OnnxError::Provider {
                        provider: provider.into(),
                        build,
                        fix: provider_fix("CUDA"),
                    });
                }
                builder
                    .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                    .map_err(ort_err)?
            }
            "tensorrt" => {
                if !ort::ep::TensorRT::is_available().map_err(ort_err)? {
                    return Err(OnnxError::Provider {
                        provider: provider.into(),
                        build,
                        fix: provider_fix("TensorRT"),
                    });
                }
                builder
                    .with_execution_providers([ort::ep::TensorRT::default().build().error_on_failure()])
                    .map_err(ort_err)?
            }
            other => {
                return Err(OnnxError::Provider {
                    provider: other.into(),
                    build,
                    fix: "flow.onnx_execution_provider must be \"cpu\", \"cuda\" or \"tensorrt\"".into(),
                })
            }
        };
        let session = builder.commit_from_file(model).map_err(|e| OnnxError::Interface {
            path: model.display().to_string(),
            what: format!("ONNX Runtime cannot load it: {e}"),
        })?;
        let info = inspect(&session, model, rt, &build, provider)?;
        Ok(Self { session, info })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// Run the network on two 8-bit frames: (u, v, sigma_u, sigma_v) at the frames' size, and
    /// the probability of independent motion per pixel (sigmoid of `moving_logit`; empty where
    /// the model has no such channel).
    pub fn infer(&mut self, a: &[u8], b: &[u8], w: usize, h: usize) -> Result<([Vec<f32>; 4], Vec<f32>), FlowError> {
        let m = self.info.size_multiple;
        let (pw, ph) = (w.div_ceil(m) * m, h.div_ceil(m) * m);
        let c = self.info.frame_channels;
        let scale = 1.0 / self.info.normalisation.divisor;
        let plane = pw * ph;
        let mut input = vec![0f32; 2 * c * plane];
        for (f, img) in [a, b].into_iter().enumerate() {
            for r in 0..ph {
                let src = r.min(h - 1) * w;
                for col in 0..pw {
                    let x = img[src + col.min(w - 1)] as f32 * scale;
                    for k in 0..c {
                        input[(f * c + k) * plane + r * pw + col] = x;
                    }
                }
            }
        }
        let tensor =
            Tensor::from_array((vec![1i64, (2 * c) as i64, ph as i64, pw as i64], input)).map_err(|e| FlowError::Onnx(ort_err(e)))?;
        let outputs = self
            .session
            .run(ort::inputs![self.info.input_name.as_str() => tensor])
            .map_err(|e| FlowError::Onnx(ort_err(e)))?;
        let out = outputs
            .get(self.info.output_name.as_str())
            .ok_or_else(|| FlowError::Shape(format!("the model gave no output {:?}", self.info.output_name)))?;
        let (shape, data) = out
            .try_extract_tensor::<f32>()
            .map_err(|e| FlowError::Shape(format!("the output is not a float32 tensor: {e}")))?;
        let l = self.info.layout;
        let want = [1, l.channels as i64, ph as i64, pw as i64];
        if shape[..] != want[..] {
            return Err(FlowError::Shape(format!(
                "the model output is {:?}, expected {:?} (batch 1, {} channels of {:?}, the padded input's {}x{})",
                &shape[..],
                want,
                l.channels,
                "minnav.output_layout",
                pw,
                ph
            )));
        }
        if data.iter().any(|x| !x.is_finite()) {
            return Err(FlowError::NotFinite);
        }
        let crop = |ch: usize, f: &dyn Fn(f32) -> f32| -> Vec<f32> {
            let base = ch * plane;
            let mut v = Vec::with_capacity(w * h);
            for r in 0..h {
                v.extend(data[base + r * pw..base + r * pw + w].iter().map(|x| f(*x)));
            }
            v
        };
        let id = |x: f32| x;
        let sig = |x: f32| if l.log_sigma { x.exp() } else { x };
        let out = [
            crop(l.flow_x, &id),
            crop(l.flow_y, &id),
            crop(l.sigma_x, &sig),
            crop(l.sigma_y, &sig),
        ];
        if out[2].iter().chain(&out[3]).any(|s| !s.is_finite() || *s < 0.0) {
            return Err(FlowError::NotFinite);
        }
        let moving = l
            .moving_logit
            .map_or_else(Vec::new, |ch| crop(ch, &|x: f32| 1.0 / (1.0 + (-x).exp())));
        Ok((out, moving))
    }
}

fn inspect(session: &Session, model: &Path, rt: &Runtime, build: &str, provider: &str) -> Result<ModelInfo, OnnxError> {
    let path = model.display().to_string();
    let meta = session.metadata().map_err(ort_err)?;
    let get = |key: &'static str, example: &'static str| {
        meta.custom(key).ok_or(OnnxError::MetadataMissing {
            path: path.clone(),
            key,
            example,
        })
    };
    let norm_s = get(KEY_NORMALISATION, "gray/255")?;
    let normalisation = Normalisation::parse(&norm_s).map_err(|why| OnnxError::MetadataInvalid {
        path: path.clone(),
        key: KEY_NORMALISATION,
        value: norm_s.clone(),
        why,
    })?;
    let layout_s = get(KEY_LAYOUT, "flow_x,flow_y,log_sigma_x,log_sigma_y")?;
    let layout = Layout::parse(&layout_s).map_err(|why| OnnxError::MetadataInvalid {
        path: path.clone(),
        key: KEY_LAYOUT,
        value: layout_s.clone(),
        why,
    })?;
    let size_multiple = match meta.custom(KEY_SIZE_MULTIPLE) {
        None => 32,
        Some(s) => match s.trim().parse::<usize>() {
            Ok(n) if (1..=256).contains(&n) => n,
            _ => {
                return Err(OnnxError::MetadataInvalid {
                    path: path.clone(),
                    key: KEY_SIZE_MULTIPLE,
                    value: s,
                    why: "must be a whole number in 1..=256".into(),
                })
            }
        },
    };
    let iface = |what: String| OnnxError::Interface { path: path.clone(), what };
    let inputs = session.inputs();
    if inputs.len() != 1 {
        return Err(iface(format!("it has {} inputs, expected 1", inputs.len())));
    }
    let ty = inputs[0].dtype();
    if ty.tensor_type() != Some(ort::value::TensorElementType::Float32) {
        return Err(iface(format!("its input is {ty:?}, expected a float32 tensor")));
    }
    let shape = ty.tensor_shape().expect("a tensor has a shape");
    if shape.len() != 4 {
        return Err(iface(format!("its input has rank {}, expected 4 (NCHW)", shape.len())));
    }
    let frame_channels = match shape[1] {
        6 => 3,
        2 => 1,
        n => return Err(iface(format!("its input has {n} channels, expected 6 (two frames of 3) or 2"))),
    };
    if normalisation.rgb && frame_channels != 3 {
        return Err(OnnxError::MetadataInvalid {
            path: path.clone(),
            key: KEY_NORMALISATION,
            value: norm_s,
            why: "rgb needs 3 channels per frame, but the input has 2 channels".into(),
        });
    }
    let outputs = session.outputs();
    let Some(out) = outputs.first() else {
        return Err(iface("it has no output".into()));
    };
    if let Some(s) = out.dtype().tensor_shape() {
        if s.len() != 4 || (s[1] >= 0 && s[1] as usize != layout.channels) {
            return Err(iface(format!(
                "its output shape is {:?}, expected [1, {}, H, W] for the layout {layout_s:?}",
                &s[..],
                layout.channels
            )));
        }
    }
    Ok(ModelInfo {
        path: model.to_path_buf(),
        normalisation,
        layout,
        size_multiple,
        frame_channels,
        input_name: inputs[0].name().to_string(),
        output_name: out.name().to_string(),
        runtime: format!("{} ({build})", rt.path.display()),
        provider: provider.to_string(),
    })
}

impl FlowEstimator for OnnxFlow {
    fn name(&self) -> &'static str {
        "onnx"
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError> {
        let (a, b) = (pair.prev, pair.next);
        pair.check_sizes()?;
        let ([u, v, sigma_u, sigma_v], moving) = self.infer(a.data, b.data, a.width, a.height)?;
        let f = FlowField {
            width: a.width,
            height: a.height,
            t: pair.t_next,
            dt_s: pair.t_next - pair.t_prev,
            u,
            v,
            sigma_u,
            sigma_v,
            moving,
        };
        f.check()?;
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_strings_parse_or_say_why_not() {
        assert_eq!(
            Normalisation::parse("gray/255").unwrap(),
            Normalisation {
                rgb: false,
                divisor: 255.0
            }
        );
        assert_eq!(
            Normalisation::parse(" rgb / 255.0 ").unwrap(),
            Normalisation { rgb: true, divisor: 255.0 }
        );
        assert!(Normalisation::parse("hsv/255").unwrap_err().contains("hsv"));
        assert!(Normalisation::parse("gray/0").is_err());
        assert!(Normalisation::parse("gray").is_err());
        let l = Layout::parse("flow_x,flow_y,log_sigma_x,log_sigma_y").unwrap();
        assert_eq!(
            (l.channels, l.flow_x, l.flow_y, l.sigma_x, l.sigma_y, l.log_sigma),
            (4, 0, 1, 2, 3, true)
        );
        assert_eq!(l.moving_logit, None);
        let l = Layout::parse("sigma_y, sigma_x, flow_y, flow_x").unwrap();
        assert_eq!((l.flow_x, l.flow_y, l.sigma_x, l.sigma_y, l.log_sigma), (3, 2, 1, 0, false));
        let l = Layout::parse("flow_x,flow_y,log_sigma_x,log_sigma_y,moving_logit").unwrap();
        assert_eq!((l.channels, l.moving_logit), (5, Some(4)));
        assert!(Layout::parse("flow_x,flow_y").unwrap_err().contains("sigma"));
        assert!(Layout::parse("flow_x,flow_x,flow_y,sigma_x,sigma_y").unwrap_err().contains("twice"));
    }

    #[test]
    fn a_missing_model_names_the_path_and_the_fix() {
        let e = resolve_model("models/no-such-model.onnx").unwrap_err().to_string();
        assert!(e.contains("no-such-model.onnx") && e.contains("--flow dis"), "{e}");
    }

    #[test]
    fn an_explicit_runtime_path_that_does_not_exist_is_an_error() {
        let mut cfg = crate::config::Config::default_config().flow;
        cfg.onnx_runtime_path = "/nonexistent/libonnxruntime.so".into();
        let e = find_runtime(&cfg).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/libonnxruntime.so") && e.contains("setup-debian.sh"), "{e}");
    }
}
