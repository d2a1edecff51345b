//! The single arbiter. Dodge preempts the navigator; every setpoint is checked before it
//! leaves: finite, fresh, within speed and acceleration limits, and inside the geofence. A
//! setpoint that fails a check is replaced by hover, with the reason.

use super::setpoint::{Setpoint, SetpointFrame};
use super::{Geofence, VehicleState};
use crate::config::SupervisorConfig;
use crate::geometry::heading_to_ned;
use nalgebra::Vector3;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Source {
    Navigator,
    Dodge,
    /// Nothing valid to send: hover.
    Fallback,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Rejection {
    NotFinite,
    Stale { age_s: f64 },
    TooFast { speed_m_s: f64 },
    TooHardAccel { accel_m_s2: f64 },
    NoCommand,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Decision {
    pub setpoint: Setpoint,
    pub source: Source,
    pub rejected: Option<Rejection>,
    /// Components removed by the geofence.
    pub fenced: bool,
}

#[derive(Clone, Debug)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    fence: Geofence,
}

impl Supervisor {
    pub fn new(cfg: SupervisorConfig, fence: Geofence) -> Self {
        Self { cfg, fence }
    }

    pub fn fence(&self) -> &Geofence {
        &self.fence
    }

    fn check(&self, sp: &Setpoint, now: f64) -> Result<(), Rejection> {
        if !sp.is_finite() {
            return Err(Rejection::NotFinite);
        }
        let age = now - sp.t;
        if !(0.0..=self.cfg.max_command_age_s).contains(&age) {
            return Err(Rejection::Stale { age_s: age });
        }
        if let Some(v) = sp.velocity_m_s {
            if v.norm() > self.cfg.max_speed_m_s {
                return Err(Rejection::TooFast { speed_m_s: v.norm() });
            }
        }
        if let Some(a) = sp.accel_m_s2 {
            if a.norm() > self.cfg.max_accel_m_s2 + 1e-9 {
                return Err(Rejection::TooHardAccel { accel_m_s2: a.norm() });
            }
        }
        Ok(())
    }

    /// Remove motion toward any geofence face the vehicle is within the margin of; clamp
    /// position targets inside the fence.
    fn fence_setpoint(&self, mut sp: Setpoint, state: &VehicleState) -> (Setpoint, bool) {
        let yaw = state.yaw();
        let to_ned = |v: Vector3<f64>| match sp.frame {
            SetpointFrame::LocalNed => v,
            SetpointFrame::BodyNed => heading_to_ned(&v, yaw),
        };
        let p = state.position_ned_m;
        let m = self.cfg.geofence_margin_m;
        let mut fenced = false;
        let mut clip = |v: Vector3<f64>| {
            let mut out = v;
            for i in 0..3 {
                if (p[i] - self.fence.min[i] < m && out[i] < 0.0) || (self.fence.max[i] - p[i] < m && out[i] > 0.0) {
                    out[i] = 0.0;
                    fenced = true;
                }
            }
            out
        };
        let vel = sp.velocity_m_s.map(|v| clip(to_ned(v)));
        let acc = sp.accel_m_s2.map(|a| clip(to_ned(a)));
        let pos = sp.position_m.map(|q| {
            let q = if sp.frame == SetpointFrame::BodyNed {
                p.coords + heading_to_ned(&q, yaw)
            } else {
                q
            };
            let mut c = q;
            for i in 0..3 {
                c[i] = c[i].clamp(self.fence.min[i] + m, self.fence.max[i] - m);
            }
            if c != q {
                fenced = true;
            }
            c
        });
        sp.frame = SetpointFrame::LocalNed;
        sp.velocity_m_s = vel;
        sp.accel_m_s2 = acc;
        sp.position_m = pos;
        (sp, fenced)
    }

    /// Pick the output for this step: dodge if it has one, else the navigator; checked.
    pub fn arbitrate(&self, now: f64, state: &VehicleState, nav: Option<Setpoint>, dodge: Option<Setpoint>) -> Decision {
        let (cand, source) = match (dodge, nav) {
            (Some(d), _) => (d, Source::Dodge),
            (None, Some(n)) => (n, Source::Navigator),
            (None, None) => {
                return Decision {
                    setpoint: Setpoint::hover(now),
                    source: Source::Fallback,
                    rejected: Some(Rejection::NoCommand),
                    fenced: false,
                }
            }
        };
        match self.check(&cand, now) {
            Ok(()) => {
                let (setpoint, fenced) = self.fence_setpoint(cand, state);
                Decision {
                    setpoint,
                    source,
                    rejected: None,
                    fenced,
                }
            }
            Err(r) => Decision {
                setpoint: Setpoint::hover(now),
                source: Source::Fallback,
                rejected: Some(r),
                fenced: false,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::setpoint::Yaw;
    use crate::geometry::attitude_from_accel;
    use nalgebra::Point3;

    fn sup() -> Supervisor {
        let fence = Geofence {
            min: Point3::new(-1.0, -2.0, -3.0),
            max: Point3::new(12.0, 2.0, -0.3),
        };
        Supervisor::new(Config::default_config().supervisor, fence)
    }

    fn state(y: f64) -> VehicleState {
        VehicleState {
            t: 1.0,
            position_ned_m: Point3::new(0.0, y, -1.2),
            velocity_ned_m_s: Vector3::zeros(),
            attitude: attitude_from_accel(&Vector3::zeros(), 0.0),
        }
    }

    fn vel(t: f64, v: Vector3<f64>) -> Setpoint {
        Setpoint::velocity(t, SetpointFrame::LocalNed, v, Yaw::Rate(0.0))
    }

    #[test]
    fn rejects_nan_stale_and_out_of_limit_setpoints() {
        let s = sup();
        let st = state(0.0);
        let d = s.arbitrate(1.0, &st, Some(vel(1.0, Vector3::new(f64::NAN, 0.0, 0.0))), None);
        assert_eq!(d.rejected, Some(Rejection::NotFinite));
        assert_eq!(d.setpoint.velocity_m_s, Some(Vector3::zeros()), "hover");
        let d = s.arbitrate(2.0, &st, Some(vel(1.0, Vector3::x())), None);
        assert!(matches!(d.rejected, Some(Rejection::Stale { .. })));
        let d = s.arbitrate(1.0, &st, Some(vel(1.0, Vector3::new(9.0, 0.0, 0.0))), None);
        assert!(matches!(d.rejected, Some(Rejection::TooFast { .. })));
        let a = Setpoint::acceleration(1.0, SetpointFrame::LocalNed, Vector3::new(0.0, 30.0, 0.0), Yaw::Rate(0.0));
        let d = s.arbitrate(1.0, &st, None, Some(a));
        assert!(matches!(d.rejected, Some(Rejection::TooHardAccel { .. })));
        let d = s.arbitrate(1.0, &st, None, None);
        assert_eq!(d.source, Source::Fallback);
        let ok = s.arbitrate(1.0, &st, Some(vel(1.0, Vector3::x())), None);
        assert_eq!(ok.rejected, None);
        assert_eq!(ok.source, Source::Navigator);
    }

    #[test]
    fn dodge_preempts_the_navigator() {
        let s = sup();
        let a = Setpoint::acceleration(1.0, SetpointFrame::LocalNed, Vector3::new(0.0, 0.0, -5.0), Yaw::Rate(0.0));
        let d = s.arbitrate(1.0, &state(0.0), Some(vel(1.0, Vector3::x())), Some(a));
        assert_eq!(d.source, Source::Dodge);
        assert_eq!(d.setpoint.accel_m_s2, Some(Vector3::new(0.0, 0.0, -5.0)));
    }

    #[test]
    fn geofence_removes_motion_into_the_net() {
        let s = sup();
        // 0.2 m from the right net (y max = 2): the rightward component goes, forward stays.
        let d = s.arbitrate(1.0, &state(1.8), Some(vel(1.0, Vector3::new(0.5, 1.0, 0.0))), None);
        assert!(d.fenced);
        assert_eq!(d.setpoint.velocity_m_s, Some(Vector3::new(0.5, 0.0, 0.0)));
        // Moving away from it is allowed.
        let d = s.arbitrate(1.0, &state(1.8), Some(vel(1.0, Vector3::new(0.0, -1.0, 0.0))), None);
        assert!(!d.fenced);
    }
}
