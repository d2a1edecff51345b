//! The shipped network through the Rust side equals PyTorch on the same input to 1e-4.
//!
//! Fixture (`tests/fixtures/onnx_reference/`, written by the training side from the checkpoint
//! exported as `models/minnav_flow.onnx`): `frame1.png`, `frame2.png` (8-bit grayscale, sides
//! multiples of 32 so no padding enters), and PyTorch's output on them as `flow.flo`
//! (flow_x, flow_y) and `sigma.flo` (sigma_x, sigma_y = exp(log_sigma)). Until the model ships
//! this test has nothing to compare and says so; once `models/minnav_flow.onnx` exists the
//! fixture must exist too.

use minnav::config::Config;
use minnav::flow::flo::Flo;
use minnav::flow::onnx::OnnxFlow;
use minnav::flow::{FlowEstimator, FramePair, Gray};
use std::path::Path;

#[test]
fn rust_output_equals_pytorch_on_the_committed_fixture() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("models/minnav_flow.onnx");
    if !model.exists() {
        eprintln!("SKIPPED: models/minnav_flow.onnx has not shipped yet; nothing to compare");
        return;
    }
    let fx = root.join("tests/fixtures/onnx_reference");
    for f in ["frame1.png", "frame2.png", "flow.flo", "sigma.flo"] {
        assert!(
            fx.join(f).is_file(),
            "the model ships but the fixture {}/{f} is missing: export it with the model (see this file's docs)",
            fx.display()
        );
    }
    let (w, h, a) = minnav::dataset::read_gray(&fx.join("frame1.png")).unwrap();
    let (_, _, b) = minnav::dataset::read_gray(&fx.join("frame2.png")).unwrap();
    let want = Flo::read(&fx.join("flow.flo")).unwrap();
    let want_sigma = Flo::read(&fx.join("sigma.flo")).unwrap();
    assert_eq!((want.width, want.height), (w, h));
    let cfg = Config::default_config();
    let mut est = OnnxFlow::load(&cfg.flow, &model).unwrap();
    let f = est
        .estimate(&FramePair {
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
        })
        .unwrap();
    let max_diff = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max);
    let ln = |v: &[f32]| v.iter().map(|s| s.ln()).collect::<Vec<_>>();
    let d_flow = max_diff(&f.u, &want.u).max(max_diff(&f.v, &want.v));
    let d_sigma = max_diff(&ln(&f.sigma_u), &ln(&want_sigma.u)).max(max_diff(&ln(&f.sigma_v), &ln(&want_sigma.v)));
    assert!(d_flow <= 1e-4, "flow differs from PyTorch by up to {d_flow} px");
    assert!(d_sigma <= 1e-4, "log sigma differs from PyTorch by up to {d_sigma}");
}
