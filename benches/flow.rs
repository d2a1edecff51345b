//! Flow estimators side by side on the same rendered frames, at 320x240 and 640x480: the
//! network through ONNX Runtime (`flow.onnx_model_path`, with `flow.onnx_threads` threads; left
//! out, with a note, while the model has not shipped), OpenCV DIS (the configured preset) and
//! Farneback, each with its uncertainty, and the network with the refit MinNav flies it with
//! (`flow.refit_sources`). Wall time per frame pair on this machine.

use criterion::{criterion_group, criterion_main, Criterion};
use minnav::config::Config;
use minnav::flow::{FlowKind, FramePair, Gray};
use minnav::geometry::{attitude_from_accel, Intrinsics, Pose};
use minnav::sim::render::Renderer;
use minnav::sim::scenario::Scenario;
use minnav::sim::scene::Scene;
use nalgebra::{Point3, Vector3};
use std::hint::black_box;

fn bench_flow(c: &mut Criterion) {
    let scene = Scene::from_scenario(&Scenario::generate(0));
    let cfg = Config::default_config();
    let a = Pose::new(Point3::new(1.0, 0.0, -1.2), attitude_from_accel(&Vector3::new(0.0, 1.0, 0.0), 0.0));
    let b = Pose::new(
        Point3::new(1.02, 0.03, -1.21),
        attitude_from_accel(&Vector3::new(0.0, 1.2, 0.0), 0.01),
    );
    // Each estimator alone; the network also with its refit where the config refits it.
    let mut alone = cfg.flow.clone();
    alone.refit_sources.clear();
    let mut kinds = vec![(FlowKind::Dis, false), (FlowKind::Farneback, false)];
    match minnav::flow::build(FlowKind::Onnx, &alone) {
        Ok(_) if cfg.flow.refit_sources.contains(&FlowKind::Onnx) => {
            kinds.splice(0..0, [(FlowKind::Onnx, false), (FlowKind::Onnx, true)]);
        }
        Ok(_) => kinds.insert(0, (FlowKind::Onnx, false)),
        Err(e) => eprintln!("note: the network is left out: {e}"),
    }
    for (w, h) in [(320, 240), (640, 480)] {
        let r = Renderer::new(Intrinsics::from_hfov(w, h, cfg.camera.hfov_deg));
        let fa = r.render(&scene, &a, 0.0, true, true);
        let fb = r.render(&scene, &b, 0.05, true, true);
        let pair = FramePair {
            prev: Gray {
                width: w,
                height: h,
                data: &fa.image,
            },
            next: Gray {
                width: w,
                height: h,
                data: &fb.image,
            },
            t_prev: 0.0,
            t_next: 0.05,
            truth: None,
        };
        for &(k, refit) in &kinds {
            let mut est = minnav::flow::build(k, if refit { &cfg.flow } else { &alone }).expect("estimator");
            let name = match k {
                FlowKind::Dis => format!("dis {} + fb uncertainty", cfg.flow.dis_preset),
                FlowKind::Farneback => "farneback + fb uncertainty".into(),
                _ if refit => format!("onnx network ({} threads) + refit", cfg.flow.onnx_threads),
                _ => format!("onnx network ({} threads)", cfg.flow.onnx_threads),
            };
            c.bench_function(&format!("{name} {w}x{h}"), |bn| {
                bn.iter(|| black_box(est.estimate(&pair).expect("flow")))
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_flow
}
criterion_main!(benches);
