//! `minnav`: command-line entry point. Parses arguments, loads config, calls a driver.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use minnav::bench;
use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::record::writer::{Compression, ImageFormat, RecordOptions, Recorder};
use minnav::sim::runner::{run_recorded, Method};
use minnav::sim::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
        /// Flow estimator for MinNav: onnx, the shipped network (flow.onnx_model_path, through
        /// ONNX Runtime: scripts/setup-debian.sh installs it); oracle, the renderer's exact flow;
        /// dis or farneback, OpenCV's.
        #[arg(long, value_enum, default_value_t = FlowKind::Onnx)]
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
        /// Write the flight's frame pairs here as flow training data, in gen-data's layout
        /// (frames, the renderer's exact flow, occlusion and moving-object masks, manifest.json;
        /// a manifest another seed's flight wrote there is kept and extended, so two flights
        /// at once need folders of their own: scripts/train/closed-loop-pairs.sh): every
        /// --pairs-every-th pair, and every pair with an object that moves on its own in view or,
        /// where the flow has a motion head, with static pixels the head calls moving at the
        /// detector's min_moving_prob (hard negatives)
        #[arg(long)]
        pairs: Option<PathBuf>,
        /// With --pairs: keep every this-many-th pair besides those (0: only those)
        #[arg(long, default_value_t = 10, requires = "pairs")]
        pairs_every: usize,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        rec: RecordArgs,
    },
    /// Replay a recording through the same core and compare its decisions with the recorded
    /// ones (exit status 1 if any differs), or summarise it with --info.
    ///
    /// Replay feeds the recorded perception inputs (exact flow fields), percept arrival times
    /// and vehicle states to the core in recorded order, as fast as it runs. Without --config
    /// the recorded config is used; with --config, the first decision that differs is shown.
    Replay {
        /// The recording (from `minnav sim`, `fly` or `sitl` with --record).
        #[arg(value_name = "FILE.mcap")]
        file: PathBuf,
        /// Only summarise: channels, message counts, rates, duration, metadata, completeness.
        #[arg(long)]
        info: bool,
        /// Write the replayed flight (recorded inputs, new percepts and decisions) here.
        #[arg(long, value_name = "NEW.mcap", conflicts_with = "info")]
        out: Option<PathBuf>,
        /// Print the summary or the replay report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Measure the recorder under a flight's load in real time: synthetic camera frames at
    /// --fps, telemetry at --control-hz, perception inputs at --perception-hz. Reports dropped
    /// frames, telemetry read back from the file, and bytes per minute.
    BenchRecord {
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        #[arg(long, default_value_t = 640)]
        width: usize,
        #[arg(long, default_value_t = 480)]
        height: usize,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Control steps per second (each: vehicle state, decision, setpoint, MAVLink in/out).
        #[arg(long, default_value_t = 120.0)]
        control_hz: f64,
        /// Perception inputs per second (flow field at the simulator's render size).
        #[arg(long, default_value_t = 20.0)]
        perception_hz: f64,
        #[arg(long, value_enum, default_value_t = ImageFormat::Jpeg)]
        image_format: ImageFormat,
        #[arg(long, value_enum, default_value_t = Compression::Zstd)]
        compression: Compression,
        /// The recording written (kept, so its size can be checked).
        #[arg(long, default_value = "bench-record.mcap")]
        out: PathBuf,
        /// Push everything as fast as possible instead of at the real rates (overload test).
        #[arg(long)]
        unpaced: bool,
    },
    /// Run the benchmark suite: every method on every seed; markdown table and JSON report.
    Bench {
        /// Seed range, half-open: A..B.
        #[arg(long, default_value = "0..100")]
        seeds: String,
        /// Comma-separated methods: depth-baseline, minnav-oracle, minnav-oracle-no-explore,
        /// minnav-dis, minnav-dis-no-explore, minnav-farneback(-no-explore), minnav-onnx,
        /// minnav-onnx-no-explore (the network, flow.onnx_model_path).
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
    /// Write flow training / evaluation pairs: DIR/<id>/frame1.png, frame2.png (8-bit
    /// grayscale), flow.flo (Middlebury; unknown flow = 1e10), occlusion.png, moving.png
    /// (255 on objects that move on their own), and DIR/manifest.json (per pair: id,
    /// generator, split). Deterministic per seed.
    GenData {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        count: usize,
        #[arg(long, default_value_t = 256)]
        width: usize,
        #[arg(long, default_value_t = 192)]
        height: usize,
        /// chairs: FlyingChairs-like 2-D layers; sim: the simulator's 3-D scenes; mixed: both.
        #[arg(long, value_enum, default_value_t = minnav::dataset::Kind::Mixed)]
        kind: minnav::dataset::Kind,
        /// With --kind mixed: share of 3-D pairs.
        #[arg(long, default_value_t = 0.5)]
        sim_fraction: f64,
        /// Share of 3-D pairs with the closed loop's slow motion: hover or up to 0.4 m/s over one
        /// frame interval, static flow mostly under a pixel (motion "creep" in the manifest). 0
        /// keeps every other pair as it is
        #[arg(long, default_value_t = 0.0)]
        creep_fraction: f64,
        /// Share of 3-D pairs whose moving objects (at least one) are thrown at the camera, as
        /// the closed loop's throws come: their image grows where it is. 0 keeps every other
        /// pair as it is
        #[arg(long, default_value_t = 0.0)]
        approach_fraction: f64,
        /// Share of 3-D pairs with the closed loop's forward leg: 0.6 to 1.4 m/s straight ahead
        /// over one frame interval, past static scenery only unless the pair is an approach pair
        /// too (motion "cruise"); with --creep-fraction, the two must add up to 1 or less. 0 keeps
        /// every other pair as it is
        #[arg(long, default_value_t = 0.0)]
        cruise_fraction: f64,
        /// Share of 3-D pairs with the camera before or up to 0.3 m into a gap wall's hole,
        /// looking through it, as the navigator passes one (where the scenario's wall has a
        /// hole): the rim, where the far scene shows behind the near wall, is static. Drawn on
        /// its own. 0 keeps every other pair as it is
        #[arg(long, default_value_t = 0.0)]
        pass_fraction: f64,
        /// Share of 3-D pairs with objects thrown at the camera as the closed loop's throws come
        /// into view from afar: 0.1 to 0.15 m in radius, 1.6 to 5 m away, 2 to 5 m/s (the small
        /// far objects a detector sees least). Drawn on its own. 0 keeps every other pair as it is
        #[arg(long, default_value_t = 0.0)]
        far_throw_fraction: f64,
        /// Share of 3-D pairs with one to three balls and boxes of the thrown objects' sizes and
        /// textures lying still on the floor in view, as the closed loop's throws lie once they
        /// land: static, however much they look like the thrown ones. Drawn on its own. 0 keeps
        /// every other pair as it is
        #[arg(long, default_value_t = 0.0)]
        resting_fraction: f64,
        #[arg(long, default_value_t = 0.1)]
        val_fraction: f64,
        #[arg(long, default_value_t = 0.1)]
        test_fraction: f64,
        /// 3-D camera's horizontal field of view (default: camera.hfov_deg).
        #[arg(long)]
        hfov_deg: Option<f64>,
        /// Write the clean renders (no photometric augmentation, blur or noise).
        #[arg(long)]
        no_augment: bool,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Optical flow between two images: writes DIR/flow.png (Middlebury colour wheel),
    /// DIR/uncertainty.png (heat map of sigma), DIR/flow.flo and DIR/uncertainty.flo
    /// (sigma_u, sigma_v in pixels, as a .flo); with a network that has a motion head, also
    /// DIR/moving.png (its probability of independent motion, 0..255).
    Flow {
        /// First image (any format OpenCV reads; colour is converted to gray).
        a: PathBuf,
        /// Second image, same size.
        b: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = FlowKind::Dis)]
        flow: FlowKind,
        /// Flow magnitude at full colour saturation, pixels (default: the largest in the field).
        #[arg(long)]
        max_flow_px: Option<f32>,
        /// Sigma shown brightest in the heat map, pixels (default: its 99th percentile).
        #[arg(long)]
        max_sigma_px: Option<f32>,
    },
    /// Score flow estimators on a directory of pairs (<pair>/frame1.png, frame2.png, flow.flo;
    /// occlusion.png optional): EPE, Fl-all, EPE on visible pixels, Spearman(sigma, error),
    /// sparsification curve and AUSE, side by side. Unknown ground truth (> 1e9) is skipped.
    EvalFlow {
        dir: PathBuf,
        /// Estimators, comma-separated or repeated (default: dis, farneback, and onnx when the
        /// model file exists).
        #[arg(long, value_enum, value_delimiter = ',')]
        flow: Vec<FlowKind>,
        /// Only the pairs the manifest (DIR/manifest.json from gen-data) puts in this split.
        #[arg(long, value_enum)]
        split: Option<minnav::dataset::Split>,
        /// Score at most this many pairs (the first in path order).
        #[arg(long)]
        limit: Option<usize>,
        /// Write the report as JSON (per estimator: name, epe, fl_all (percent), spearman, ...).
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Count a pair an estimator fails on instead of stopping.
        #[arg(long)]
        keep_going: bool,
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
        #[command(flatten)]
        rec: RecordArgs,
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
        #[command(flatten)]
        rec: RecordArgs,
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
    /// How the simulator's vehicle model answers the dodge setpoint forms that
    /// scripts/sitl-dodge-forms.py measures against ArduCopter SITL (push 10 m/s^2 for 0.3 s
    /// east, then velocity 0): displacement at 0.2, 0.3, 0.5 and 1 s, peak speed, time to 0.2 m.
    /// With --compare, side by side with such a measurement, to check or fit `[vehicle]`.
    VehicleResponse {
        /// A JSON file written by `scripts/sitl-dodge-forms.py --json` (e.g. docs/sitl/dodge-forms-dodge-parm.json).
        #[arg(long)]
        compare: Option<PathBuf>,
        /// Write the model's answers here, in the script's JSON layout.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// `--record` and `--image-format`, the same on `sim`, `fly` and `sitl`.
#[derive(clap::Args)]
struct RecordArgs {
    /// Record the flight to this MCAP file: camera frames, flow and uncertainty images,
    /// percepts (as image annotations and JSON), navigator state, decisions and every setpoint,
    /// vehicle pose; on `fly` and `sitl` also every MAVLink frame in and out (raw and decoded);
    /// config and model hash in its metadata. Open it in Foxglove, or `minnav replay` it.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// How --record stores camera frames: jpeg (smallest), png (lossless) or raw.
    #[arg(long, value_enum, default_value_t = ImageFormat::Jpeg, requires = "record")]
    image_format: ImageFormat,
}

impl RecordArgs {
    /// The `minnav` metadata record of this run: config, command line, flow estimator, and
    /// `extra` (scenario, method).
    fn metadata(&self, cfg: &Config, flow: &str, extra: &[(&str, String)]) -> BTreeMap<String, String> {
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        let mut m = minnav::record::flight_metadata(cfg, &command, flow, None);
        for (k, v) in extra {
            m.insert(k.to_string(), v.clone());
        }
        m
    }

    /// For `fly` and `sitl`.
    fn app(&self, cfg: &Config, flow: FlowKind, extra: &[(&str, String)]) -> Option<minnav::app::RecordTo> {
        let path = self.record.clone()?;
        Some(minnav::app::RecordTo {
            path,
            image_format: self.image_format,
            metadata: self.metadata(cfg, &flow_name(flow), extra),
        })
    }
}

fn flow_name(flow: FlowKind) -> String {
    format!("{flow:?}").to_lowercase()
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
            pairs,
            pairs_every,
            json,
            rec,
        } => {
            if !plot.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg")) {
                anyhow::bail!(
                    "--plot {}: the trajectory plot is written as SVG; give a file name ending in .svg",
                    plot.display()
                );
            }
            // Pairs' ids: the seed, or a scenario file's texture seed.
            let pair_seed = if scenario.is_some() { None } else { Some(seed) };
            let sc = match scenario {
                Some(p) => Scenario::load(&p)?,
                None => Scenario::generate(seed),
            };
            let pair_seed = pair_seed.unwrap_or(sc.corridor.texture_seed);
            let method = if depth_baseline {
                Method::DepthBaseline
            } else {
                minnav::flow::build(flow, &cfg.flow).with_context(|| format!("--flow {}", flow.name()))?;
                Method::MinNav {
                    flow,
                    explore: !no_explore,
                }
            };
            let record = rec.record.clone();
            let recorder = match &record {
                Some(p) => {
                    let flow = match method {
                        Method::MinNav { flow, .. } => flow_name(flow),
                        Method::DepthBaseline => "none (depth baseline)".into(),
                    };
                    let meta = rec.metadata(&cfg, &flow, &[("scenario", sc.to_toml()), ("method", method.name())]);
                    // Virtual time: wait for the writer rather than drop frames.
                    let opts = RecordOptions {
                        image_format: rec.image_format,
                        wait_when_full: true,
                        ..RecordOptions::default()
                    };
                    Some(Recorder::create(p, opts, meta)?)
                }
                None => None,
            };
            let handle = recorder.as_ref().map(|r| r.handle());
            let mut writer = match frames {
                Some(dir) => {
                    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                    Some(minnav::sim::frames::FrameWriter::new(dir))
                }
                None => None,
            };
            let mut pair_writer = match &pairs {
                Some(dir) => {
                    let gate = match method {
                        Method::MinNav { flow, .. } => cfg.for_flow(flow).detector.min_moving_prob,
                        Method::DepthBaseline => 0.0,
                    };
                    // Without a gate (no motion head) no static pixel counts as called moving.
                    let gate = if gate > 0.0 { gate as f32 } else { f32::INFINITY };
                    Some(
                        minnav::sim::pairs::PairWriter::create(dir.clone(), pairs_every, gate, pair_seed)
                            .with_context(|| format!("--pairs {}", dir.display()))?,
                    )
                }
                None => None,
            };
            let res = if writer.is_some() || pair_writer.is_some() {
                let mut hook = |f: &minnav::sim::render::Frame,
                                fl: Option<&minnav::flow::FlowField>,
                                fs: Option<&minnav::perception::free_space::FreeSpace>,
                                th: Option<&minnav::perception::detector::Threat>| {
                    if let Some(w) = writer.as_mut() {
                        w.write(f, fl, fs, th);
                    }
                    if let Some(w) = pair_writer.as_mut() {
                        w.write(f, fl);
                    }
                };
                run_recorded(&sc, &cfg, method, Some(&mut hook), handle.as_ref())
            } else {
                run_recorded(&sc, &cfg, method, None, handle.as_ref())
            };
            if let Some(w) = writer {
                w.finish()?;
            }
            if let (Some(w), Some(dir)) = (pair_writer, &pairs) {
                let source = format!("minnav sim, scenario {}, flow {} ({})", res.scenario, flow.name(), method.name());
                let m = w
                    .finish(cfg.camera.hfov_deg, source)
                    .with_context(|| format!("--pairs {}", dir.display()))?;
                eprintln!("pairs: {} listed in {}", m.pairs.len(), dir.join("manifest.json").display());
            }
            drop(handle);
            let rec_stats = match recorder {
                Some(r) => Some(r.finish()?),
                None => None,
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
                if let (Some(p), Some(st)) = (&record, &rec_stats) {
                    println!("{}", st.describe(p));
                }
            }
        }
        Cmd::Replay { file, info, out, json } => {
            let rec = minnav::record::Recording::open(&file)?;
            if info {
                let i = minnav::record::reader::info(&rec)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&i)?);
                } else {
                    print!("{i}");
                }
                return Ok(());
            }
            let cfg = match &cli.config {
                Some(_) => cfg,
                None => minnav::record::replay::recorded_config(&rec)?,
            };
            let writer = match &out {
                Some(p) => {
                    // The recorded `minnav` metadata, with this replay's command and config.
                    let (_, meta) = minnav::record::replay::setup(&rec)?;
                    let image_format = minnav::record::replay::image_format(&rec)?;
                    let mut m: BTreeMap<String, String> = meta.get("minnav").cloned().unwrap_or_default();
                    let config = toml::to_string(&cfg)?;
                    m.insert("replay_of".into(), file.display().to_string());
                    m.insert("command".into(), std::env::args().collect::<Vec<_>>().join(" "));
                    m.insert("config_sha256".into(), minnav::record::sha256_hex(config.as_bytes()));
                    m.insert("config".into(), config);
                    let w = Recorder::create(
                        p,
                        RecordOptions {
                            image_format,
                            wait_when_full: true,
                            ..RecordOptions::default()
                        },
                        m,
                    )?;
                    Some(w)
                }
                None => None,
            };
            let t0 = std::time::Instant::now();
            let handle = writer.as_ref().map(|w| w.handle());
            let report = minnav::record::replay::replay(&rec, &cfg, handle.as_ref())?;
            drop(handle);
            let wall = t0.elapsed().as_secs_f64();
            if let Some(w) = writer {
                w.finish()?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!(
                    "replayed {}: {:.2} s of flight in {:.2} s ({:.0}x real time)",
                    file.display(),
                    report.recorded_s,
                    wall,
                    report.recorded_s / wall.max(1e-9)
                );
                println!(
                    "config: {}",
                    if report.same_config {
                        "as recorded"
                    } else {
                        "differs from the recorded one"
                    }
                );
                println!(
                    "perception inputs: {}, percepts: {} ({} differ), decisions: {} ({} differ)",
                    report.perception_inputs, report.percepts, report.percepts_differing, report.decisions, report.decisions_differing
                );
                if let Some(t) = &report.truncated {
                    println!("recording cut off at byte offset {}: {}; replayed up to the cut", t.offset, t.what);
                }
                match &report.first_difference {
                    None => println!("identical: every decision matches the recording"),
                    Some(d) => {
                        println!(
                            "first difference: {} #{} at t = {:.4} s (record at byte offset {})",
                            d.topic, d.index, d.t, d.offset
                        );
                        println!("  recorded: {}", d.recorded);
                        println!("  replayed: {}", d.replayed);
                    }
                }
                if let Some(p) = &out {
                    println!("replayed flight written to {}", p.display());
                }
            }
            if !report.identical() {
                std::process::exit(1);
            }
        }
        Cmd::BenchRecord {
            seconds,
            width,
            height,
            fps,
            control_hz,
            perception_hz,
            image_format,
            compression,
            out,
            unpaced,
        } => {
            let o = minnav::record::bench::BenchRecordOptions {
                seconds,
                width,
                height,
                fps,
                control_hz,
                perception_hz,
                flow_width: cfg.sim.render_width_px,
                flow_height: cfg.sim.render_height_px,
                out,
                record: RecordOptions {
                    image_format,
                    compression,
                    ..RecordOptions::default()
                },
                unpaced,
            };
            let report = minnav::record::bench::run(&o)?;
            print!("{report}");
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
                .map(|m| {
                    Method::parse(m.trim()).with_context(|| {
                        format!(
                            "unknown method {m:?}; use one of {}",
                            Method::all().iter().map(|m| m.name()).collect::<Vec<_>>().join(", ")
                        )
                    })
                })
                .collect::<Result<_>>()?;
            // Fail before the suite, not once per scene, when an estimator cannot be built
            // (the network's model or runtime missing).
            for m in &ms {
                if let Method::MinNav { flow, .. } = m {
                    minnav::flow::build(*flow, &cfg.flow).with_context(|| format!("method {}", m.name()))?;
                }
            }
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
        Cmd::GenData {
            out,
            seed,
            count,
            width,
            height,
            kind,
            sim_fraction,
            creep_fraction,
            approach_fraction,
            cruise_fraction,
            pass_fraction,
            far_throw_fraction,
            resting_fraction,
            val_fraction,
            test_fraction,
            hfov_deg,
            no_augment,
            threads,
        } => {
            let opts = minnav::dataset::GenOptions {
                seed,
                count,
                width,
                height,
                kind,
                sim_fraction,
                val_fraction,
                test_fraction,
                hfov_deg: hfov_deg.unwrap_or(cfg.camera.hfov_deg),
                augment: !no_augment,
                creep_fraction,
                approach_fraction,
                cruise_fraction,
                pass_fraction,
                far_throw_fraction,
                resting_fraction,
            };
            opts.validate()?;
            let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
            let bar = indicatif::ProgressBar::new(count as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} pairs, {per_sec}, eta {eta}").expect("template"));
            let t0 = std::time::Instant::now();
            let m = minnav::dataset::generate(&out, &opts, threads, &|n| bar.set_position(n as u64))?;
            bar.finish_and_clear();
            let split = |s: minnav::dataset::Split| m.pairs.iter().filter(|p| p.split == s).count();
            let sim = m.pairs.iter().filter(|p| p.generator == minnav::dataset::Generator::Sim).count();
            println!(
                "wrote {} pairs ({} 2-D, {} 3-D) of {}x{} to {} in {:.1} s: train {}, val {}, test {}",
                m.pairs.len(),
                m.pairs.len() - sim,
                sim,
                width,
                height,
                out.display(),
                t0.elapsed().as_secs_f64(),
                split(minnav::dataset::Split::Train),
                split(minnav::dataset::Split::Val),
                split(minnav::dataset::Split::Test)
            );
        }
        Cmd::Flow {
            a,
            b,
            out,
            flow,
            max_flow_px,
            max_sigma_px,
        } => {
            let (wa, ha, da) = minnav::dataset::read_gray(&a)?;
            let (wb, hb, db) = minnav::dataset::read_gray(&b)?;
            if (wa, ha) != (wb, hb) {
                bail!(
                    "{} is {wa}x{ha} but {} is {wb}x{hb}: the two frames must have the same size",
                    a.display(),
                    b.display()
                );
            }
            let mut est = minnav::flow::build(flow, &cfg.flow).with_context(|| format!("--flow {}", flow.name()))?;
            let pair = minnav::flow::FramePair {
                prev: minnav::flow::Gray {
                    width: wa,
                    height: ha,
                    data: &da,
                },
                next: minnav::flow::Gray {
                    width: wb,
                    height: hb,
                    data: &db,
                },
                t_prev: 0.0,
                t_next: 1.0,
                truth: None,
            };
            let t0 = std::time::Instant::now();
            let f = est.estimate(&pair).with_context(|| format!("--flow {}", flow.name()))?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let (rgb, rad) = minnav::flow::viz::flow_rgb(&f.u, &f.v, max_flow_px);
            minnav::flow::viz::write_rgb_png(&out.join("flow.png"), wa, ha, &rgb)?;
            let sigma: Vec<f32> = f.sigma_u.iter().zip(&f.sigma_v).map(|(x, y)| x.hypot(*y)).collect();
            let mut sorted = sigma.clone();
            sorted.sort_by(f32::total_cmp);
            let p99 = sorted[(sorted.len() - 1) * 99 / 100];
            let smax = max_sigma_px.unwrap_or(p99).max(1e-3);
            minnav::flow::viz::write_sigma_png(&out.join("uncertainty.png"), wa, ha, &sigma, smax)?;
            minnav::flow::flo::Flo::new(wa, ha, f.u.clone(), f.v.clone())?.write(&out.join("flow.flo"))?;
            minnav::flow::flo::Flo::new(wa, ha, f.sigma_u.clone(), f.sigma_v.clone())?.write(&out.join("uncertainty.flo"))?;
            let mean = f.u.iter().zip(&f.v).map(|(u, v)| u.hypot(*v) as f64).sum::<f64>() / f.u.len() as f64;
            println!("{}x{} px, flow {} in {ms:.1} ms", wa, ha, est.name());
            println!("flow: mean {mean:.2} px, largest {rad:.2} px (full saturation in flow.png at {rad:.2} px)");
            println!(
                "sigma: mean {:.3} px, 99th percentile {p99:.3} px (brightest in uncertainty.png at {smax:.3} px)",
                sigma.iter().map(|s| *s as f64).sum::<f64>() / sigma.len() as f64
            );
            if f.moving.is_empty() {
                println!("wrote {}/flow.png, uncertainty.png, flow.flo, uncertainty.flo", out.display());
            } else {
                let grey: Vec<u8> = f.moving.iter().map(|p| (p * 255.0).round() as u8).collect();
                minnav::dataset::write_gray_png(&out.join("moving.png"), wa, ha, &grey)?;
                let over = f.moving.iter().filter(|p| **p >= 0.5).count();
                println!(
                    "moving: {over} pixels ({:.2} %) at probability 0.5 or more",
                    100.0 * over as f64 / f.moving.len() as f64
                );
                println!(
                    "wrote {}/flow.png, uncertainty.png, moving.png, flow.flo, uncertainty.flo",
                    out.display()
                );
            }
        }
        Cmd::EvalFlow {
            dir,
            flow,
            split,
            limit,
            json,
            keep_going,
        } => {
            let kinds = if flow.is_empty() {
                let mut k = vec![FlowKind::Dis, FlowKind::Farneback];
                match minnav::flow::onnx::resolve_model(&cfg.flow.onnx_model_path) {
                    Ok(_) => k.insert(0, FlowKind::Onnx),
                    Err(_) => eprintln!("note: no flow model at {} yet; scoring dis and farneback", cfg.flow.onnx_model_path),
                }
                k
            } else {
                flow
            };
            if kinds.contains(&FlowKind::Oracle) {
                bail!("--flow oracle needs the simulator's ground truth, which a directory of image pairs has not got; use onnx, dis or farneback");
            }
            let mut ests = kinds
                .iter()
                .map(|k| minnav::flow::build(*k, &cfg.flow).with_context(|| format!("--flow {}", k.name())))
                .collect::<Result<Vec<_>>>()?;
            let mut pairs = minnav::flow::eval::find_pairs(&dir, split)?;
            if let Some(n) = limit {
                if n == 0 {
                    bail!("--limit 0: give at least 1");
                }
                pairs.truncate(n);
            }
            let bar = indicatif::ProgressBar::new(pairs.len() as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} pairs, eta {eta}").expect("template"));
            let report = minnav::flow::eval::evaluate(&dir, split, &pairs, &mut ests, keep_going, &|n| bar.set_position(n as u64))?;
            bar.finish_and_clear();
            print!("{report}");
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", p.display()))?;
            }
        }
        Cmd::Fly {
            arm_and_takeoff,
            connection,
            camera,
            loop_video,
            rec,
        } => {
            let mut cfg = cfg.clone();
            if let Some(c) = connection {
                cfg.link.connection = c;
            }
            if let Some(c) = camera {
                cfg.fly.camera_source = c;
            }
            cfg.validate()?;
            let record = rec.app(&cfg, cfg.fly.flow, &[("camera_source", cfg.fly.camera_source.clone())]);
            let s = minnav::app::fly(
                &cfg,
                minnav::app::FlyOptions {
                    arm_and_takeoff,
                    loop_video,
                    record,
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
            rec,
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
                    record: rec.app(&cfg, flow, &[("scenario", sc.to_toml())]),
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
        Cmd::VehicleResponse { compare, json } => vehicle_response(&cfg, compare.as_deref(), json.as_deref())?,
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

/// `minnav vehicle-response`: the model's answers, and a measurement's beside them.
fn vehicle_response(cfg: &Config, compare: Option<&Path>, json: Option<&Path>) -> Result<()> {
    use minnav::sim::response::{all_forms, HORIZONS_S};
    let model = all_forms(&cfg.vehicle);
    let measured: Option<serde_json::Value> = match compare {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading --compare {}", p.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text).with_context(|| {
                format!(
                    "--compare {}: not JSON; give a file written by scripts/sitl-dodge-forms.py --json",
                    p.display()
                )
            })?;
            if !v["mean"].is_object() {
                bail!(
                    "--compare {}: no \"mean\" object; give a file written by scripts/sitl-dodge-forms.py --json",
                    p.display()
                );
            }
            Some(v)
        }
        None => None,
    };
    let hs: Vec<String> = HORIZONS_S.iter().map(|h| format!("{h:?}")).collect();
    println!(
        "| form | source | {} | peak m/s | to 0.2 m s |",
        hs.iter().map(|h| format!("{h} s (m)")).collect::<Vec<_>>().join(" | ")
    );
    println!("|---|---|{}---|---|", "---|".repeat(hs.len()));
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
    for (form, r) in minnav::sim::response::FORMS.iter().filter_map(|f| model.get(*f).map(|r| (f, r))) {
        let d: Vec<String> = hs.iter().map(|h| cell(r.displacement_m.get(h).copied())).collect();
        println!(
            "| {form} | model | {} | {:.2} | {} |",
            d.join(" | "),
            r.peak_speed_m_s,
            cell(Some(r.time_to_0_2_m_s))
        );
        if let Some(m) = measured.as_ref().map(|v| &v["mean"][*form]) {
            let d: Vec<String> = hs.iter().map(|h| cell(m["displacement_m"][h].as_f64())).collect();
            println!(
                "| {form} | measured | {} | {} | {} |",
                d.join(" | "),
                cell(m["peak_speed_m_s"].as_f64()),
                cell(m["time_to_0.2_m_s"].as_f64())
            );
        }
    }
    if let Some(p) = json {
        let out = serde_json::json!({ "source": "minnav vehicle-response", "vehicle": cfg.vehicle, "mean": model });
        std::fs::write(p, serde_json::to_string_pretty(&out)? + "\n").with_context(|| format!("writing --json {}", p.display()))?;
    }
    Ok(())
}
