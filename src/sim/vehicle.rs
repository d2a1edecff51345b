//! Quadrotor model that follows Guided-mode setpoints like ArduCopter's position controller:
//! position -> velocity (sqrt-shaped P) -> acceleration (P + feed-forward), with speed,
//! acceleration and jerk limits and a first-order response lag. Acceleration-only targets
//! integrate into a velocity target, as ArduCopter does. The airframe tilts into its
//! acceleration, so the camera sees the rotational flow a real vehicle makes.

use crate::config::VehicleConfig;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use crate::geometry::{attitude_from_accel, heading_to_ned, wrap_pi, Pose};
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub struct Vehicle {
    pub cfg: VehicleConfig,
    pub position: Point3<f64>,
    pub velocity: Vector3<f64>,
    /// Achieved acceleration (lags the commanded one).
    pub accel: Vector3<f64>,
    /// Commanded acceleration after jerk limiting.
    accel_cmd: Vector3<f64>,
    pub yaw: f64,
    pub yaw_rate: f64,
    /// The autopilot's velocity target under velocity or acceleration setpoints, from the
    /// vehicle's velocity when the setpoint kind last changed: integrated from acceleration-only
    /// setpoints, acceleration-limited toward velocity ones.
    vel_target: Vector3<f64>,
    /// ArduCopter's position memory: the position `vel_target` integrates to.
    pos_memory: Vector3<f64>,
    setpoint: Option<Setpoint>,
    setpoint_received: f64,
}

impl Vehicle {
    pub fn new(cfg: VehicleConfig, position: Point3<f64>, yaw: f64) -> Self {
        Self {
            cfg,
            position,
            velocity: Vector3::zeros(),
            accel: Vector3::zeros(),
            accel_cmd: Vector3::zeros(),
            yaw,
            yaw_rate: 0.0,
            vel_target: Vector3::zeros(),
            pos_memory: position.coords,
            setpoint: None,
            setpoint_received: 0.0,
        }
    }

    pub fn pose(&self) -> Pose {
        Pose::new(self.position, attitude_from_accel(&self.accel, self.yaw))
    }

    pub fn set_setpoint(&mut self, sp: Setpoint, now: f64) {
        let to_ned = |v: Vector3<f64>| match sp.frame {
            SetpointFrame::LocalNed => v,
            SetpointFrame::BodyNed => heading_to_ned(&v, self.yaw),
        };
        let mut sp = sp;
        sp.velocity_m_s = sp.velocity_m_s.map(to_ned);
        sp.accel_m_s2 = sp.accel_m_s2.map(to_ned);
        if sp.frame == SetpointFrame::BodyNed {
            // Body-frame positions are offsets from the current position (BODY_OFFSET_NED).
            sp.position_m = sp.position_m.map(|p| self.position.coords + heading_to_ned(&p, self.yaw));
        }
        sp.frame = SetpointFrame::LocalNed;
        // A change of setpoint kind re-initialises the autopilot's targets at the vehicle's state.
        if self.setpoint.is_none_or(|p| kind(&p) != kind(&sp)) {
            self.vel_target = self.velocity;
            self.pos_memory = self.position.coords;
        }
        self.setpoint = Some(sp);
        self.setpoint_received = now;
    }

