//! The vehicle link: ArduCopter Guided mode over MAVLink 2.
//!
//! - [`codec`]: pure conversions between our types and MAVLink messages (setpoints, commands,
//!   telemetry, flight modes).
//! - [`session`]: the link state machine, sans I/O: heartbeats, stream requests, commands with
//!   acknowledgement, retries and timeouts, and when we may command the vehicle.
//! - [`safety`]: what reaches the vehicle: the pilot's mode change always wins, lost links and
//!   stalled perception end in hover or LAND, goal reached ends in hover or LAND.
//! - [`mavlink`]: the I/O edge: a connection (serial, UDP, TCP), a reader thread, and
//!   [`mavlink::MavlinkLink`], which implements [`VehicleLink`].
//!
//! Known limitations (intentional, not bugs): one autopilot per link (system and component ids
//! from the config); no message signing; no parameter protocol (GUID_TIMEOUT is taken from the
//! config, not read from the vehicle).

pub mod codec;
pub mod mavlink;
pub mod safety;
pub mod session;

use crate::control::setpoint::Setpoint;
use crate::control::VehicleState;
pub use session::{LinkState, LinkStatus};

/// Why the link could not do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("connection string {given:?} is not valid: {problem}. Fix: use /dev/ttyTHS1:921600 (serial device and baud), serial:/dev/ttyUSB0:57600, udpin:0.0.0.0:14550, udpout:127.0.0.1:14550 or tcpout:127.0.0.1:5760")]
    BadAddress { given: String, problem: String },
    #[error("cannot open MAVLink connection {address}: {source}. Fix: check that the device exists and is not in use, or that the autopilot (or SITL) listens at that address")]
    Open { address: String, source: std::io::Error },
    #[error("MAVLink write failed: {0}")]
    Write(String),
    #[error("the link is closed")]
    Closed,
}

/// A connection string, checked. Serial devices may be given bare (`/dev/ttyTHS1:921600`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Address {
    Serial { device: String, baud: u32 },
    UdpIn { host: String, port: u16 },
    UdpOut { host: String, port: u16 },
    TcpOut { host: String, port: u16 },
    TcpIn { host: String, port: u16 },
}

impl Address {
    pub fn parse(s: &str) -> Result<Self, LinkError> {
        let bad = |problem: &str| LinkError::BadAddress {
            given: s.to_string(),
            problem: problem.to_string(),
        };
        let s_trim = s.trim();
        let (scheme, rest) = if s_trim.starts_with('/') {
            ("serial", s_trim)
        } else {
            s_trim
                .split_once(':')
                .ok_or_else(|| bad("no scheme (serial:, udpin:, udpout:, tcpin: or tcpout:) and not a /dev path"))?
        };
        let host_port = |rest: &str| -> Result<(String, u16), LinkError> {
            let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("expected HOST:PORT after the scheme"))?;
            if host.is_empty() {
                return Err(bad("the host is empty (use 0.0.0.0 to listen on every interface)"));
            }
            let port: u16 = port
                .parse()
                .map_err(|_| bad(&format!("port {port:?} is not a number in 1-65535")))?;
            if port == 0 && !matches!(scheme, "udpin" | "tcpin") {
                return Err(bad("port 0 can only be listened on"));
            }
            Ok((host.to_string(), port))
        };
        Ok(match scheme {
            "serial" => {
                let (device, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| bad("a serial link needs DEVICE:BAUD, e.g. /dev/ttyTHS1:921600"))?;
                if device.is_empty() {
                    return Err(bad("the serial device is empty"));
                }
                let baud: u32 = baud
                    .parse()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| bad(&format!("baud {baud:?} is not a positive number")))?;
                Address::Serial {
                    device: device.to_string(),
                    baud,
                }
            }
            "udpin" => {
                let (host, port) = host_port(rest)?;
                Address::UdpIn { host, port }
            }
            "udpout" => {
                let (host, port) = host_port(rest)?;
                Address::UdpOut { host, port }
            }
            "tcpout" | "tcp" => {
                let (host, port) = host_port(rest)?;
                Address::TcpOut { host, port }
            }
            "tcpin" => {
                let (host, port) = host_port(rest)?;
                Address::TcpIn { host, port }
            }
            other => return Err(bad(&format!("unknown scheme {other:?}"))),
        })
    }

    /// The address string the `mavlink` crate understands.
    pub fn to_mavlink(&self) -> String {
        match self {
            Address::Serial { device, baud } => format!("serial:{device}:{baud}"),
            Address::UdpIn { host, port } => format!("udpin:{host}:{port}"),
            Address::UdpOut { host, port } => format!("udpout:{host}:{port}"),
            Address::TcpOut { host, port } => format!("tcpout:{host}:{port}"),
            Address::TcpIn { host, port } => format!("tcpin:{host}:{port}"),
        }
    }

    /// Stream transports must be reopened after the peer goes away; datagram and serial
    /// links just keep listening.
    pub fn reopen_on_loss(&self) -> bool {
        matches!(self, Address::TcpOut { .. })
    }
}

