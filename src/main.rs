//! `minnav`: command-line entry point. Parses arguments, loads config, calls a driver.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use minnav::bench;
use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::sim::runner::{run, Method};
use minnav::sim::scenario::Scenario;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "minnav",
    version,
    about = "MinNav: minimalist monocular navigation for tiny quadrotors.\n\nOptical flow + uncertainty, active exploration, free-space alignment and a dodge reflex,\nevaluated in a closed-loop simulator against a metric-depth baseline."
)]
struct Cli {
    /// Configuration file (TOML). Defaults to the built-in config/default.toml.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Write the random scenario for a seed (TOML) to stdout or --out.
    Scenario {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Fly one scenario in the simulator and print outcome, path length, time and clearance.
    Sim {
        /// Random scenario seed (ignored with --scenario).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Scenario file (see `minnav scenario`).
        #[arg(long, conflicts_with = "seed")]
        scenario: Option<PathBuf>,
        /// Flow estimator for MinNav.
        #[arg(long, value_enum, default_value_t = FlowKind::Oracle)]
        flow: FlowKind,
        /// Skip the exploratory move (the paper's ablation).
        #[arg(long)]
        no_explore: bool,
        /// Fly the metric-depth baseline instead of MinNav.
        #[arg(long)]
        depth_baseline: bool,
        /// Top-down trajectory plot (SVG).
        #[arg(long, default_value = "sim-trajectory.svg")]
        plot: PathBuf,
        /// Write every camera frame with overlays (free-space contour, threat box) as PNG here.
        #[arg(long)]
        frames: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the benchmark suite: every method on every seed; markdown table and JSON report.
    Bench {
        /// Seed range, half-open: A..B.
        #[arg(long, default_value = "0..100")]
        seeds: String,
        /// Comma-separated methods: depth-baseline, minnav-oracle, minnav-oracle-no-explore,
        /// minnav-dis, minnav-dis-no-explore.
        #[arg(
            long,
            default_value = "depth-baseline,minnav-oracle,minnav-oracle-no-explore,minnav-dis,minnav-dis-no-explore"
        )]
        methods: String,
        /// JSON report path.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Markdown table path (also printed).
        #[arg(long)]
        markdown: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// The onboard app: camera, optical flow, MinNav, ArduCopter Guided over MAVLink
    /// (config [link], [fly]). Takes control only in GUIDED, armed and airborne.
    Fly {
        /// Arm and take off (GUIDED, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF to
        /// link.takeoff_altitude_m). Without it MinNav never arms: the pilot takes off.
        #[arg(long)]
        arm_and_takeoff: bool,
        /// Override link.connection (e.g. udpin:0.0.0.0:14550, /dev/ttyTHS1:921600).
        #[arg(long)]
        connection: Option<String>,
        /// Override fly.camera_source.
        #[arg(long)]
        camera: Option<String>,
        /// Play a video file camera in a loop (bench tests); otherwise its end is a camera stall.
        #[arg(long)]
        loop_video: bool,
    },
    /// The onboard app against an autopilot (ArduPilot SITL or the test double) with the
    /// simulator's renderer as the camera, drawing the scenario at the reported pose. Prints
    /// `success` or `failure <reason>`; exits 0 on success, 1 on failure.
    Sitl {
        /// Scenario file.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Random scenario seed (ignored with --scenario).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        arm_and_takeoff: bool,
        /// Override link.connection (SITL: tcpout:127.0.0.1:5760).
        #[arg(long)]
        connection: Option<String>,
        #[arg(long, value_enum, default_value_t = FlowKind::Oracle)]
        flow: FlowKind,
        /// Give up when control has not started within this many seconds (SITL needs about
        /// 45 s from boot for its position estimate and takeoff).
        #[arg(long, default_value_t = 120.0)]
        wait_s: f64,
    },
    /// Latency of the onboard app beyond inference at the camera resolution: frame conversion,
    /// flow field -> setpoint written (UDP), and the dodge path alone.
    BenchLatency {
        #[arg(long, default_value_t = 200)]
        iterations: usize,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// A test double of ArduCopter in Guided mode (for CI without SITL): serves MAVLink on
    /// --listen, moved by the simulator's vehicle model. Not an autopilot.
    AutopilotDouble {
        /// Where to listen: udpin:HOST:PORT or tcpin:HOST:PORT.
        #[arg(long, default_value = "udpin:127.0.0.1:14550")]
        listen: String,
        /// Seconds from boot until the position estimate is ready (SITL: about 41).
        #[arg(long, default_value_t = 2.0)]
        position_ready_s: f64,
        /// Heading at boot, degrees.
        #[arg(long, default_value_t = 0.0)]
        yaw_deg: f64,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Scheduled faults: heartbeat-loss@AT+FOR, mode@AT=MODE, reboot@AT (seconds; repeatable).
        #[arg(long = "fault")]
        faults: Vec<String>,
    },
}

fn parse_seeds(s: &str) -> Result<std::ops::Range<u64>> {
    let (a, b) = s
        .split_once("..")
        .with_context(|| format!("--seeds {s:?}: expected A..B, e.g. 0..100"))?;
    let a: u64 = a.trim().parse().with_context(|| format!("--seeds {s:?}: start is not a number"))?;
    let b: u64 = b.trim().parse().with_context(|| format!("--seeds {s:?}: end is not a number"))?;
    if b <= a {
        bail!("--seeds {s:?}: the range is empty; the end must be greater than the start");
    }
    Ok(a..b)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let cfg = match &cli.config {
        Some(p) => Config::load(p)?,
        None => Config::default_config(),
    };
    match cli.cmd {
        Cmd::Scenario { seed, out } => {
            let text = Scenario::generate(seed).to_toml();
            match out {
                Some(p) => std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?,
                None => print!("{text}"),
            }
        }
        Cmd::Sim {
            seed,
            scenario,
            flow,
            no_explore,
            depth_baseline,
            plot,
            frames,
            json,
        } => {
            let sc = match scenario {
                Some(p) => Scenario::load(&p)?,
                None => Scenario::generate(seed),
            };
            let method = if depth_baseline {
                Method::DepthBaseline
            } else {
                Method::MinNav {
                    flow,
                    explore: !no_explore,
                }
            };
            let res = if let Some(dir) = frames {
                std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                let mut writer = minnav::sim::frames::FrameWriter::new(dir);
                let r = run(&sc, &cfg, method, Some(&mut |f, fl, fs, th| writer.write(f, fl, fs, th)));
                writer.finish()?;
                r
            } else {
                run(&sc, &cfg, method, None)
            };
            std::fs::write(&plot, minnav::sim::plot::svg(&sc, &[&res])).with_context(|| format!("writing {}", plot.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&res)?);
            } else {
                println!("scenario: {}", res.scenario);
                println!("method: {}", res.method);
                println!(
                    "outcome: {}",
                    match &res.outcome {
                        minnav::sim::runner::Outcome::Success => "success".to_string(),
                        o => format!("failure ({})", serde_json::to_string(o)?),
                    }
                );
                println!("path length: {:.2} m", res.path_length_m);
                println!("time: {:.2} s", res.time_s);
                println!("min clearance: {:.3} m", res.min_clearance_m);
                println!("dodges: {}, iterations: {}, frames: {}", res.dodges, res.iterations, res.frames);
                println!("plot: {}", plot.display());
            }
        }
        Cmd::Bench {
            seeds,
            methods,
            json,
            markdown,
            threads,
        } => {
            let seeds = parse_seeds(&seeds)?;
            let ms: Vec<Method> = methods
                .split(',')
                .map(|m| Method::parse(m.trim()).with_context(|| format!("unknown method {m:?}; use depth-baseline, minnav-oracle, minnav-oracle-no-explore, minnav-dis or minnav-dis-no-explore")))
                .collect::<Result<_>>()?;
            let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
            let report = bench::run_suite(&cfg, seeds, &ms, threads, true);
            let table = bench::markdown(&report);
            println!("{table}");
            println!("wall time: {:.1} s", report.wall_time_s);
            if let Some(p) = markdown {
                std::fs::write(&p, &table).with_context(|| format!("writing {}", p.display()))?;
            }
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", p.display()))?;
            }
        }
        Cmd::Fly {
            arm_and_takeoff,
            connection,
            camera,
            loop_video,
        } => {
            let mut cfg = cfg.clone();
            if let Some(c) = connection {
                cfg.link.connection = c;
            }
            if let Some(c) = camera {
                cfg.fly.camera_source = c;
            }
            cfg.validate()?;
            let s = minnav::app::fly(
                &cfg,
                minnav::app::FlyOptions {
                    arm_and_takeoff,
                    loop_video,
                },
            )?;
            minnav::app::report(&s);
        }
        Cmd::Sitl {
            scenario,
            seed,
            arm_and_takeoff,
            connection,
            flow,
            wait_s,
        } => {
            let mut cfg = cfg.clone();
            if let Some(c) = connection {
                cfg.link.connection = c;
            }
            cfg.validate()?;
            if !(wait_s.is_finite() && wait_s > 0.0) {
                bail!("--wait-s {wait_s}: must be a positive number of seconds");
            }
            let sc = match scenario {
                Some(p) => Scenario::load(&p)?,
                None => Scenario::generate(seed),
            };
            let (s, result) = minnav::app::sitl::sitl(
                &cfg,
                &sc,
                minnav::app::sitl::SitlOptions {
                    arm_and_takeoff,
                    flow,
                    wait_s,
                },
            )?;
            minnav::app::report(&s);
            match result {
                Ok(()) => println!("success"),
                Err(why) => {
                    println!("failure {why}");
                    std::process::exit(1);
                }
            }
        }
        Cmd::BenchLatency { iterations, json } => {
            if iterations == 0 {
                bail!("--iterations 0: give at least 1");
            }
            let r = minnav::app::bench::run(&cfg, iterations)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                let p = |name: &str, s: &minnav::app::bench::Stats| {
                    println!(
                        "{name}: mean {:.2} ms, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                        s.mean_ms, s.p50_ms, s.p99_ms, s.max_ms
                    )
                };
                println!("{}x{} px, {} iterations", r.width_px, r.height_px, r.iterations);
                p("capture conversion (BGR -> gray)", &r.capture_conversion);
                p("flow field -> setpoint written", &r.flow_to_setpoint);
                p("  of which block-averaging to the perception resolution", &r.downsampling);
                p(
                    &format!(
                        "  of which perception at {}x{} (detector + free space)",
                        r.perception_width_px, r.perception_height_px
                    ),
                    &r.perception,
                );
                p(
                    "  of which navigator + supervisor + guard + MAVLink encode + UDP write",
                    &r.control_and_link,
                );
                p("detector alone", &r.detector);
                p(
                    "for comparison, perception on the full-resolution flow",
                    &r.full_resolution_perception,
                );
                p("dodge: confirming flow field -> dodge setpoint written", &r.dodge_flow_to_setpoint);
                let over = r.capture_conversion.mean_ms + r.flow_to_setpoint.mean_ms;
                println!("overhead beyond inference per frame (mean): {over:.2} ms");
                println!(
                    "dodge reaction from the first frame showing the object: {} frame interval(s) ({:.0} ms) + inference + {:.2} ms",
                    r.detector_frames - 1,
                    (r.detector_frames - 1) as f64 * 1e3 / r.camera_rate_hz,
                    r.capture_conversion.mean_ms + r.dodge_flow_to_setpoint.mean_ms
                );
            }
        }
        Cmd::AutopilotDouble {
            listen,
            position_ready_s,
            yaw_deg,
            duration_s,
            faults,
        } => {
            if !(position_ready_s.is_finite() && position_ready_s >= 0.0) {
                bail!("--position-ready-s {position_ready_s}: must be a number of seconds >= 0");
            }
            let faults = faults
                .iter()
                .map(|f| minnav::sim::autopilot::Fault::parse(f).map_err(anyhow::Error::msg))
                .collect::<Result<Vec<_>>>()?;
            let opts = minnav::sim::autopilot::AutopilotOptions {
                position_ready_s,
                yaw_rad: yaw_deg.to_radians(),
                faults,
                ..Default::default()
            };
            eprintln!("autopilot double (not ArduCopter) listening on {listen}");
            let ap = minnav::sim::autopilot::serve(&listen, cfg.vehicle.clone(), opts, cfg.sim.physics_rate_hz, duration_s)?;
            let p = ap.vehicle.position;
            println!(
                "double: mode {} armed {} landed {} position [{:.2}, {:.2}, {:.2}] arm requests {} setpoints accepted {} rejected {}",
                ap.mode.name(),
                ap.armed,
                ap.landed(),
                p.x,
                p.y,
                p.z,
                ap.arm_requests,
                ap.setpoints_accepted,
                ap.setpoints_rejected
            );
        }
    }
    Ok(())
}
