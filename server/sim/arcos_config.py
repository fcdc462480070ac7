"""The simulated P3-AT's CONFIGpac: every field of the table, from the values of its model.

Like the vendor simulator, the reply carries the whole packet (through the lateral, power and
version fields), so that ARIA-based clients read real maxima instead of running off the end
and clamping every command to 0. Values the model has (limits, SIP cycle, watchdog, sonar,
encoder resolution) come from it; what the model does not simulate is reported as absent:
0 (no gripper, gyro, bumpers, charger, lateral motion, PID gains, battery thresholds), an
empty bootloader version and -128 for the temperature shutdown (ARIA's own "not reported").
"""

from __future__ import annotations

import math
from typing import Final

from server.drivers.p3at.config_packet import ConfigPacket
from server.sim.robot_model import ModelLimits

SERIAL_NUMBER: Final = "RSIM"
FIRMWARE_VERSION: Final = "RetraceSim 1"
PWM_MAX: Final = 400  # the vendor simulator's value; the model has no motor PWM
REV_COUNT: Final = 16570  # encoder counts per revolution (the value this simulator always sent)
LOW_BATTERY_DV: Final = 110  # low-battery alarm (decivolts)
TEMPERATURE_NOT_REPORTED: Final = -128


def _deg(rad: float) -> int:
    return round(math.degrees(rad))


def _mm(m: float) -> int:
    return round(m * 1000.0)


def sim_config_packet(
    limits: ModelLimits,
    *,
    name: str,
    robot_class: str,
    subclass: str,
    sip_period_s: float,
    watchdog_s: float,
    ticks_mm: float,
    sonar_count: int,
    sonar_per_sip: int,
) -> ConfigPacket:
    """The CONFIGpac of a simulated robot whose model has `limits` (its current settings).

    Parameters
    ----------
    limits:
        Current limits (SETV/SETRV/SETA/SETRA change them): ``*_max``, ``*_accel`` and
        ``*_decel`` report these; the tops report `top_speed_mps`, `top_turn_rate_radps`
        and the E-STOP decelerations (the hardest the model can change speed).
    name, robot_class, subclass:
        Identification, as in the SYNC2 reply.
    sip_period_s, watchdog_s:
        SIP period and watchdog time (s), reported in ms.
    ticks_mm:
        Encoder ticks per mm of the ENCODERpac.
    sonar_count, sonar_per_sip:
        Transducers in the ring and new readings per SIP (the sonar cycle is the SIP period
        shared among them).
    """
    sonar = 1 if sonar_count > 0 else 0
    sonar_cycle_ms = round(sip_period_s * 1000.0 / max(1, sonar_per_sip)) if sonar else 0
    return ConfigPacket(
        robot_type=robot_class,
        subtype=subclass,
        serial_number=SERIAL_NUMBER,
        four_mots=1 if subclass.startswith("p3at") else 0,
        rot_vel_top=_deg(limits.top_turn_rate_radps),
        trans_vel_top=_mm(limits.top_speed_mps),
        rot_acc_top=_deg(limits.estop_rot_decel_radps2),
        trans_acc_top=_mm(limits.estop_decel_mps2),
        pwm_max=PWM_MAX,
        name=name,
        sip_cycle_ms=round(sip_period_s * 1000.0),
        host_baud=0,
        aux1_baud=0,
        has_gripper=0,
        front_sonar=sonar,
        rear_sonar=sonar if sonar_count > 8 else 0,
        low_battery=LOW_BATTERY_DV,
        rev_count=REV_COUNT,
        watchdog_ms=round(watchdog_s * 1000.0),
        normal_mpacs=0,
        stall_val=0,
        stall_count=0,
        joy_vel=0,
        joy_rot_vel=0,
        rot_vel_max=_deg(limits.max_turn_rate_radps),
        trans_vel_max=_mm(limits.max_speed_mps),
        rot_accel=_deg(limits.rot_accel_radps2),
        rot_decel=_deg(limits.rot_decel_radps2),
        rot_kp=0,
        rot_kv=0,
        rot_ki=0,
        trans_accel=_mm(limits.accel_mps2),
        trans_decel=_mm(limits.decel_mps2),
        trans_kp=0,
        trans_kv=0,
        trans_ki=0,
        front_bumps=0,
        rear_bumps=0,
        charger=0,
        sonar_cycle=sonar_cycle_ms,
        auto_baud=0,  # HOSTBAUD is not simulated: a client must not switch speed
        gyro_type=0,
        drift_factor=0,
        aux2_baud=0,
        aux3_baud=0,
        ticks_mm=round(ticks_mm),
        shutdown_voltage=0,
        firmware_version=FIRMWARE_VERSION,
        gyro_cw=0,
        gyro_ccw=0,
        kinematics_delay=0,
        lat_vel_top=0,
        lat_accel_top=0,
        lat_vel_max=0,
        lat_accel=0,
        lat_decel=0,
        powerbot_charge_threshold=0,
        pdb_port=0,
        gyro_rate_limit=0,
        high_temperature_shutdown=TEMPERATURE_NOT_REPORTED,
        power_bits=0,
        battery_type=0,
        state_of_charge_low=0,
        state_of_charge_shutdown=0,
        firmware_bootloader_version="",
        config_flags=0,
        gyro_fw_version=0,
    )
