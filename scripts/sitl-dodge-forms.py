#!/usr/bin/env python3
"""Measures, against ArduCopter SITL, how fast each Guided setpoint form moves the vehicle
sideways: the forms a dodge could use (ArduPilot issue 21469: acceleration-only targets are
followed weakly). Prints one line per trial and a JSON summary.

    ARDUCOPTER_SITL=/path/to/ardupilot/build/sitl/bin/arducopter \\
        .venv/bin/python scripts/sitl-dodge-forms.py [--repeats 2] [--json FILE]

With --connection tcp:HOST:PORT it uses an autopilot that is already running instead (e.g.
`minnav autopilot-double --listen tcpin:127.0.0.1:5770`, to compare the simulator's vehicle
model with SITL). Otherwise it starts the SITL binary you built with ArduPilot's own instructions (never builds it), with
the parameter file of the tree it was built in (or ARDUCOPTER_DEFAULTS), on TCP 5760 + 10 *
SITL_INSTANCE; takes off to 1.5 m in GUIDED; then, per trial, hovers, commands a dodge east or
west (or, with --axis up, up or down; alternating) in one form for the push time, commands velocity 0, and logs
LOCAL_POSITION_NED (50 Hz, vehicle time). Each form is what a 10 m/s^2, 0.3 s push means in it:

  accel     acceleration-only target 10 m/s^2 (type_mask 1087, as minnav sends it), then velocity 0
  velaccel  velocity ramp a*t with acceleration feed-forward a (type_mask 1031), then velocity 0
  velstep   velocity step 2.5 m/s (the supervisor's speed limit; type_mask 1479), then velocity 0
  velhold   velocity step 2.5 m/s held 0.6 s, then velocity 0
  position  body-frame position offset 0.7 m (type_mask 1528, frame BODY_OFFSET_NED)

Reported per form (mean over trials): displacement along the dodge direction at 0.2, 0.3, 0.5
and 1.0 s after the first command, peak speed, and the time to move 0.2 m (about a collision
radius).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ["MAVLINK20"] = "1"
try:
    from pymavlink import mavutil
except ImportError as e:
    sys.exit(f"error: pymavlink missing ({e}): run scripts/setup-debian.sh and use .venv/bin/python")

IGNORE_POS, IGNORE_VEL, IGNORE_ACC, IGNORE_YAW = 0b111, 0b111 << 3, 0b111 << 6, 1 << 10
ACCEL, PUSH_S, VMAX = 10.0, 0.3, 2.5
FORMS = ["accel", "velaccel", "velstep", "velhold", "position"]
HORIZONS = [0.2, 0.3, 0.5, 1.0]


def masks():
    # A set bit means "ignore". yaw ignored, yaw_rate used (0): the nose keeps facing forward.
    acc_only = IGNORE_POS | IGNORE_VEL | IGNORE_YAW
    vel_acc = IGNORE_POS | IGNORE_YAW
    vel_only = IGNORE_POS | IGNORE_ACC | IGNORE_YAW
    pos_only = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW
    return {"accel": acc_only, "velaccel": vel_acc, "velstep": vel_only, "velhold": vel_only, "position": pos_only}


class Sitl:
    def __init__(self, binary, defaults, instance):
        self.work = tempfile.mkdtemp(prefix="sitl-dodge-")
        self.log = open(os.path.join(self.work, "sitl.log"), "w")
        self.proc = subprocess.Popen(
            [binary, "--model", "quad", "--speedup", "1", "-I", str(instance), "--defaults", defaults, "--serial0", "tcp:0"],
            cwd=self.work,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def connect(address, timeout_s=60):
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        try:
            m = mavutil.mavlink_connection(address, source_system=1, source_component=191, autoreconnect=False)
            if m.wait_heartbeat(timeout=10):
                return m
        except OSError:
            time.sleep(1)
    sys.exit(f"error: no heartbeat from {address} within {timeout_s} s")


class Vehicle:
    def __init__(self, m):
        self.m = m
        self.pos = None  # (t_s vehicle, n, e, d, vn, ve, vd)
        self.mode = None
        self.armed = False

    def pump(self, timeout=0.0):
        got = []
        end = time.time() + timeout
        while True:
            msg = self.m.recv_match(blocking=timeout > 0, timeout=max(0.0, end - time.time()))
            if msg is None:
                break
            t = msg.get_type()
            if t == "LOCAL_POSITION_NED":
                self.pos = (msg.time_boot_ms / 1e3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                got.append(self.pos)
            elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.mode = msg.custom_mode
                self.armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "STATUSTEXT":
                print(f"  autopilot: {msg.text}", file=sys.stderr)
            if timeout <= 0 and msg is None:
                break
        return got

    def command(self, cmd, *params, retries=5):
        for _ in range(retries):
            p = list(params) + [0] * (7 - len(params))
            self.m.mav.command_long_send(1, 1, cmd, 0, *p)
            end = time.time() + 1.5
            while time.time() < end:
                msg = self.m.recv_match(type=["COMMAND_ACK", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.2)
                if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                    return msg.result
                if msg is not None and msg.get_type() == "LOCAL_POSITION_NED":
                    self.pos = (msg.time_boot_ms / 1e3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        return None

    def target(self, mask, frame=mavutil.mavlink.MAV_FRAME_LOCAL_NED, p=(0, 0, 0), v=(0, 0, 0), a=(0, 0, 0)):
        self.m.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, *p, *v, *a, 0, 0)

    def hover(self):
        self.target(masks()["velstep"])


def interp(track, t):
    """Displacement along the track at time t (linear between samples)."""
    for (t0, d0), (t1, d1) in zip(track, track[1:]):
        if t0 <= t <= t1:
            return d0 + (d1 - d0) * (t - t0) / max(t1 - t0, 1e-9)
    return track[-1][1] if track else float("nan")


def trial(veh, form, sign, axis):
    mk = masks()[form]
    # NED vector of a component along the dodge axis, and where that axis is in a track sample.
    along = (lambda x: (0, x, 0)) if axis == "east" else (lambda x: (0, 0, -x))
    index, flip = (2, 1) if axis == "east" else (3, -1)
    # Settle in hover for 3 s.
    end = time.time() + 3.0
    while time.time() < end:
        veh.hover()
        veh.pump(0.02)
    start = veh.pos
    t_start = None
    track = []
    wall0 = time.time()
    push = 0.6 if form == "velhold" else PUSH_S
    sent_position = False
    while time.time() - wall0 < 2.0:
        age = time.time() - wall0
        if age < push:
            if form == "accel":
                veh.target(mk, a=along(sign * ACCEL))
            elif form == "velaccel":
                veh.target(mk, v=along(sign * min(ACCEL * age, VMAX)), a=along(sign * ACCEL))
            elif form in ("velstep", "velhold"):
                veh.target(mk, v=along(sign * VMAX))
            elif form == "position" and not sent_position:
                veh.target(mk, frame=mavutil.mavlink.MAV_FRAME_BODY_OFFSET_NED, p=along(sign * 0.7))
                sent_position = True
        elif form != "position":
            veh.hover()
        for s in veh.pump(0.02):
            if t_start is None:
                t_start = s[0]
            track.append((s[0] - t_start, flip * sign * (s[index] - start[index]), flip * sign * s[index + 3]))
    if form == "position":
        veh.hover()
    disp = [(t, d) for t, d, _ in track]
    reach = next((t for t, d in disp if d >= 0.2), float("nan"))
    return {
        "form": form,
        "direction": {("east", 1): "east", ("east", -1): "west", ("up", 1): "up", ("up", -1): "down"}[(axis, sign)],
        "displacement_m": {f"{h}": interp(disp, h) for h in HORIZONS},
        "peak_speed_m_s": max((v for _, _, v in track), default=float("nan")),
        "time_to_0.2_m_s": reach,
    }


def main():
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--repeats", type=int, default=2, help="trials per form and direction (default 2)")
    a.add_argument("--json", help="write the summary here too")
    a.add_argument("--axis", choices=["east", "up"], default="east", help="dodge east/west (default) or up/down")
    a.add_argument("--forms", default=",".join(FORMS), help=f"comma-separated forms to try (default {','.join(FORMS)})")
    a.add_argument("--connection", help="tcp:HOST:PORT of an autopilot already running; SITL is not started")
    args = a.parse_args()
    if args.repeats < 1:
        a.error("--repeats must be at least 1")
    forms = args.forms.split(",")
    unknown = [f for f in forms if f not in FORMS]
    if unknown:
        a.error(f"unknown form(s) {','.join(unknown)}; choose from {','.join(FORMS)}")
    sitl = None
    if args.connection:
        if not args.connection.startswith("tcp:"):
            a.error("--connection must be tcp:HOST:PORT")
        address = args.connection
    else:
        binary = os.environ.get("ARDUCOPTER_SITL")
        if not binary or not os.access(binary, os.X_OK):
            sys.exit("error: set ARDUCOPTER_SITL to the arducopter SITL binary you built (./waf configure --board sitl && ./waf copter), or give --connection")
        tree = os.path.abspath(os.path.join(os.path.dirname(binary), "..", "..", ".."))
        defaults = os.environ.get("ARDUCOPTER_DEFAULTS", os.path.join(tree, "Tools/autotest/default_params/copter.parm"))
        for f in defaults.split(","):
            if not os.path.isfile(f):
                sys.exit(f"error: no SITL parameter file at {f}; set ARDUCOPTER_DEFAULTS (comma-separated files, later ones win)")
        instance = int(os.environ.get("SITL_INSTANCE", "0"))
        sitl = Sitl(binary, defaults, instance)
        address = f"tcp:127.0.0.1:{5760 + 10 * instance}"
    try:
        veh = Vehicle(connect(address))
        for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,):
            veh.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20000)
        print("waiting for the position estimate (about 40 s)", file=sys.stderr)
        t0 = time.time()
        while True:
            veh.pump(1.0)
            if time.time() - t0 > 120:
                sys.exit("error: no position estimate within 120 s")
            if veh.pos is not None and time.time() - t0 > 5:
                veh.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
                if veh.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                    break
                time.sleep(2)
        if veh.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5) != 0:
            sys.exit("error: takeoff refused")
        end = time.time() + 10
        while time.time() < end:
            veh.pump(0.1)
        results = []
        sign = 1
        for _ in range(args.repeats):
            for form in forms:
                for _ in range(2):
                    r = trial(veh, form, sign, args.axis)
                    sign = -sign
                    d = r["displacement_m"]
                    print(
                        f"{form:9s} {r['direction']}: "
                        + " ".join(f"{h} s {d[str(h)]:+.3f} m" for h in HORIZONS)
                        + f", peak {r['peak_speed_m_s']:.2f} m/s, 0.2 m after {r['time_to_0.2_m_s']:.2f} s",
                        flush=True,
                    )
                    results.append(r)
        summary = {}
        for form in forms:
            rs = [r for r in results if r["form"] == form]
            mean = lambda xs: sum(xs) / len(xs)
            summary[form] = {
                "trials": len(rs),
                "displacement_m": {str(h): mean([r["displacement_m"][str(h)] for r in rs]) for h in HORIZONS},
                "peak_speed_m_s": mean([r["peak_speed_m_s"] for r in rs]),
                "time_to_0.2_m_s": mean([r["time_to_0.2_m_s"] for r in rs]),
            }
        out = {"trials": results, "mean": summary}
        print(json.dumps(summary, indent=1))
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1)
    finally:
        if sitl is not None:
            sitl.stop()


if __name__ == "__main__":
    main()
