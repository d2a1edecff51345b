//! The shipped network through the Rust side equals PyTorch on the same input to 1e-4.
//!
//! Fixture (`tests/fixtures/onnx_reference/`, written by the training side
//! (`scripts/train/fixture.py`) from the checkpoint exported as `models/minnav_flow.onnx`; the
//! same for the twin candidate under `tests/fixtures/onnx_reference_twin/`, the twin fine-tuned
//! on far throws under `tests/fixtures/onnx_reference_twin_far/` and the default, that one
//! fine-tuned on closed-loop flights, under `tests/fixtures/onnx_reference_twin_cl/`):
//! `frame1.png`, `frame2.png` (8-bit grayscale, sides
//! multiples of 32 so no padding enters), and PyTorch's output on them as `flow.flo`
//! (flow_x, flow_y) and `sigma.flo` (sigma_x, sigma_y = exp(log_sigma)), and for a model with
//! a motion head `moving.flo` (its probability of independent motion, then the logit). Until the model ships
//! this test has nothing to compare and says so; once `models/minnav_flow.onnx` exists the
//! fixture must exist too.

use minnav::config::Config;
use minnav::flow::flo::Flo;
use minnav::flow::onnx::OnnxFlow;
use minnav::flow::{FlowEstimator, FramePair, Gray};
use std::path::Path;

/// `model`'s output on the fixture's pair, with the default config.
fn on_fixture(fx: &Path, model: &Path) -> minnav::flow::FlowField {
    let (w, h, a) = minnav::dataset::read_gray(&fx.join("frame1.png")).unwrap();
    let (_, _, b) = minnav::dataset::read_gray(&fx.join("frame2.png")).unwrap();
    let pair = FramePair {
        prev: Gray {
            width: w,
            height: h,
            data: &a,
        },
        next: Gray {
            width: w,
            height: h,
            data: &b,
        },
        t_prev: 0.0,
        t_next: 0.05,
        truth: None,
    };
    let cfg = Config::default_config();
    OnnxFlow::load(&cfg.flow, model).unwrap().estimate(&pair).unwrap()
}

/// Each model with a committed fixture: the flow network, the twin motion-head candidate
/// (its fixture written with `fixture.py --from-onnx`, its checkpoint being gone), the twin
/// fine-tuned on far throws and the default, that one fine-tuned on closed-loop flights (both
/// written from their checkpoints).
const FIXTURES: [(&str, &str); 4] = [
    ("models/minnav_flow.onnx", "tests/fixtures/onnx_reference"),
    ("models/minnav_flow_motion_twin.onnx", "tests/fixtures/onnx_reference_twin"),
    ("models/minnav_flow_motion_twin_far.onnx", "tests/fixtures/onnx_reference_twin_far"),
    ("models/minnav_flow_motion_twin_cl.onnx", "tests/fixtures/onnx_reference_twin_cl"),
];

#[test]
fn rust_output_equals_pytorch_on_the_committed_fixture() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (model, fx) in FIXTURES {
        let model = root.join(model);
        if !model.exists() {
            eprintln!("SKIPPED: {} has not shipped yet; nothing to compare", model.display());
            continue;
        }
        equals_pytorch(&model, &root.join(fx));
    }
}

#[test]
fn the_default_model_has_a_committed_fixture() {
    let cfg = Config::default_config();
    assert!(
        FIXTURES.iter().any(|(m, _)| *m == cfg.flow.onnx_model_path),
        "config/default.toml's flow.onnx_model_path = {:?} has no fixture: write one with scripts/train/fixture.py and list it in FIXTURES",
        cfg.flow.onnx_model_path
    );
}

