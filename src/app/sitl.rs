//! `minnav sitl`: the onboard app with the simulator's renderer as its camera. The scenario is
//! drawn at the pose the autopilot reports (LOCAL_POSITION_NED and ATTITUDE), collisions and
//! the goal line are checked on that pose, and the run ends with `success` or
//! `failure <reason>`. Works against ArduPilot SITL or the autopilot test double.
//!
//! The corridor is laid out when control starts: its axis points north (the goal direction),
//! its start line through the vehicle, its floor at the EKF origin's altitude. The scenario's
//! `goal_heading_deg` and `start_yaw_offset_deg` are not used (the autopilot decides where the
//! vehicle points at takeoff).

use super::latest::Latest;
use super::{drive, finish_recording, spawn_inference, Captured, Controller, InferenceOptions, RecordTo, Summary};
use crate::config::Config;
use crate::control::{Geofence, Goal, VehicleState};
use crate::flow::FlowKind;
use crate::geometry::{Intrinsics, Pose};
use crate::sim::render::Renderer;
use crate::sim::scenario::Scenario;
use crate::sim::scene::Scene;
use anyhow::Result;
use nalgebra::{Point3, Vector3};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub struct SitlOptions {
    pub arm_and_takeoff: bool,
    pub flow: FlowKind,
    /// Give up when control has not started within this many seconds.
    pub wait_s: f64,
    pub record: Option<RecordTo>,
}

/// Where the corridor lies in local NED: start point and control-start time.
#[derive(Clone, Copy, Debug)]
struct Layout {
    origin_ned: Point3<f64>,
    t0: f64,
}

impl Layout {
    fn corridor_point(&self, p_ned: &Point3<f64>, start_y_m: f64) -> Point3<f64> {
        Point3::new(p_ned.x - self.origin_ned.x, p_ned.y - self.origin_ned.y + start_y_m, p_ned.z)
    }
}

/// The vehicle state carried from its report time to `t` at the reported velocity (at most
/// [`MAX_EXTRAPOLATION_S`] ahead; a state from the future is used as it is).
fn extrapolate(s: &VehicleState, t: f64) -> VehicleState {
    let dt = (t - s.t).clamp(0.0, MAX_EXTRAPOLATION_S);
    VehicleState {
        t: s.t + dt,
        position_ned_m: s.position_ned_m + s.velocity_ned_m_s * dt,
        ..*s
    }
}

/// Longest gap between telemetry and a frame that is bridged by extrapolation (two telemetry
/// periods at 20 Hz); older telemetry is drawn where it was reported.
const MAX_EXTRAPOLATION_S: f64 = 0.1;

