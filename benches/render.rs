//! Renderer and perception speed: ms per frame at 320x240 and 640x480 (image + depth + exact
//! flow), and the flow estimators on rendered frames.

use criterion::{criterion_group, criterion_main, Criterion};
use minnav::config::Config;
use minnav::flow::{FlowEstimator, FramePair, Gray};
use minnav::geometry::{attitude_from_accel, Intrinsics, Pose};
use minnav::sim::render::{true_flow, Renderer};
use minnav::sim::scenario::Scenario;
use minnav::sim::scene::Scene;
use nalgebra::{Point3, Vector3};
use std::hint::black_box;

fn poses() -> (Pose, Pose) {
    let a = Pose::new(Point3::new(1.0, 0.0, -1.2), attitude_from_accel(&Vector3::new(0.0, 1.0, 0.0), 0.0));
    let b = Pose::new(
        Point3::new(1.02, 0.03, -1.21),
        attitude_from_accel(&Vector3::new(0.0, 1.2, 0.0), 0.01),
    );
    (a, b)
}

fn bench_render(c: &mut Criterion) {
    let scene = Scene::from_scenario(&Scenario::generate(0));
    let cfg = Config::default_config();
    let (a, b) = poses();
    for (w, h) in [(320, 240), (640, 480)] {
        let r = Renderer::new(Intrinsics::from_hfov(w, h, cfg.camera.hfov_deg));
        c.bench_function(&format!("render image+depth {w}x{h}"), |bn| {
            bn.iter(|| black_box(r.render(&scene, &a, 0.0, true, true)))
        });
        let fa = r.render(&scene, &a, 0.0, true, true);
        let fb = r.render(&scene, &b, 0.05, true, true);
        c.bench_function(&format!("exact flow {w}x{h}"), |bn| bn.iter(|| black_box(true_flow(&fa, &fb))));
        let mut dis = minnav::flow::dis::DisFlow::new(&cfg.flow).expect("DIS");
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
        c.bench_function(&format!("dis medium + fb uncertainty {w}x{h}"), |bn| {
            bn.iter(|| black_box(dis.estimate(&pair).expect("flow")))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench_render
}
criterion_main!(benches);
