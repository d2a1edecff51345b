//! The simulator vehicle's answer to the dodge setpoint forms that `scripts/sitl-dodge-forms.py`
//! measures against ArduCopter SITL, computed the same way (hover, a 10 m/s^2 / 0.3 s push
//! east in each form at 50 Hz, then velocity 0; displacement at fixed times, peak speed, time
//! to 0.2 m). The JSON has the script's layout, so the model can be checked against (and its
//! `[vehicle]` parameters fitted to) a SITL measurement.

use crate::config::VehicleConfig;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use crate::sim::vehicle::Vehicle;
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;

/// The forms, in the script's order and with its names.
pub const FORMS: [&str; 5] = ["accel", "velaccel", "velstep", "velhold", "position"];
/// Times after the first command at which the displacement is reported, seconds.
pub const HORIZONS_S: [f64; 4] = [0.2, 0.3, 0.5, 1.0];

const ACCEL_M_S2: f64 = 10.0;
const PUSH_S: f64 = 0.3;
const HOLD_S: f64 = 0.6;
const STEP_M_S: f64 = 2.5;
const OFFSET_M: f64 = 0.7;
const COMMAND_RATE_HZ: f64 = 50.0;
const PHYSICS_RATE_HZ: f64 = 400.0;
const TRACK_S: f64 = 2.0;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FormResponse {
    /// Displacement along the push (m), keyed by the time in seconds as the script writes it.
    pub displacement_m: BTreeMap<String, f64>,
    pub peak_speed_m_s: f64,
    /// First time the displacement reaches 0.2 m (NaN: never within 2 s).
    #[serde(rename = "time_to_0.2_m_s")]
    pub time_to_0_2_m_s: f64,
}

/// The setpoint of `form` at `age` seconds after the first command, or None to keep the last.
fn command(form: &str, age: f64, start: &Point3<f64>) -> Option<Setpoint> {
    let east = Vector3::new(0.0, 1.0, 0.0);
    let push = if form == "velhold" { HOLD_S } else { PUSH_S };
    let yaw = Yaw::Rate(0.0);
    if age >= push {
        return (form != "position").then(|| Setpoint::hover(age));
    }
    Some(match form {
        "accel" => Setpoint::acceleration(age, SetpointFrame::LocalNed, east * ACCEL_M_S2, yaw),
        "velaccel" => Setpoint {
            accel_m_s2: Some(east * ACCEL_M_S2),
            ..Setpoint::velocity(age, SetpointFrame::LocalNed, east * (ACCEL_M_S2 * age).min(STEP_M_S), yaw)
        },
        "velstep" | "velhold" => Setpoint::velocity(age, SetpointFrame::LocalNed, east * STEP_M_S, yaw),
        "position" if age == 0.0 => Setpoint::position(age, SetpointFrame::LocalNed, start.coords + east * OFFSET_M, yaw),
        _ => return None,
    })
}

/// Fly one form from hover and report it; None for an unknown form name.
pub fn form_response(cfg: &VehicleConfig, form: &str) -> Option<FormResponse> {
    if !FORMS.contains(&form) {
        return None;
    }
    let start = Point3::new(0.0, 0.0, -1.5);
    let mut v = Vehicle::new(cfg.clone(), start, 0.0);
    v.set_setpoint(Setpoint::hover(0.0), 0.0);
    let dt = 1.0 / PHYSICS_RATE_HZ;
    let per_command = (PHYSICS_RATE_HZ / COMMAND_RATE_HZ).round() as usize;
    let steps = (TRACK_S * PHYSICS_RATE_HZ).round() as usize;
    let mut track = Vec::with_capacity(steps + 1);
    track.push((0.0, 0.0));
    let mut peak: f64 = 0.0;
    for i in 0..steps {
        let t = i as f64 * dt;
        if i % per_command == 0 {
            if let Some(sp) = command(form, t, &start) {
                v.set_setpoint(sp, t);
            }
        }
        v.step(t, dt);
        track.push((t + dt, v.position.y - start.y));
        peak = peak.max(v.velocity.y);
    }
    let at = |h: f64| {
        let i = track.partition_point(|(t, _)| *t < h).clamp(1, track.len() - 1);
        let ((t0, d0), (t1, d1)) = (track[i - 1], track[i]);
        d0 + (d1 - d0) * ((h - t0) / (t1 - t0)).clamp(0.0, 1.0)
    };
    Some(FormResponse {
        displacement_m: HORIZONS_S.iter().map(|h| (format!("{h:?}"), at(*h))).collect(),
        peak_speed_m_s: peak,
        time_to_0_2_m_s: track.iter().find(|(_, d)| *d >= 0.2).map_or(f64::NAN, |(t, _)| *t),
    })
}

/// Every form, keyed by name (the `mean` object of the script's JSON).
pub fn all_forms(cfg: &VehicleConfig) -> BTreeMap<String, FormResponse> {
    FORMS
        .iter()
        .filter_map(|f| form_response(cfg, f).map(|r| (f.to_string(), r)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// The default `[vehicle]` parameters reproduce ArduCopter SITL with
    /// config/arducopter-dodge.parm, as measured by scripts/sitl-dodge-forms.py.
    #[test]
    fn the_default_vehicle_answers_setpoints_as_arducopter_sitl_did() {
        let measured: serde_json::Value =
            serde_json::from_str(include_str!("../../docs/sitl/dodge-forms-dodge-parm.json")).expect("committed SITL measurement");
        let model = all_forms(&Config::default_config().vehicle);
        for form in FORMS {
            let m = &measured["mean"][form];
            let r = &model[form];
            for h in HORIZONS_S {
                let key = format!("{h:?}");
                let sitl = m["displacement_m"][&key].as_f64().expect("displacement in the measurement");
                let ours = r.displacement_m[&key];
                // Within 0.1 m, or 25 % of a large displacement.
                let tol = 0.1f64.max(0.25 * sitl.abs());
                assert!((ours - sitl).abs() <= tol, "{form} at {h} s: model {ours:.3} m, SITL {sitl:.3} m");
            }
            let sitl_peak = m["peak_speed_m_s"].as_f64().expect("peak speed in the measurement");
            assert!(
                (r.peak_speed_m_s - sitl_peak).abs() <= 0.3,
                "{form}: peak {:.2} m/s, SITL {sitl_peak:.2}",
                r.peak_speed_m_s
            );
        }
    }

    #[test]
    fn a_quicker_vehicle_moves_further_by_half_a_second() {
        let cfg = Config::default_config().vehicle;
        let quick = VehicleConfig {
            response_time_constant_s: cfg.response_time_constant_s / 4.0,
            ..cfg.clone()
        };
        let slow = form_response(&cfg, "accel").unwrap();
        let fast = form_response(&quick, "accel").unwrap();
        assert!(fast.displacement_m["0.5"] > slow.displacement_m["0.5"] + 0.05);
        assert!(fast.time_to_0_2_m_s < slow.time_to_0_2_m_s);
        assert!(form_response(&cfg, "teleport").is_none());
    }
}
