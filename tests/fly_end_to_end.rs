//! End-to-end flights in the closed-loop simulator.

use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::sim::runner::{run, Method, Outcome};
use minnav::sim::scenario::{Corridor, Motif, Scenario, StaticObstacle, Texture};

fn one_tree() -> Scenario {
    Scenario {
        name: "one-tree".into(),
        corridor: Corridor {
            length_m: 9.0,
            width_m: 4.5,
            height_m: 3.65,
            goal_heading_deg: 30.0,
            goal_distance_m: 7.0,
            start_y_m: 0.0,
            start_h_m: 1.3,
            start_yaw_offset_deg: 10.0,
            texture_seed: 3,
        },
        motifs: vec![Motif::StaticObstacles {
            obstacles: vec![StaticObstacle::Tree {
                x_m: 3.5,
                y_m: 0.1,
                radius_m: 0.25,
                height_m: 3.65,
                texture: Texture::Bark,
            }],
        }],
    }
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
