//! Wire level: what MinNav writes on a real MAVLink connection, decoded by pymavlink (the
//! reference implementation): message ids, fields, type masks and frames. pymavlink comes from
//! scripts/setup-debian.sh; without it this test fails and says so.

use minnav::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use minnav::link::codec::{self, Command, MavMessage, Target};
use minnav::link::CopterMode;
use nalgebra::Vector3;
use serde_json::Value;
use std::io::Write;
use std::net::UdpSocket;
use std::process::{Command as Proc, Stdio};

const DECODE: &str = r#"
import json, os, sys
os.environ["MAVLINK20"] = "1"
try:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink
except ImportError as e:
    print("PYMAVLINK_MISSING", e)
    sys.exit(3)
mav = mavlink.MAVLink(None)
for line in sys.stdin:
    data = bytes.fromhex(line.strip())
    msgs = mav.parse_buffer(data) or []
    for m in msgs:
        d = m.to_dict()
        d["_id"] = m.get_msgId()
        d["_v2"] = bool(data[0] == 0xFD)
        d["_sysid"] = m.get_srcSystem()
        d["_compid"] = m.get_srcComponent()
        d["_crc_ok"] = not getattr(m, "_crc_error", False)
        print(json.dumps(d, default=str))
"#;

/// Send `msgs` over a real udpout connection and capture each datagram.
fn bytes_on_the_wire(msgs: &[MavMessage]) -> Vec<Vec<u8>> {
    use mavlink::MavConnection;
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(std::time::Duration::from_secs(2))).unwrap();
    let port = rx.local_addr().unwrap().port();
    let mut conn = mavlink::connect::<MavMessage>(&format!("udpout:127.0.0.1:{port}")).unwrap();
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    let mut out = Vec::new();
    for m in msgs {
        conn.send(&header, m).unwrap();
        let mut buf = [0u8; 512];
        let n = rx.recv(&mut buf).expect("datagram");
        out.push(buf[..n].to_vec());
    }
    out
}

