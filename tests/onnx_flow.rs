//! The `onnx` flow estimator against tiny models whose output is a known function of the input
//! (`tests/onnx/make_models.py`, written with Python's `onnx` package into a temporary
//! directory): metadata, normalisation, channel replication, padding and cropping to any size,
//! plain and log sigma, and the refusal of NaN, overflowing and wrongly shaped outputs, also on
//! the app's inference thread. `scripts/setup-debian.sh` installs `onnx` and the ONNX Runtime
//! wheel into `.venv`.

use minnav::app::latest::Latest;
use minnav::app::{spawn_inference, Captured, InferenceOptions};
use minnav::config::Config;
use minnav::flow::onnx::{OnnxError, OnnxFlow};
use minnav::flow::{FlowError, FlowEstimator, FramePair, Gray};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, OnceLock};

fn models() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let py = root.join(".venv/bin/python");
        assert!(
            py.exists(),
            "{} is missing: run scripts/setup-debian.sh (it installs onnx and onnxruntime into .venv)",
            py.display()
        );
        let dir = std::env::temp_dir().join(format!("minnav-onnx-models-{}", std::process::id()));
        let out = Command::new(&py)
            .arg(root.join("tests/onnx/make_models.py"))
            .arg(&dir)
            .output()
            .expect("running python");
        assert!(
            out.status.success(),
            "make_models.py failed (run scripts/setup-debian.sh to install onnx==1.17.0): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

fn load(name: &str) -> Result<OnnxFlow, OnnxError> {
    let cfg = Config::default_config();
    OnnxFlow::load(&cfg.flow, &models().join(name))
}

/// Two frames of `w` x `h` with position-dependent content.
fn frames(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
    let a = (0..w * h).map(|i| ((i * 37 + i / w * 11) % 251) as u8).collect();
    let b = (0..w * h).map(|i| ((i * 53 + 7 + i / w * 5) % 241) as u8).collect();
    (a, b)
}

fn estimate(est: &mut OnnxFlow, a: &[u8], b: &[u8], w: usize, h: usize) -> Result<minnav::flow::FlowField, FlowError> {
    est.estimate(&FramePair {
        prev: Gray {
            width: w,
            height: h,
            data: a,
        },
        next: Gray {
            width: w,
            height: h,
            data: b,
        },
        t_prev: 1.0,
        t_next: 1.05,
        truth: None,
    })
}

#[test]
fn output_is_the_models_function_of_each_pixel_at_any_size() {
    let mut est = load("affine.onnx").unwrap();
    let info = est.info().clone();
    assert_eq!(info.frame_channels, 3);
    assert_eq!(info.size_multiple, 32);
    assert!(info.runtime.contains("libonnxruntime"), "{}", info.runtime);
    // Not multiples of 32 (padded, then cropped), one that is, and a tiny one; the same session.
    for (w, h) in [(70, 50), (64, 64), (33, 17), (5, 3)] {
        let (a, b) = frames(w, h);
        let f = estimate(&mut est, &a, &b, w, h).unwrap();
        assert_eq!((f.width, f.height, f.u.len()), (w, h, w * h));
        assert!((f.dt_s - 0.05).abs() < 1e-12 && f.t == 1.05);
        for i in 0..w * h {
            // Replicated channels cancel: exactly 1.5.
            assert!((f.u[i] - 1.5).abs() < 1e-5, "{w}x{h} pixel {i}: u {}", f.u[i]);
            let want = 10.0 * (b[i] as f32 - a[i] as f32) / 255.0;
            assert!((f.v[i] - want).abs() < 1e-4, "{w}x{h} pixel {i}: v {} want {want}", f.v[i]);
            assert!((f.sigma_u[i] - 1.0).abs() < 1e-6 && (f.sigma_v[i] - 2.0).abs() < 1e-5);
        }
    }
}

#[test]
fn plain_sigma_rgb_two_channel_and_padding_metadata() {
    let (w, h) = (40, 30);
    let (a, b) = frames(w, h);
    let mut est = load("rgb_sigma.onnx").unwrap();
    assert!(est.info().normalisation.rgb);
    let f = estimate(&mut est, &a, &b, w, h).unwrap();
    assert!(f.sigma_u.iter().all(|s| (s - 0.5).abs() < 1e-6) && f.sigma_v.iter().all(|s| (s - 3.0).abs() < 1e-6));

    let mut est = load("gray2.onnx").unwrap();
    assert_eq!(est.info().frame_channels, 1);
    let f = estimate(&mut est, &a, &b, w, h).unwrap();
    for i in 0..w * h {
        assert!((f.u[i] - 10.0 * (b[i] as f32 - a[i] as f32) / 255.0).abs() < 1e-4);
    }

    let mut est = load("pad64.onnx").unwrap();
    assert_eq!(est.info().size_multiple, 64);
    let f = estimate(&mut est, &a, &b, w, h).unwrap();
    assert!((f.v[7] - 10.0 * (b[7] as f32 - a[7] as f32) / 255.0).abs() < 1e-4);
}

#[test]
fn nan_or_overflowing_output_is_an_error_never_a_flow_field() {
    let (a, b) = frames(48, 32);
    let mut est = load("nan.onnx").unwrap();
    assert!(matches!(estimate(&mut est, &a, &b, 48, 32), Err(FlowError::NotFinite)));
    let mut est = load("huge_sigma.onnx").unwrap();
    assert!(matches!(estimate(&mut est, &a, &b, 48, 32), Err(FlowError::NotFinite)));
}

#[test]
fn wrongly_shaped_output_is_refused_at_load_or_at_inference() {
    let e = load("three_declared.onnx").unwrap_err().to_string();
    assert!(e.contains("output shape") && e.contains("[1, 4, H, W]"), "{e}");
    let (a, b) = frames(48, 32);
    let mut est = load("three_dynamic.onnx").unwrap();
    match estimate(&mut est, &a, &b, 48, 32) {
        Err(FlowError::Shape(m)) => assert!(m.contains("[1, 3, 32, 64]") && m.contains("[1, 4, 32, 64]"), "{m}"),
        other => panic!("{other:?}"),
    }
    let mut est = load("half_res.onnx").unwrap();
    match estimate(&mut est, &a, &b, 48, 32) {
        Err(FlowError::Shape(m)) => assert!(m.contains("[1, 4, 16, 32]"), "{m}"),
        other => panic!("{other:?}"),
    }
    // Frames of different sizes never reach the model.
    let mut est = load("affine.onnx").unwrap();
    let r = est.estimate(&FramePair {
        prev: Gray {
            width: 48,
            height: 32,
            data: &a,
        },
        next: Gray {
            width: 32,
            height: 48,
            data: &b,
        },
        t_prev: 0.0,
        t_next: 1.0,
        truth: None,
    });
    assert!(matches!(r, Err(FlowError::SizeMismatch(..))));
}

#[test]
fn missing_or_invalid_metadata_and_files_are_clear_errors() {
    let e = load("no_metadata.onnx").unwrap_err().to_string();
    assert!(
        e.contains("minnav.input_normalisation") && e.contains("missing") && e.contains("gray/255"),
        "{e}"
    );
    let e = load("bad_layout.onnx").unwrap_err().to_string();
    assert!(e.contains("minnav.output_layout") && e.contains("sigma"), "{e}");
    let e = load("no-such-model.onnx").unwrap_err().to_string();
    assert!(e.contains("no-such-model.onnx") && e.contains("not found"), "{e}");
    // A file that is not a model at all.
    let junk = models().join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let e = load("junk.onnx").unwrap_err().to_string();
    assert!(e.contains("junk.onnx") && e.contains("cannot load"), "{e}");
    // CUDA / TensorRT with the CPU-only wheel: a clear error, not a silent CPU fallback.
    let mut cfg = Config::default_config();
    cfg.flow.onnx_execution_provider = "cuda".into();
    if let Err(e) = OnnxFlow::load(&cfg.flow, &models().join("affine.onnx")) {
        let e = e.to_string();
        assert!(e.contains("cuda") && e.contains("onnx_execution_provider"), "{e}");
    }
}

#[test]
fn on_the_inference_thread_nan_output_is_reported_invalid_and_good_output_arrives() {
    for (model, good) in [("nan.onnx", false), ("affine.onnx", true)] {
        let est: Box<dyn FlowEstimator> = Box::new(load(model).unwrap());
        let latest = Arc::new(Latest::new());
        let (tx, mut rx) = tokio::sync::mpsc::channel(1);
        let h = spawn_inference(est, InferenceOptions::PLAIN, latest.clone(), tx);
        let (a, b) = frames(40, 30);
        let cap = |seq: u64, t: f64, gray: Vec<u8>| Captured {
            seq,
            t,
            width: 40,
            height: 30,
            gray,
            state: None,
            sim: None,
        };
        latest.put(0.0, cap(1, 0.0, a));
        // The slot keeps only the newest frame: let the thread take the first one.
        std::thread::sleep(std::time::Duration::from_millis(100));
        latest.put(0.05, cap(2, 0.05, b));
        let out = rx.blocking_recv().expect("a flow result");
        assert_eq!(out.seq, 2);
        assert_eq!(out.flow.is_ok(), good, "{model}: {:?}", out.flow.as_ref().err());
        if let Err(e) = &out.flow {
            assert!(e.contains("NaN"), "{e}");
        }
        latest.close();
        h.join().unwrap();
    }
}
