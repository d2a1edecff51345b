//! End-to-end flights in the closed-loop simulator.

use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::sim::runner::{run, Method, Outcome};
use minnav::sim::scenario::Scenario;

fn one_tree() -> Scenario {
    Scenario::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/one-tree.toml")).expect("scenarios/one-tree.toml")
}

#[test]
fn methods_fly_around_a_tree_in_the_path() {
    let cfg = Config::default_config();
    for m in [
        Method::DepthBaseline,
        Method::MinNav {
            flow: FlowKind::Oracle,
            explore: true,
        },
    ] {
        let r = run(&one_tree(), &cfg, m, None);
        assert_eq!(r.outcome, Outcome::Success, "{}: {:?}", r.method, r.outcome);
        assert!(r.min_clearance_m > 0.0);
        // The straight line hits the tree, so the path must have bent around it.
        let max_lateral = r.trajectory.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
        assert!(max_lateral > 0.2, "{}: max lateral offset {max_lateral}", r.method);
        assert!(r.path_length_m >= 7.0);
    }
}

#[test]
fn runs_are_deterministic_per_seed() {
    let cfg = Config::default_config();
    let s = Scenario::generate(3);
    let m = Method::MinNav {
        flow: FlowKind::Oracle,
        explore: true,
    };
    let a = run(&s, &cfg, m, None);
    let b = run(&s, &cfg, m, None);
    assert_eq!(a.outcome, b.outcome);
    assert_eq!(a.path_length_m, b.path_length_m);
    assert_eq!(a.trajectory, b.trajectory);
}

#[test]
fn a_few_random_seeds_fly_to_an_outcome() {
    let cfg = Config::default_config();
    for seed in 0..3 {
        let s = Scenario::generate(seed);
        for m in [
            Method::DepthBaseline,
            Method::MinNav {
                flow: FlowKind::Dis,
                explore: true,
            },
        ] {
            let r = run(&s, &cfg, m, None);
            assert!(!matches!(r.outcome, Outcome::Error { .. }), "{:?}", r.outcome);
            assert!(r.frames > 10 && r.path_length_m > 0.5, "{} seed {seed}: {r:?}", r.method);
        }
    }
}

#[test]
fn static_scene_has_no_independent_flow_while_the_airframe_tilts() {
    use minnav::flow::{FlowEstimator, FramePair, Gray};
    use minnav::geometry::{attitude_from_accel, camera_angular_velocity, Intrinsics, Pose};
    use minnav::perception::detector::independent_flow;
    use minnav::perception::EgoMotion;
    use minnav::sim::render::{true_flow, Renderer};
    use minnav::sim::scene::Scene;
    use nalgebra::{Point3, Vector3};
    let cfg = Config::default_config();
    let scene = Scene::from_scenario(&one_tree());
    let k = Intrinsics::from_hfov(160, 120, 80.0);
    let r = Renderer::new(k);
    let dt = 0.05;
    let a = Pose::new(Point3::new(1.0, 0.2, -1.3), attitude_from_accel(&Vector3::new(2.0, 0.5, 0.0), 0.05));
    let b = Pose::new(
        Point3::new(1.05, 0.21, -1.31),
        attitude_from_accel(&Vector3::new(-3.0, 1.5, 1.0), 0.08),
    );
    let (fa, fb) = (r.render(&scene, &a, 0.0, false, true), r.render(&scene, &b, dt, false, true));
    let truth = true_flow(&fa, &fb);
    let mut oracle = minnav::flow::oracle::OracleFlow::new(&cfg.flow);
    let empty: Vec<u8> = vec![];
    let pair = FramePair {
        prev: Gray {
            width: 0,
            height: 0,
            data: &empty,
        },
        next: Gray {
            width: 0,
            height: 0,
            data: &empty,
        },
        t_prev: 0.0,
        t_next: dt,
        truth: Some(&truth),
    };
    let flow = oracle.estimate(&pair).unwrap();
    let ego = EgoMotion {
        velocity_cam_m_s: a.rot_world_from_camera().inverse() * ((b.position_ned_m - a.position_ned_m) / dt),
        omega_cam_rad_s: camera_angular_velocity(&a, &b, dt),
    };
    let mut worst: f64 = 0.0;
    let mut biggest: f64 = 0.0;
    for i in 0..k.width * k.height {
        if truth.out_of_view[i] || truth.occluded[i] {
            continue;
        }
        let res = independent_flow(&flow, &k, &ego, i);
        worst = worst.max(res[0].hypot(res[1]));
        biggest = biggest.max(flow.magnitude(i) as f64);
    }
    assert!(biggest > 2.0, "the test moves the camera: {biggest}");
    assert!(worst < 0.1 * biggest, "residual {worst} px of {biggest} px");
}
