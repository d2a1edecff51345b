//! The I/O edge of the link: a MAVLink 2 connection (serial, UDP, TCP) with a reader thread
//! that timestamps every message on the companion clock, and [`MavlinkLink`], which feeds a
//! [`Session`] and writes what it says. Lost TCP connections are reopened.
//!
//! With a recorder ([`MavlinkLink::open_patiently`]'s `rec`), every frame in and out is
//! recorded exactly as on the wire and decoded: frames are read and written raw, and the
//! bytes recorded are the bytes received or sent.

use super::codec::MavMessage;
use super::session::Session;
use super::{Address, LinkError, LinkStatus, VehicleLink};
use crate::config::LinkConfig;
use crate::control::setpoint::Setpoint;
use crate::control::VehicleState;
use crate::record::writer::{Direction, RecordHandle};
use ::mavlink::error::MessageReadError;
use ::mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavConnection, MavHeader, MavlinkVersion, Message};
use std::io::ErrorKind;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Instant;

pub type Conn = Arc<dyn MavConnection<MavMessage> + Send + Sync>;

/// What the reader thread reports.
enum Incoming {
    Message {
        t: f64,
        sysid: u8,
        compid: u8,
        msg: Box<MavMessage>,
    },
    /// The transport failed (peer closed, device gone): reopen if the transport allows.
    Closed(String),
}

/// Open a MAVLink 2 connection.
pub fn open(addr: &Address) -> Result<Conn, LinkError> {
    let s = addr.to_mavlink();
    let mut c = ::mavlink::connect::<MavMessage>(&s).map_err(|source| LinkError::Open {
        address: s.clone(),
        source,
    })?;
    c.set_protocol_version(MavlinkVersion::V2);
    // Accept MAVLink 1 from older radios too; we always send 2.
    c.set_allow_recv_any_version(true);
    Ok(Arc::new(c))
}

/// A frame as received: its header and message, parsed from the raw bytes.
fn parse_raw(raw: &MAVLinkMessageRaw) -> Option<(MavHeader, MavMessage)> {
    let version = match raw {
        MAVLinkMessageRaw::V1(_) => MavlinkVersion::V1,
        MAVLinkMessageRaw::V2(_) => MavlinkVersion::V2,
    };
    let msg = MavMessage::parse(version, raw.message_id(), raw.payload()).ok()?;
    let header = MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    };
    Some((header, msg))
}

fn raw_bytes(raw: &MAVLinkMessageRaw) -> &[u8] {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
    }
}

/// What `/mavlink/in` and `/mavlink/out` hold: the frame's header and its decoded message
/// (`message.type` is the MAVLink message name).
#[derive(serde::Serialize)]
pub struct DecodedFrame<'a> {
    pub system_id: u32,
    pub component_id: u8,
    pub sequence: u8,
    pub message: &'a MavMessage,
}

/// Records one frame raw and decoded.
fn record_frame(rec: &RecordHandle, dir: Direction, t: f64, bytes: &[u8], header: &MavHeader, msg: &MavMessage) {
    rec.mavlink(
        dir,
        t,
        bytes,
        &DecodedFrame {
            system_id: header.system_id,
            component_id: header.component_id,
            sequence: header.sequence,
            message: msg,
        },
    );
}

/// Read messages until the transport fails, stamping each with seconds since `epoch` (and
/// recording it, with `rec`).
fn spawn_reader(conn: Conn, epoch: Instant, tx: mpsc::Sender<Incoming>, rec: Option<RecordHandle>) {
    std::thread::Builder::new()
        .name("mavlink-rx".into())
        .spawn(move || loop {
            match conn.recv_raw() {
                Ok(raw) => {
                    let t = epoch.elapsed().as_secs_f64();
                    // A frame of a message this dialect cannot parse: skip it.
                    let Some((h, msg)) = parse_raw(&raw) else { continue };
                    if let Some(rec) = &rec {
                        record_frame(rec, Direction::In, t, raw_bytes(&raw), &h, &msg);
                    }
                    // System ids above 255 are not standard MAVLink: not from an autopilot.
                    let Ok(sysid) = u8::try_from(h.system_id) else { continue };
                    let m = Incoming::Message {
                        t,
                        sysid,
                        compid: h.component_id,
                        msg: Box::new(msg),
                    };
                    if tx.send(m).is_err() {
                        return;
                    }
                }
                Err(MessageReadError::Io(e))
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                Err(MessageReadError::Io(e)) => {
                    let _ = tx.send(Incoming::Closed(e.to_string()));
                    return;
                }
                // A corrupt or unknown frame: skip it (the reader resynchronises on the next
                // start byte).
                Err(_) => {}
            }
        })
        .expect("spawning the MAVLink reader thread");
}

/// ArduCopter Guided over a real MAVLink connection.
pub struct MavlinkLink {
    addr: Address,
    cfg: LinkConfig,
    conn: Option<Conn>,
    rx: mpsc::Receiver<Incoming>,
    tx: mpsc::Sender<Incoming>,
    epoch: Instant,
    session: Session,
    last_reopen: f64,
    header: MavHeader,
    now: f64,
    rec: Option<RecordHandle>,
}