/// Run `scenario` against the autopilot at `cfg.link.connection`. Returns the summary and
/// `Ok(())` for success or `Err(reason)`.
pub fn sitl(cfg: &Config, scenario: &Scenario, opts: SitlOptions) -> Result<(Summary, Result<(), String>)> {
    let epoch = Instant::now();
    cfg.simulator_only_keys().map_err(anyhow::Error::msg)?;
    let est = crate::flow::build(opts.flow, &cfg.flow)?;
    let recorder = opts.record.as_ref().map(RecordTo::start).transpose()?;
    let rec = recorder.as_ref().map(|r| r.handle());
    let want_image = est.needs_images() || rec.is_some();
    let mut link = crate::link::mavlink::MavlinkLink::open_patiently(&cfg.link, opts.arm_and_takeoff, epoch, opts.wait_s, rec.clone())?;
    let c = scenario.corridor.clone();
    let r = cfg.vehicle.collision_radius_m;
    let layout: Arc<Mutex<Option<Layout>>> = Arc::new(Mutex::new(None));
    let outcome: Arc<Mutex<Option<Result<(), String>>>> = Arc::new(Mutex::new(None));
    let anchor = {
        let layout = layout.clone();
        let c = c.clone();
        Box::new(move |s: &VehicleState| {
            let p = s.position_ned_m;
            *layout.lock().unwrap_or_else(|e| e.into_inner()) = Some(Layout {
                origin_ned: p,
                t0: epoch.elapsed().as_secs_f64(),
            });
            let y0 = p.y - c.start_y_m;
            let goal = Goal {
                start: p,
                heading_rad: 0.0,
                distance_m: c.goal_distance_m,
            };
            let fence = Geofence {
                min: Point3::new(p.x - 1.0, y0 - c.width_m / 2.0 + r, -c.height_m + r),
                max: Point3::new(p.x + c.length_m - r, y0 + c.width_m / 2.0 - r, -r),
            };
            (goal, fence)
        })
    };
    let sim = cfg.for_flow(opts.flow).sim;
    let intr = Intrinsics::from_hfov(sim.render_width_px, sim.render_height_px, cfg.camera.hfov_deg);
    let telemetry = Arc::new(Mutex::new(None::<VehicleState>));
    let frames = Arc::new(Latest::new());
    let cam = {
        let (telemetry, frames, layout, outcome, rec) = (telemetry.clone(), frames.clone(), layout.clone(), outcome.clone(), rec.clone());
        let (scenario, rate, time_limit) = (scenario.clone(), cfg.camera.rate_hz, cfg.sim.time_limit_s);
        std::thread::Builder::new().name("sim-camera".into()).spawn(move || {
            let mut scene = Scene::from_scenario(&scenario);
            let renderer = Renderer::new(intr);
            let period = Duration::from_secs_f64(1.0 / rate);
            let mut next = Instant::now();
            let mut seq = 0;
            while !frames.is_closed() {
                let now_i = Instant::now();
                if next > now_i {
                    std::thread::sleep(next - now_i);
                }
                next += period;
                let lay = *layout.lock().unwrap_or_else(|e| e.into_inner());
                let state = *telemetry.lock().unwrap_or_else(|e| e.into_inner());
                let (Some(lay), Some(s)) = (lay, state) else { continue };
                let t = epoch.elapsed().as_secs_f64();
                // Telemetry and camera both run near 20 Hz but unsynchronised: drawing at the
                // last reported position would show two frames from one pose (zero flow), then
                // a double step. Carry the position on at the reported velocity to the frame time.
                let s = extrapolate(&s, t);
                let p = lay.corridor_point(&s.position_ned_m, scenario.corridor.start_y_m);
                let v: Vector3<f64> = s.velocity_ned_m_s;
                scene.update(t - lay.t0, &p, &v);
                let (dist, cat) = scene.distance(&p);
                let mut out = outcome.lock().unwrap_or_else(|e| e.into_inner());
                if out.is_none() {
                    if dist < r {
                        *out = Some(Err(format!(
                            "collision with {cat:?} at [{:.2}, {:.2}, {:.2}] (corridor x, y, height)",
                            p.x, p.y, -p.z
                        )
                        .to_lowercase()));
                    } else if p.x >= scenario.corridor.goal_distance_m {
                        *out = Some(Ok(()));
                    } else if t - lay.t0 > time_limit {
                        *out = Some(Err(format!("timeout after {time_limit} s at x = {:.2} m", p.x)));
                    }
                }
                drop(out);
                let frame = renderer.render(&scene, &Pose::new(p, s.attitude), t, want_image, true);
                if let Some(rec) = rec.as_ref().filter(|_| !frame.image.is_empty()) {
                    rec.camera_frame(t, intr.width, intr.height, frame.channels, &frame.image);
                }
                seq += 1;
                frames.put(
                    t,
                    Captured {
                        seq,
                        t,
                        width: intr.width,
                        height: intr.height,
                        gray: frame.image.clone(),
                        state: Some(s),
                        sim: Some(frame),
                    },
                );
            }
        })?
    };
    let (tx, mut rx) = tokio::sync::mpsc::channel(1);
    // Rendered at the perception resolution already.
    let inf = spawn_inference(est, InferenceOptions::for_flow(cfg, opts.flow, 1), frames.clone(), tx);
    let mut ctl = Controller::new(&cfg.for_flow(opts.flow), intr, anchor, epoch.elapsed().as_secs_f64());
    if let Some(rec) = rec {
        ctl.record_to(rec, opts.flow);
    }
    let wait_s = opts.wait_s;
    let mut stop = {
        let (outcome, layout) = (outcome.clone(), layout.clone());
        move |now: f64, _: Option<&VehicleState>| -> Option<String> {
            if let Some(o) = outcome.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                return Some(match o {
                    Ok(()) => "success".into(),
                    Err(e) => format!("failure {e}"),
                });
            }
            if layout.lock().unwrap_or_else(|e| e.into_inner()).is_none() && now > wait_s {
                let why = format!("no control within {wait_s} s");
                *outcome.lock().unwrap_or_else(|e| e.into_inner()) = Some(Err(why.clone()));
                return Some(format!("failure {why}"));
            }
            None
        }
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let summary = rt.block_on(drive(&mut link, &mut ctl, &mut rx, &frames, &telemetry, epoch, &mut stop));
    frames.close();
    drop(rx);
    let _ = cam.join();
    let _ = inf.join();
    let mut summary = summary?;
    finish_recording(recorder, opts.record.as_ref(), &mut summary)?;
    let result = outcome
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone()
        .unwrap_or_else(|| Err(format!("ended before an outcome: {} (link {:?})", summary.end, summary.link_state)));
    Ok((summary, result))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn frames_between_telemetry_reports_are_drawn_where_the_vehicle_has_got_to() {
        let s = VehicleState {
            t: 10.0,
            position_ned_m: Point3::new(1.0, 2.0, -1.5),
            velocity_ned_m_s: Vector3::new(1.0, -0.5, 0.2),
            attitude: UnitQuaternion::identity(),
        };
        let e = extrapolate(&s, 10.04);
        assert!((e.position_ned_m - Point3::new(1.04, 1.98, -1.492)).norm() < 1e-12);
        assert!((e.t - 10.04).abs() < 1e-12);
        // Bounded: stale telemetry is not carried on for ever.
        let far = extrapolate(&s, 12.0);
        assert!((far.position_ned_m - Point3::new(1.1, 1.95, -1.48)).norm() < 1e-12);
        // A report newer than the frame clock is used as reported.
        assert_eq!(extrapolate(&s, 9.9).position_ned_m, s.position_ned_m);
    }
}