/// ArduCopter flight modes (HEARTBEAT custom_mode).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum CopterMode {
    Stabilize,
    Acro,
    AltHold,
    Auto,
    Guided,
    Loiter,
    Rtl,
    Circle,
    Land,
    Drift,
    Sport,
    Flip,
    AutoTune,
    PosHold,
    Brake,
    Throw,
    AvoidAdsb,
    GuidedNoGps,
    SmartRtl,
    FlowHold,
    Follow,
    ZigZag,
    SystemId,
    Autorotate,
    AutoRtl,
    Turtle,
    Other(u32),
}

const MODE_TABLE: [(u32, CopterMode, &str); 26] = [
    (0, CopterMode::Stabilize, "STABILIZE"),
    (1, CopterMode::Acro, "ACRO"),
    (2, CopterMode::AltHold, "ALT_HOLD"),
    (3, CopterMode::Auto, "AUTO"),
    (4, CopterMode::Guided, "GUIDED"),
    (5, CopterMode::Loiter, "LOITER"),
    (6, CopterMode::Rtl, "RTL"),
    (7, CopterMode::Circle, "CIRCLE"),
    (9, CopterMode::Land, "LAND"),
    (11, CopterMode::Drift, "DRIFT"),
    (13, CopterMode::Sport, "SPORT"),
    (14, CopterMode::Flip, "FLIP"),
    (15, CopterMode::AutoTune, "AUTOTUNE"),
    (16, CopterMode::PosHold, "POSHOLD"),
    (17, CopterMode::Brake, "BRAKE"),
    (18, CopterMode::Throw, "THROW"),
    (19, CopterMode::AvoidAdsb, "AVOID_ADSB"),
    (20, CopterMode::GuidedNoGps, "GUIDED_NOGPS"),
    (21, CopterMode::SmartRtl, "SMART_RTL"),
    (22, CopterMode::FlowHold, "FLOWHOLD"),
    (23, CopterMode::Follow, "FOLLOW"),
    (24, CopterMode::ZigZag, "ZIGZAG"),
    (25, CopterMode::SystemId, "SYSTEMID"),
    (26, CopterMode::Autorotate, "AUTOROTATE"),
    (27, CopterMode::AutoRtl, "AUTO_RTL"),
    (28, CopterMode::Turtle, "TURTLE"),
];

impl CopterMode {
    pub fn from_custom_mode(m: u32) -> Self {
        MODE_TABLE
            .iter()
            .find(|(n, _, _)| *n == m)
            .map_or(CopterMode::Other(m), |(_, c, _)| *c)
    }

    pub fn custom_mode(self) -> u32 {
        match self {
            CopterMode::Other(m) => m,
            c => MODE_TABLE.iter().find(|(_, x, _)| *x == c).map_or(0, |(n, _, _)| *n),
        }
    }