impl MavlinkLink {
    /// Open `cfg.connection`. `epoch` is the companion clock's zero: every `now` passed in must
    /// be seconds since it. With `rec`, every frame in and out is recorded.
    pub fn open(cfg: &LinkConfig, arm_and_takeoff: bool, epoch: Instant, rec: Option<RecordHandle>) -> Result<Self, LinkError> {
        let addr = Address::parse(&cfg.connection)?;
        let conn = open(&addr)?;
        let (tx, rx) = mpsc::channel();
        spawn_reader(conn.clone(), epoch, tx.clone(), rec.clone());
        let now = epoch.elapsed().as_secs_f64();
        Ok(Self {
            addr,
            cfg: cfg.clone(),
            conn: Some(conn),
            rx,
            tx,
            epoch,
            session: Session::new(cfg.clone(), arm_and_takeoff, now),
            last_reopen: now,
            header: MavHeader {
                system_id: cfg.system_id as u32,
                component_id: cfg.component_id,
                sequence: 0,
            },
            now,
            rec,
        })
    }

    /// [`MavlinkLink::open`], retried every `reconnect_interval_s` while the peer is not there
    /// yet (a TCP server still booting), for up to `patience_s` seconds.
    pub fn open_patiently(
        cfg: &LinkConfig,
        arm_and_takeoff: bool,
        epoch: Instant,
        patience_s: f64,
        rec: Option<RecordHandle>,
    ) -> Result<Self, LinkError> {
        let start = Instant::now();
        loop {
            match Self::open(cfg, arm_and_takeoff, epoch, rec.clone()) {
                Ok(l) => return Ok(l),
                Err(LinkError::Open { .. }) if start.elapsed().as_secs_f64() < patience_s => {
                    std::thread::sleep(std::time::Duration::from_secs_f64(cfg.reconnect_interval_s));
                }
                Err(e) => return Err(e),
            }
        }
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    fn write(&mut self, msgs: Vec<MavMessage>) -> Result<(), LinkError> {
        let Some(c) = &self.conn else { return Ok(()) };
        for m in msgs {
            // Framed here (sequence number per frame) and sent raw, so that the bytes recorded
            // are the bytes sent.
            let header = self.header;
            self.header.sequence = self.header.sequence.wrapping_add(1);
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.serialize_message(header, &m);
            let raw = MAVLinkMessageRaw::V2(raw);
            if let Err(e) = c.send_raw(&raw) {
                // A write to a vanished peer: drop the connection; poll reopens it.
                tracing::warn!("MAVLink write failed: {e}");
                if self.addr.reopen_on_loss() {
                    self.conn = None;
                    return Ok(());
                }
                return Err(LinkError::Write(e.to_string()));
            }
            if let Some(rec) = &self.rec {
                record_frame(
                    rec,
                    Direction::Out,
                    self.epoch.elapsed().as_secs_f64(),
                    raw_bytes(&raw),
                    &header,
                    &m,
                );
            }
        }
        Ok(())
    }
}

impl VehicleLink for MavlinkLink {
    fn poll(&mut self, now: f64) -> Result<(), LinkError> {
        self.now = now;
        while let Ok(inc) = self.rx.try_recv() {
            match inc {
                Incoming::Message { t, sysid, compid, msg } => self.session.handle(t, sysid, compid, &msg),
                Incoming::Closed(why) => {
                    tracing::warn!("MAVLink connection closed: {why}");
                    self.conn = None;
                }
            }
        }
        if self.conn.is_none() && now - self.last_reopen >= self.cfg.reconnect_interval_s {
            self.last_reopen = now;
            match open(&self.addr) {
                Ok(c) => {
                    tracing::info!("MAVLink connection reopened");
                    spawn_reader(c.clone(), self.epoch, self.tx.clone(), self.rec.clone());
                    self.conn = Some(c);
                }
                Err(e) => tracing::debug!("reconnect: {e}"),
            }
        }
        let out = self.session.poll(now);
        self.write(out)
    }

    fn status(&self) -> LinkStatus {
        self.session.status(self.now)
    }

    fn vehicle_state(&self) -> Option<VehicleState> {
        self.session.vehicle_state(self.now)
    }

    fn send_setpoint(&mut self, now: f64, sp: &Setpoint) -> Result<bool, LinkError> {
        self.now = now;
        match self.session.setpoint(now, sp) {
            Some(m) => {
                self.write(vec![m])?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn land(&mut self, now: f64) -> Result<(), LinkError> {
        self.session.land(now, "LAND commanded");
        let out = self.session.poll(now);
        self.write(out)
    }

    fn release(&mut self, now: f64, why: &str) -> Result<(), LinkError> {
        self.session.release(now, why);
        let out = self.session.poll(now);
        self.write(out)
    }
}