fn equals_pytorch(model: &Path, fx: &Path) {
    for f in ["frame1.png", "frame2.png", "flow.flo", "sigma.flo"] {
        assert!(
            fx.join(f).is_file(),
            "the model ships but the fixture {}/{f} is missing: export it with the model (see this file's docs)",
            fx.display()
        );
    }
    let want = Flo::read(&fx.join("flow.flo")).unwrap();
    let want_sigma = Flo::read(&fx.join("sigma.flo")).unwrap();
    let f = on_fixture(fx, model);
    assert_eq!((want.width, want.height), (f.width, f.height));
    let max_diff = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max);
    let ln = |v: &[f32]| v.iter().map(|s| s.ln()).collect::<Vec<_>>();
    let d_flow = max_diff(&f.u, &want.u).max(max_diff(&f.v, &want.v));
    let d_sigma = max_diff(&ln(&f.sigma_u), &ln(&want_sigma.u)).max(max_diff(&ln(&f.sigma_v), &ln(&want_sigma.v)));
    let name = model.display();
    assert!(d_flow <= 1e-4, "{name}: flow differs from PyTorch by up to {d_flow} px");
    assert!(d_sigma <= 1e-4, "{name}: log sigma differs from PyTorch by up to {d_sigma}");
    let moving = fx.join("moving.flo");
    assert_eq!(
        moving.is_file(),
        !f.moving.is_empty(),
        "the model {name} {} a motion head but the fixture {} moving.flo: export the fixture with the model",
        if f.moving.is_empty() { "has no" } else { "has" },
        if moving.is_file() { "has" } else { "lacks" }
    );
    if moving.is_file() {
        let want_moving = Flo::read(&moving).unwrap();
        let d_moving = max_diff(&f.moving, &want_moving.u);
        assert!(
            d_moving <= 1e-4,
            "{name}: the probability of independent motion differs from PyTorch by up to {d_moving}"
        );
    }
}

/// The candidates with a motion head (`models/minnav_flow_motion.onnx`, models/MODEL_CARD.md "A
/// motion head", `models/minnav_flow_motion_wide.onnx`, "A wider motion head", and
/// `models/minnav_flow_motion_twin.onnx`, "A motion head with an encoder of its own", and
/// `models/minnav_flow_motion_twin_far.onnx`, "The twin fine-tuned on far throws", and
/// `models/minnav_flow_motion_twin_cl.onnx`, "Closed-loop hard negatives"): trained
/// with the shipped network frozen, their flow and sigma are the shipped model's, and their
/// fifth channel reaches the flow field as probabilities.
#[test]
fn the_motion_head_models_keep_the_shipped_flow_and_add_a_probability_of_motion() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = root.join("models/minnav_flow.onnx");
    for name in [
        "minnav_flow_motion.onnx",
        "minnav_flow_motion_wide.onnx",
        "minnav_flow_motion_twin.onnx",
        "minnav_flow_motion_twin_far.onnx",
        "minnav_flow_motion_twin_cl.onnx",
    ] {
        let motion = root.join("models").join(name);
        if !(shipped.exists() && motion.exists()) {
            eprintln!("SKIPPED: models/minnav_flow.onnx or models/{name} is not there");
            continue;
        }
        let fx = root.join("tests/fixtures/onnx_reference");
        let plain = on_fixture(&fx, &shipped);
        let f = on_fixture(&fx, &motion);
        let cfg = Config::default_config();
        assert_eq!(
            OnnxFlow::load(&cfg.flow, &motion).unwrap().info().layout.moving_logit,
            Some(4),
            "{name}"
        );
        assert!(plain.moving.is_empty(), "the shipped model has no motion head");
        assert_eq!(f.moving.len(), f.width * f.height, "{name}");
        assert!(f.moving.iter().all(|p| (0.0..=1.0).contains(p)), "{name}");
        assert!(f.moving.iter().any(|&p| p != f.moving[0]), "{name}: one probability everywhere");
        let max_diff = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max);
        for (x, y, what) in [
            (&f.u, &plain.u, "u"),
            (&f.v, &plain.v, "v"),
            (&f.sigma_u, &plain.sigma_u, "sigma_u"),
        ] {
            let d = max_diff(x, y);
            assert!(d <= 1e-4, "{name}: {what} differs from the shipped model's by {d}");
        }
    }
}