    pub fn name(self) -> String {
        match self {
            CopterMode::Other(m) => format!("MODE{m}"),
            c => MODE_TABLE.iter().find(|(_, x, _)| *x == c).map_or("?", |(_, _, s)| s).to_string(),
        }
    }

    /// Parse a mode name as ArduPilot prints it (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        MODE_TABLE
            .iter()
            .find(|(_, _, n)| n.eq_ignore_ascii_case(s.trim()))
            .map(|(_, c, _)| *c)
    }
}

/// What the app needs from a vehicle link. Implemented by [`mavlink::MavlinkLink`].
pub trait VehicleLink: Send {
    /// Handle what arrived and what is due (heartbeat, retries, stream requests) at `now`
    /// (companion monotonic seconds).
    fn poll(&mut self, now: f64) -> Result<(), LinkError>;
    /// The link's state and the latest telemetry.
    fn status(&self) -> LinkStatus;
    /// Vehicle state for the core, when the autopilot has reported a position.
    fn vehicle_state(&self) -> Option<VehicleState>;
    /// Send a setpoint. Refused (returns false) unless the link is in control.
    fn send_setpoint(&mut self, now: f64, sp: &Setpoint) -> Result<bool, LinkError>;
    /// Command LAND mode (acknowledged, retried).
    fn land(&mut self, now: f64) -> Result<(), LinkError>;
    /// Stop commanding for good: the vehicle holds under GUID_TIMEOUT, the pilot takes over.
    fn release(&mut self, now: f64, why: &str) -> Result<(), LinkError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connection_strings_parse_or_say_what_is_wrong() {
        assert_eq!(
            Address::parse("/dev/ttyTHS1:921600").unwrap(),
            Address::Serial {
                device: "/dev/ttyTHS1".into(),
                baud: 921600
            }
        );
        assert_eq!(
            Address::parse("/dev/ttyTHS1:921600").unwrap().to_mavlink(),
            "serial:/dev/ttyTHS1:921600"
        );
        assert_eq!(
            Address::parse("udpin:0.0.0.0:14550").unwrap(),
            Address::UdpIn {
                host: "0.0.0.0".into(),
                port: 14550
            }
        );
        assert_eq!(
            Address::parse("tcpout:127.0.0.1:5760").unwrap().to_mavlink(),
            "tcpout:127.0.0.1:5760"
        );
        assert!(Address::parse("tcpout:127.0.0.1:5760").unwrap().reopen_on_loss());
        assert!(!Address::parse("udpout:10.0.0.2:14550").unwrap().reopen_on_loss());
        for (bad, says) in [
            ("/dev/ttyTHS1", "DEVICE:BAUD"),
            ("/dev/ttyTHS1:fast", "baud"),
            ("udpin:0.0.0.0", "HOST:PORT"),
            ("udpin:0.0.0.0:99999", "port"),
            ("tcpout::5760", "host"),
            ("bluetooth:aa:bb", "unknown scheme"),
            ("localhost", "no scheme"),
        ] {
            let e = Address::parse(bad).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("Fix:"), "{bad}: {e}");
        }
    }

    #[test]
    fn copter_modes_round_trip() {
        assert_eq!(CopterMode::from_custom_mode(4), CopterMode::Guided);
        assert_eq!(CopterMode::from_custom_mode(9), CopterMode::Land);
        assert_eq!(CopterMode::from_custom_mode(5), CopterMode::Loiter);
        assert_eq!(CopterMode::from_custom_mode(99), CopterMode::Other(99));
        for (n, c, s) in MODE_TABLE {
            assert_eq!(c.custom_mode(), n);
            assert_eq!(CopterMode::parse(s), Some(c));
        }
        assert_eq!(CopterMode::Other(99).custom_mode(), 99);
        assert_eq!(CopterMode::parse("guided"), Some(CopterMode::Guided));
    }
}