    /// Advance by `dt` seconds at time `now`.
    pub fn step(&mut self, now: f64, dt: f64) {
        let c = &self.cfg;
        let mut a_des = Vector3::zeros();
        let mut yaw_rate_des = 0.0;
        match self.setpoint {
            Some(sp) => {
                let timed_out = sp.position_m.is_none() && now - self.setpoint_received > c.guided_timeout_s;
                if timed_out {
                    a_des = c.velocity_gain_1_s * (-self.velocity);
                } else if let Some(p) = sp.position_m {
                    let err = p - self.position.coords;
                    let d = err.norm();
                    // sqrt controller: linear near the target, sqrt(2 a d) far away.
                    let lin = c.max_accel_m_s2 / (c.position_gain_1_s * c.position_gain_1_s);
                    let speed = if d < lin {
                        c.position_gain_1_s * d
                    } else {
                        (2.0 * c.max_accel_m_s2 * 0.5 * (d - lin / 2.0)).sqrt()
                    };
                    let mut v_des = if d > 1e-9 {
                        err / d * speed.min(c.max_speed_m_s)
                    } else {
                        Vector3::zeros()
                    };
                    if let Some(v) = sp.velocity_m_s {
                        v_des += v;
                    }
                    a_des = c.velocity_gain_1_s * (v_des - self.velocity) + sp.accel_m_s2.unwrap_or_default();
                } else if let Some(v) = sp.velocity_m_s {
                    let v = limit(v, c.max_speed_m_s);
                    self.vel_target += limit(v - self.vel_target, c.max_accel_m_s2 * dt);
                    self.pos_memory += self.vel_target * dt;
                    let pull = c.velocity_position_gain_1_s * (self.pos_memory - self.position.coords);
                    a_des = c.velocity_gain_1_s * (v + pull - self.velocity) + sp.accel_m_s2.unwrap_or_default();
                } else if let Some(a) = sp.accel_m_s2 {
                    self.vel_target = limit(self.vel_target + a * dt, c.max_speed_m_s);
                    self.pos_memory += self.vel_target * dt;
                    let pull = c.velocity_position_gain_1_s * (self.pos_memory - self.position.coords);
                    a_des = a + c.velocity_gain_1_s * (self.vel_target + pull - self.velocity);
                }
                if !timed_out {
                    yaw_rate_des = match sp.yaw {
                        Yaw::Angle(y) => c.yaw_gain_1_s * wrap_pi(y - self.yaw),
                        Yaw::Rate(r) => r,
                    };
                }
            }
            None => a_des = c.velocity_gain_1_s * (-self.velocity),
        }
        let mut a_des = limit(a_des, c.max_accel_m_s2);
        a_des.z = a_des.z.clamp(-c.max_accel_z_m_s2, c.max_accel_z_m_s2);
        let da = limit(a_des - self.accel_cmd, c.max_jerk_m_s3 * dt);
        self.accel_cmd += da;
        let alpha = (dt / c.response_time_constant_s).min(1.0);
        self.accel += (self.accel_cmd - self.accel) * alpha;
        self.velocity += self.accel * dt;
        self.position += self.velocity * dt;
        let max_rate = c.max_yaw_rate_deg_s.to_radians();
        let yr = yaw_rate_des.clamp(-max_rate, max_rate);
        self.yaw_rate += (yr - self.yaw_rate) * alpha;
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt);
    }
}

/// The Guided sub-mode a setpoint puts ArduCopter in.
#[derive(PartialEq)]
enum Kind {
    Position,
    /// Velocity, with or without acceleration feed-forward.
    Velocity,
    Acceleration,
}

fn kind(sp: &Setpoint) -> Kind {
    match (sp.position_m.is_some(), sp.velocity_m_s.is_some()) {
        (true, _) => Kind::Position,
        (false, true) => Kind::Velocity,
        (false, false) => Kind::Acceleration,
    }
}