fn decode_with_pymavlink(frames: &[Vec<u8>]) -> Vec<Value> {
    // The test peers live in .venv (scripts/setup-debian.sh); a python3 with pymavlink also does.
    let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let python = if venv.exists() { venv } else { "python3".into() };
    let mut child = Proc::new(python)
        .arg("-c")
        .arg(DECODE)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 not found: run scripts/setup-debian.sh");
    {
        let stdin = child.stdin.as_mut().unwrap();
        for f in frames {
            let hex: String = f.iter().map(|b| format!("{b:02x}")).collect();
            writeln!(stdin, "{hex}").unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        !stdout.contains("PYMAVLINK_MISSING"),
        "pymavlink is not installed: run scripts/setup-debian.sh (it runs `pip install pymavlink`). {stdout}"
    );
    assert!(
        out.status.success(),
        "pymavlink decoding failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn pymavlink_decodes_our_setpoints_commands_heartbeat_and_statustext() {
    let t = Target { system: 1, component: 1 };
    let setpoints = [
        Setpoint::velocity(0.0, SetpointFrame::BodyNed, Vector3::new(0.5, -0.25, 0.125), Yaw::Rate(0.0)),
        Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::zeros(), Yaw::Angle(1.5)),
        Setpoint::acceleration(0.0, SetpointFrame::LocalNed, Vector3::new(0.0, 6.0, -1.0), Yaw::Rate(0.0)),
        Setpoint::hover(0.0),
        Setpoint::position(0.0, SetpointFrame::LocalNed, Vector3::new(2.5, -0.5, -1.25), Yaw::Angle(0.25)),
    ];
    let mut msgs: Vec<MavMessage> = setpoints.iter().map(|s| codec::setpoint_message(s, 4321, t).unwrap()).collect();
    msgs.push(codec::companion_heartbeat());
    msgs.push(Command::SetMode(CopterMode::Guided).message(t, 0));
    msgs.push(Command::Arm.message(t, 2));
    msgs.push(Command::Takeoff { altitude_m: 1.25 }.message(t, 0));
    msgs.push(
        Command::SetMessageInterval {
            message_id: codec::LOCAL_POSITION_NED_ID,
            rate_hz: 20.0,
        }
        .message(t, 0),
    );
    msgs.push(Command::SetMode(CopterMode::Land).message(t, 0));
    msgs.push(codec::statustext(
        mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_WARNING,
        "MinNav: PilotOverride (LOITER)",
    ));
    let wire = bytes_on_the_wire(&msgs);
    let d = decode_with_pymavlink(&wire);
    assert_eq!(d.len(), msgs.len(), "every frame decoded: {d:?}");
    for m in &d {
        assert_eq!(m["_v2"], Value::Bool(true), "MAVLink 2");
        assert_eq!((m["_sysid"].as_u64(), m["_compid"].as_u64()), (Some(1), Some(191)));
    }
    // SET_POSITION_TARGET_LOCAL_NED (84): masks and frames ArduCopter accepts.
    let expect = [(8, 1479), (1, 2503), (1, 1087), (1, 1479), (1, 2552)];
    for (i, (frame, mask)) in expect.iter().enumerate() {
        let m = &d[i];
        assert_eq!(m["mavpackettype"], "SET_POSITION_TARGET_LOCAL_NED");
        assert_eq!(m["_id"].as_u64(), Some(84));
        assert_eq!(m["coordinate_frame"].as_u64(), Some(*frame), "{m}");
        assert_eq!(m["type_mask"].as_u64(), Some(*mask), "{m}");
        assert_eq!((m["target_system"].as_u64(), m["target_component"].as_u64()), (Some(1), Some(1)));
        assert_eq!(m["time_boot_ms"].as_u64(), Some(4321));
    }
    assert_eq!((f(&d[0], "vx"), f(&d[0], "vy"), f(&d[0], "vz")), (0.5, -0.25, 0.125));
    assert_eq!(f(&d[0], "yaw_rate"), 0.0);
    assert_eq!(f(&d[1], "yaw"), 1.5);
    assert_eq!((f(&d[2], "afy"), f(&d[2], "afz")), (6.0, -1.0));
    assert_eq!(
        (f(&d[4], "x"), f(&d[4], "y"), f(&d[4], "z"), f(&d[4], "yaw")),
        (2.5, -0.5, -1.25, 0.25)
    );
    let d: Vec<Value> = d[..4].iter().chain(&d[5..]).cloned().collect();
    // HEARTBEAT as an onboard controller (MAV_TYPE 18, MAV_AUTOPILOT_INVALID 8).
    assert_eq!(d[4]["mavpackettype"], "HEARTBEAT");
    assert_eq!((d[4]["type"].as_u64(), d[4]["autopilot"].as_u64()), (Some(18), Some(8)));
    // COMMAND_LONG.
    let cmd = |m: &Value| (m["command"].as_u64().unwrap(), f(m, "param1"), f(m, "param2"), f(m, "param7"));
    assert_eq!(cmd(&d[5]), (176, 1.0, 4.0, 0.0), "DO_SET_MODE GUIDED");
    assert_eq!(cmd(&d[6]), (400, 1.0, 0.0, 0.0), "ARM");
    assert_eq!(d[6]["confirmation"].as_u64(), Some(2));
    assert_eq!(cmd(&d[7]), (22, 0.0, 0.0, 1.25), "NAV_TAKEOFF");
    assert_eq!(cmd(&d[8]), (511, 32.0, 50_000.0, 0.0), "SET_MESSAGE_INTERVAL");
    assert_eq!(cmd(&d[9]), (176, 1.0, 9.0, 0.0), "DO_SET_MODE LAND");
    assert_eq!(d[10]["mavpackettype"], "STATUSTEXT");
    assert_eq!(d[10]["severity"].as_u64(), Some(4));
    assert_eq!(d[10]["text"], "MinNav: PilotOverride (LOITER)");
}
