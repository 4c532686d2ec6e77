"""What the MAVSDK side of the interop check reads with: the vehicle's own answers as
MAVSDK's MavlinkDirect sees them (:class:`Wire`), subscription helpers, positions, and
which MAVLink message each telemetry subscription is made from."""

from __future__ import annotations

import asyncio
import json
import math
import time

# what MAVSDK's telemetry plugin makes each subscription from (telemetry_impl.cpp)
TELEMETRY_SOURCE = {
    "actuator_control_target": "ACTUATOR_CONTROL_TARGET",
    "actuator_output_status": "ACTUATOR_OUTPUT_STATUS",
    "altitude": "ALTITUDE",
    "armed": "HEARTBEAT",
    "attitude_angular_velocity_body": "ATTITUDE or ATTITUDE_QUATERNION",
    "attitude_euler": "ATTITUDE",
    "attitude_quaternion": "ATTITUDE_QUATERNION",
    "battery": "BATTERY_STATUS (SYS_STATUS until one comes)",
    "distance_sensor": "DISTANCE_SENSOR",
    "fixedwing_metrics": "VFR_HUD",
    "flight_mode": "HEARTBEAT",
    "gps_info": "GPS_RAW_INT",
    "ground_truth": "HIL_STATE_QUATERNION",
    "heading": "GLOBAL_POSITION_INT",
    "health": "HEARTBEAT (health from SYS_STATUS, HOME_POSITION)",
    "health_all_ok": "HEARTBEAT, SYS_STATUS",
    "home": "HOME_POSITION",
    "imu": "HIGHRES_IMU",
    "in_air": "EXTENDED_SYS_STATE",
    "landed_state": "EXTENDED_SYS_STATE",
    "odometry": "ODOMETRY",
    "position": "GLOBAL_POSITION_INT",
    "position_velocity_ned": "LOCAL_POSITION_NED",
    "raw_gps": "GPS_RAW_INT",
    "raw_imu": "RAW_IMU",
    "rc_status": "RC_CHANNELS, SYS_STATUS",
    "scaled_imu": "SCALED_IMU",
    "scaled_pressure": "SCALED_PRESSURE",
    "status_text": "STATUSTEXT",
    "unix_epoch_time": "SYSTEM_TIME",
    "velocity_ned": "GLOBAL_POSITION_INT",
    "vtol_state": "EXTENDED_SYS_STATE",
    "wind": "WIND_COV",
}

MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
              4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


def metres(a, b) -> float:
    """Ground distance between two objects with latitude_deg and longitude_deg."""
    dn = (b.latitude_deg - a.latitude_deg) * 111_320.0
    de = (b.longitude_deg - a.longitude_deg) * 111_320.0 * math.cos(math.radians(a.latitude_deg))
    return math.hypot(dn, de)


def offset(p, north: float, east: float) -> tuple[float, float]:
    """The latitude and longitude ``north``, ``east`` metres from ``p``."""
    return (p.latitude_deg + north / 111_320.0,
            p.longitude_deg + east / (111_320.0 * math.cos(math.radians(p.latitude_deg))))


class Point:
    def __init__(self, lat: float, lon: float) -> None:
        self.latitude_deg, self.longitude_deg = lat, lon


async def first(agen, timeout: float = 5.0):
    """The first value of a subscription, then unsubscribe."""
    try:
        return await asyncio.wait_for(agen.__anext__(), timeout)
    finally:
        await agen.aclose()


async def until(agen, cond, timeout: float):
    """The first value of a subscription that satisfies ``cond`` within ``timeout`` s."""
    end = time.monotonic() + timeout
    try:
        while (left := end - time.monotonic()) > 0:
            x = await asyncio.wait_for(agen.__anext__(), min(left, 8.0))
            if cond(x):
                return x
    except (TimeoutError, StopAsyncIteration):
        pass
    finally:
        await agen.aclose()
    return None


class Wire:
    """Every COMMAND_ACK and STATUSTEXT the vehicle sent, as MAVSDK's MavlinkDirect saw them:
    what the autopilot answered each step."""

    def __init__(self, direct) -> None:
        self.direct, self.log, self.tasks = direct, [], []
        self.custom_mode: int | None = None  # the heartbeat's

    def start(self) -> None:
        for name in ("COMMAND_ACK", "STATUSTEXT", "HEARTBEAT"):
            self.tasks.append(asyncio.create_task(self._listen(name)))

    async def _listen(self, name: str) -> None:
        async for m in self.direct.subscribe_message(name):
            f = json.loads(m.fields_json)
            if name == "HEARTBEAT":
                if m.component_id == 1:
                    self.custom_mode = f.get("custom_mode")
            elif name == "COMMAND_ACK":
                self.log.append(f"ACK {f.get('command')}: "
                                f"{MAV_RESULT.get(f.get('result'), f.get('result'))}")
            else:
                self.log.append(f"TEXT {f.get('text', '')!r}")

    def mark(self) -> int:
        return len(self.log)

    def tail(self, n: int = 4) -> str:
        return "; ".join(self.log[-n:]) or "nothing"

    def since(self, mark: int) -> str:
        seen = [x for x in self.log[mark:] if not x.startswith("ACK 511:")]  # rates asked
        return "; ".join(seen[:6]) or "no COMMAND_ACK or STATUSTEXT"