fn limit(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn vehicle() -> Vehicle {
        Vehicle::new(Config::default_config().vehicle, Point3::new(0.0, 0.0, -1.0), 0.0)
    }

    #[test]
    fn vertical_acceleration_has_its_own_limit() {
        // Half a second of a 10 m/s^2 acceleration target east, then up, with a 2 m/s^2 vertical
        // limit (ArduCopter's WPNAV_ACCEL_Z): the climb stops at that limit, the sideways
        // move does not.
        let cfg = VehicleConfig {
            max_accel_z_m_s2: 2.0,
            ..Config::default_config().vehicle
        };
        let speed_after = |a: Vector3<f64>| {
            let mut v = Vehicle::new(cfg.clone(), Point3::new(0.0, 0.0, -1.5), 0.0);
            let dt = 0.005;
            for i in 0..100 {
                let t = i as f64 * dt;
                v.set_setpoint(Setpoint::acceleration(t, SetpointFrame::LocalNed, a, Yaw::Rate(0.0)), t);
                v.step(t, dt);
            }
            v.velocity
        };
        let up = speed_after(Vector3::new(0.0, 0.0, -10.0));
        assert!(up.z < 0.0 && -up.z <= 2.0 * 0.5 + 1e-9, "{up:?}");
        let east = speed_after(Vector3::new(0.0, 10.0, 0.0));
        assert!(east.y > 2.0 * -up.z, "{east:?} {up:?}");
    }

    #[test]
    fn velocity_setpoint_is_tracked_within_limits() {
        let mut v = vehicle();
        v.set_setpoint(
            Setpoint::velocity(0.0, SetpointFrame::BodyNed, Vector3::new(0.0, 1.0, 0.0), Yaw::Rate(0.0)),
            0.0,
        );
        let dt = 0.01;
        let mut max_acc: f64 = 0.0;
        for i in 0..200 {
            v.step(i as f64 * dt, dt);
            max_acc = max_acc.max(v.accel.norm());
        }
        assert!((v.velocity.y - 1.0).abs() < 0.02, "{:?}", v.velocity);
        assert!(max_acc <= v.cfg.max_accel_m_s2 + 1e-9);
        assert!(v.yaw.abs() < 1e-9, "yaw held");
    }

    #[test]
    fn velocity_target_times_out_to_a_stop() {
        let mut v = vehicle();
        v.set_setpoint(
            Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::new(1.0, 0.0, 0.0), Yaw::Rate(0.0)),
            0.0,
        );
        let dt = 0.01;
        for i in 0..800 {
            v.step(i as f64 * dt, dt);
        }
        assert!(v.velocity.norm() < 0.05, "stopped after GUID_TIMEOUT: {:?}", v.velocity);
    }

    #[test]
    fn acceleration_setpoint_integrates_into_velocity() {
        let mut v = vehicle();
        let dt = 0.01;
        for i in 0..30 {
            v.set_setpoint(
                Setpoint::acceleration(i as f64 * dt, SetpointFrame::LocalNed, Vector3::new(0.0, 4.0, 0.0), Yaw::Rate(0.0)),
                i as f64 * dt,
            );
            v.step(i as f64 * dt, dt);
        }
        assert!(v.velocity.y > 0.5, "{:?}", v.velocity);
        // Tilt follows acceleration: rolled right.
        assert!(v.pose().attitude.euler_angles().0 > 0.05);
    }

    #[test]
    fn with_position_memory_a_braked_push_is_pulled_back_toward_the_stale_target() {
        // Push east 0.3 s at 10 m/s^2, then velocity 0 for 3 s: the furthest point and where
        // the vehicle ends, without and with ArduCopter's position memory.
        let run = |gain: f64| {
            let cfg = VehicleConfig {
                velocity_position_gain_1_s: gain,
                ..Config::default_config().vehicle
            };
            let mut v = Vehicle::new(cfg, Point3::new(0.0, 0.0, -1.5), 0.0);
            let dt = 0.005;
            let mut furthest: f64 = 0.0;
            for i in 0..660 {
                let t = i as f64 * dt;
                let sp = if t < 0.3 {
                    Setpoint::acceleration(t, SetpointFrame::LocalNed, Vector3::new(0.0, 10.0, 0.0), Yaw::Rate(0.0))
                } else {
                    Setpoint::hover(t)
                };
                v.set_setpoint(sp, t);
                v.step(t, dt);
                furthest = furthest.max(v.position.y);
            }
            (furthest, v.position.y)
        };
        let (far0, end0) = run(0.0);
        let (far1, end1) = run(1.0);
        // Without memory only the lag's own overshoot brings it back a little; with memory the
        // target set when the brake began (near where the push ended) pulls it most of the way.
        assert!(far0 - end0 < 0.15, "no memory: stays near where it got to ({far0:.2} -> {end0:.2})");
        assert!(far1 - end1 > (far0 - end0) + 0.3, "memory: pulled back ({far1:.2} -> {end1:.2})");
    }
}
