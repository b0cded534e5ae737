"""What the simulated Rover says: one encoder per MAVLink message it sends, each built from the
vehicle's state at the moment it goes out, as Rover's GCS_MAVLINK::try_send_message does.

Apart from the vehicle so that every field a ground station reads is in one place, checked
against Rover's sources message by message; when each is sent is `sim.autopilot.streams`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import streams
from sim.autopilot.angles import bearing, wrap_pi
from sim.autopilot.links import Link
from sim.autopilot.modes import AUTOPILOT_MODES, HOLD, INITIALISING, MANUAL
from sim.sensors import body_specific_force

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot

# EKF_STATUS_REPORT flags before and with GPS
EKF_BEFORE_GPS = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_CONST_POS_MODE
)
EKF_WITH_GPS = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_REL
    | mavlink.EKF_PRED_POS_HORIZ_ABS
)

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY
)
SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # "4.5.7 official"
GRAVITY = 9.80665
EARTH_FIELD_NED = (200.0, 0.0, 420.0)  # mGauss


class Telemetry:
    """The messages `vehicle` sends, by name; `seed` fixes the IMU noise."""

    def __init__(self, vehicle: SimAutopilot, seed: int) -> None:
        self.ap = vehicle
        self._rng = np.random.default_rng(seed)  # IMU noise
        self.encoders: dict[str, Callable[[], mavlink.MAVLink_message | None]] = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "GPS_RAW_INT": self.gps_raw_int,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "ATTITUDE": self.attitude,
            "RAW_IMU": self.raw_imu,
            "SCALED_IMU": self.scaled_imu,
            "SIMSTATE": self.simstate,
            "VFR_HUD": self.vfr_hud,
            "SYSTEM_TIME": self.system_time,
            "BATTERY_STATUS": self.battery_status,
            "EKF_STATUS_REPORT": self.ekf_status_report,
            "DISTANCE_SENSOR": self.distance_sensor,
            "HOME_POSITION": self.home_position,
            "NAV_CONTROLLER_OUTPUT": self.nav_controller_output,
            "POSITION_TARGET_GLOBAL_INT": self.position_target_global_int,
            "SERVO_OUTPUT_RAW": self.servo_output_raw,
            "RELAY_STATUS": self.relay_status,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "FENCE_STATUS": vehicle.fence.fence_status,
            "WATER_DEPTH": vehicle.echosounder.water_depth,
        }

    def message_name(self, msg_id: float) -> str | None:
        """The name of the message with MAVLink id `msg_id`, if we can send it."""
        if not (math.isfinite(msg_id) and msg_id == int(msg_id)):
            return None
        entry = mavlink.mavlink_map.get(int(msg_id))
        name = entry.msgname if entry is not None else None
        return name if name in self.encoders else None

    def send(self, link: Link, name: str, droppable: bool = False) -> None:
        """Encode `name` now and send it on `link` (nothing when there is nothing to say)."""
        encode = self.encoders.get(name)
        msg = encode() if encode else None
        for m in msg if isinstance(msg, list) else [] if msg is None else [msg]:
            link.send(m, droppable)

    def send_due(self) -> None:
        """Every message due now on every connected link (stream messages may be dropped on a
        link that does not keep up; HEARTBEAT never is)."""
        for link in self.ap.links:
            if not link.connected():
                continue
            for name in streams.due(link, self.ap.t):
                self.send(link, name, droppable=name != "HEARTBEAT")

    def heartbeat(self):
        ap = self.ap
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.mode in AUTOPILOT_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.mode == MANUAL:
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if ap.armed and ap.mode != INITIALISING:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafe or ap.ekf_check.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        elif ap.mode == INITIALISING:
            status = mavlink.MAV_STATE_CALIBRATING
        elif ap.mode == HOLD:
            status = mavlink.MAV_STATE_STANDBY
        else:
            status = mavlink.MAV_STATE_ACTIVE
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SURFACE_BOAT,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            ap.mode,
            status,
            3,
        )

    def sys_status(self):
        """GCS_MAVLINK::send_sys_status: the battery's mV, cA and remaining %."""
        ap = self.ap
        b = ap.battery
        health = SENSORS & ~(mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
        if ap.gps_fix is not None:
            health |= mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if ap.ekf_ready:
            health |= mavlink.MAV_SYS_STATUS_AHRS
        return mavlink.MAVLink_sys_status_message(
            SENSORS, SENSORS, health, 150,
            int(b.voltage() * 1000), int(round(b.current * 100)),
            int(round(b.remaining * 100)), 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def gps_raw_int(self):
        ap = self.ap
        fix = ap.gps_fix
        if fix is None:
            return mavlink.MAVLink_gps_raw_int_message(
                ap.time_boot_ms * 1000, 1, 0, 0, 0, 65535, 65535, 0, 0, 4 if ap.t > 3 else 0
            )
        ve, vn = fix.vel_e or 0.0, fix.vel_n or 0.0
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        h_acc = fix.h_acc_m or 0.0
        # without a fix: time_usec stays at the last fix, lat/lon still change (as ArduPilot)
        return mavlink.MAVLink_gps_raw_int_message(
            int(ap._gps_fix_t * 1e6), fix.fix_type,
            int(round(fix.lat * 1e7)), int(round(fix.lon * 1e7)), 0,
            int(round(100 * max(0.6, h_acc / 2.0))) if h_acc else 65535, 180,
            int(round(math.hypot(ve, vn) * 100)), int(round(cog * 100)) % 36000,
            fix.sats or 0, 0, int(h_acc * 1000), 3000, int((fix.vel_acc or 0) * 1000), 0, 0,
        )  # fmt: skip

    def global_position_int(self):
        ap = self.ap
        hdg = int(round(math.degrees(ap.boat.state.heading) * 100)) % 36000
        if not ap.ekf.origin_set:  # ahrs.get_location() fails: ArduPilot sends zeros
            return mavlink.MAVLink_global_position_int_message(
                ap.time_boot_ms, 0, 0, 0, 0, 0, 0, 0, hdg
            )
        lat, lon = ap.frame.to_geodetic(*ap.position())
        ve, vn = ap.boat.ground_velocity()
        return mavlink.MAVLink_global_position_int_message(
            ap.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0,
            int(round(vn * 100)), int(round(ve * 100)), 0, hdg,
        )  # fmt: skip

    def local_position_ned(self):
        ap = self.ap
        if not ap.ekf.origin_set:
            return None
        px, py = ap.position()
        hx, hy = ap.origin  # LOCAL_POSITION_NED is relative to the EKF origin
        ve, vn = ap.boat.ground_velocity()
        return mavlink.MAVLink_local_position_ned_message(
            ap.time_boot_ms, py - hy, px - hx, 0.0, vn, ve, 0.0
        )

    def attitude(self):
        ap = self.ap
        s = ap.boat.state
        att = ap.compass.measure(ap.t, s.heading, *ap.boat.attitude)  # AHRS errors in
        return mavlink.MAVLink_attitude_message(
            ap.time_boot_ms, att.roll_rad, att.pitch_rad, att.heading_rad, 0.0, 0.0, s.r
        )

    def _imu_fields(self) -> list[int]:
        ap = self.ap
        s = ap.boat.state
        ax, ay = ap.boat.accel_body
        acc = body_specific_force(ax, ay, *ap.boat.attitude) + self._rng.normal(0.0, 0.05, 3)
        gz = ap.imu.measure(ap.t, s.r).rate_rad_s
        gyro = [*self._rng.normal(0.0, 0.002, 2), gz]
        n, e, d = EARTH_FIELD_NED
        ch, sh = math.cos(s.heading), math.sin(s.heading)
        mag = [n * ch + e * sh, -n * sh + e * ch, d]
        return (
            [int(round(a / GRAVITY * 1000)) for a in acc]
            + [int(round(g * 1000)) for g in gyro]
            + [int(round(m)) for m in mag]
        )

    def raw_imu(self):
        ap = self.ap
        return mavlink.MAVLink_raw_imu_message(ap.time_boot_ms * 1000, *self._imu_fields())

    def scaled_imu(self):
        ap = self.ap
        return mavlink.MAVLink_scaled_imu_message(ap.time_boot_ms, *self._imu_fields())

    def simstate(self):
        ap = self.ap
        s = ap.boat.state
        ax, ay = ap.boat.accel_body
        lat, lon = ap.frame.to_geodetic(s.x, s.y)
        return mavlink.MAVLink_simstate_message(
            0.0, 0.0, wrap_pi(s.heading), ax, ay, -GRAVITY, 0.0, 0.0, s.r,
            int(round(lat * 1e7)), int(round(lon * 1e7)),
        )  # fmt: skip

    def vfr_hud(self):
        ap = self.ap
        speed = ap.boat.speed_over_ground()
        heading = int(round(math.degrees(ap.boat.state.heading))) % 360
        # GCS_MAVLINK_Rover::vfr_hud_throttle: the motors' throttle, -100..100 as an int16,
        # sent in VFR_HUD's uint16 field (reversing wraps: -7 goes as 65529)
        throttle = int(round(ap.throttle * 100)) % 65536 if ap.armed else 0
        return mavlink.MAVLink_vfr_hud_message(speed, speed, heading, throttle, 0.0, 0.0)

    def system_time(self):
        """AP_RTC is set from the first GPS fix: until then time_unix_usec is 0, as Rover's."""
        ap = self.ap
        unix = int((ap._unix0 + ap.t) * 1e6) if ap.gps_fix is not None else 0
        return mavlink.MAVLink_system_time_message(unix, ap.time_boot_ms)

    def battery_status(self):
        """GCS_MAVLINK::send_battery_status for an analog voltage + current monitor: no cell
        voltages (the pack's in the first cell, UINT16_MAX in the rest), function and type
        unknown, no temperature; current cA, consumed mAh, energy hJ, remaining %; charge
        state LOW once the battery failsafe has triggered, else OK."""
        b = self.ap.battery
        cells = [min(int(b.voltage() * 1000), 0xFFFE)] + [0xFFFF] * 9
        return mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_UNKNOWN, mavlink.MAV_BATTERY_TYPE_UNKNOWN, 32767,
            cells, int(round(b.current * 100)), int(b.consumed_mah), int(b.consumed_wh * 36),
            int(round(b.remaining * 100)), b.time_remaining_s(),
            mavlink.MAV_BATTERY_CHARGE_STATE_LOW if self.ap.battery_failsafe
            else mavlink.MAV_BATTERY_CHARGE_STATE_OK, [0] * 4, 0, 0,
        )  # fmt: skip

    def ekf_status_report(self):
        ap = self.ap
        if ap.ekf_ready:
            return mavlink.MAVLink_ekf_status_report_message(
                EKF_WITH_GPS, 0.05, ap.ekf.pos_horiz_variance(ap.t), 0.02, 0.02, 0.0
            )
        return mavlink.MAVLink_ekf_status_report_message(EKF_BEFORE_GPS, 0.0, 0.0, 0.01, 0.02, 0.0)

    def distance_sensor(self):
        """The proximity sectors (`sim.autopilot.proximity`, PRX1_TYPE 10), one message each;
        without it (PRX1_TYPE 0) Rover accepts the interval and sends none (the scanner is not
        one of its sensors)."""
        return self.ap.proximity.distance_sensors()

    def home_position(self):
        ap = self.ap
        if ap.home is None:
            return None
        lat, lon = ap.frame.to_geodetic(*ap.home)
        return mavlink.MAVLink_home_position_message(
            int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0.0, 0.0, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, ap.time_boot_ms * 1000,
        )  # fmt: skip

    def nav_controller_output(self):
        ap = self.ap
        if ap.mode not in AUTOPILOT_MODES or not ap.ekf_ready:
            return None
        g = ap.guidance
        dest = g.destination()
        px, py = ap.position()
        dist = math.hypot(dest[0] - px, dest[1] - py) if dest else 0.0
        wp_bearing = math.degrees(bearing(px, py, *dest)) if dest else 0.0
        return mavlink.MAVLink_nav_controller_output_message(
            0.0, 0.0, int(round(math.degrees(g.desired_yaw))), int(round(wp_bearing)),
            min(int(dist), 65535), 0.0, g.desired_speed - g.forward_speed(), 0.0,
        )  # fmt: skip

    def position_target_global_int(self):
        ap = self.ap
        dest = ap.guidance.destination()
        if dest is None:
            return None
        lat, lon = ap.frame.to_geodetic(*dest)
        return mavlink.MAVLink_position_target_global_int_message(
            ap.time_boot_ms, mavlink.MAV_FRAME_GLOBAL, 0xFFF8,
            int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, 0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def _motor_pwm(self) -> tuple[int, int]:
        """SERVO1 / SERVO3: steering + throttle, or left + right throttle (skid steering)."""
        ap = self.ap
        if not ap.armed:
            return 1500, 1500
        if ap.boat.params.propulsion == "differential":
            left, right = ap.throttle + ap.steering, ap.throttle - ap.steering
            scale = max(1.0, abs(left), abs(right))
            a, b = left / scale, right / scale
        else:
            a, b = ap.steering, ap.throttle
        return int(1500 + 400 * a), int(1500 + 400 * b)

    def servo_output_raw(self):
        ap = self.ap
        pwm = [0] * 16
        pwm[0], pwm[2] = self._motor_pwm()
        for channel, value in ap.servo_pwm.items():
            pwm[channel - 1] = value
        # time_usec is uint32 here: Rover sends AP_HAL::micros(), which wraps after 71.6 min
        return mavlink.MAVLink_servo_output_raw_message(
            (ap.time_boot_ms * 1000) & 0xFFFFFFFF, 0, *pwm
        )

    def relay_status(self):
        ap = self.ap
        r = ap.relays
        return mavlink.MAVLink_relay_status_message(ap.time_boot_ms, r.on_mask(), r.present_mask())

    def autopilot_version(self):
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        return mavlink.MAVLink_autopilot_version_message(
            caps, SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )
