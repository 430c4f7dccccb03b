"""Our own 12-joint quadruped (Go1-sized, collision primitives only) and the trot gait that drives it.

The seed's Notspot "came with a preprogrammed trot gait" and the agent only sends velocity commands
[vx, vy, yaw_rate]; :class:`TrotGait` plays that role here. It is a Raibert-style trot: diagonal leg pairs
alternate, stance feet sweep backwards at the commanded body velocity (plus a measured drift feedforward and a
small, bounded integral correction from odometry), swing feet land half a stride ahead, and analytic inverse
kinematics turns foot positions into joint targets for position servos. The gait's clock does not depend on the
robot's state, so a whole control step of targets is planned in numpy at once; the only per-tick feedback is
:func:`level_feedback`, which lengthens the legs on the side the trunk tilts towards, so the trot survives an
exploring policy's noisy commands.

Dimensions and masses follow the Unitree Go1 (trunk 0.376 x 0.094 m, thigh and calf 0.213 m, ~12.7 kg). Only the
trunk box and the four foot spheres collide, and only with the world, which keeps physics cheap
(docs/ARCHITECTURE.md section 6).
"""

from __future__ import annotations

import numpy as np

from pipeline.envs.angles import wrap_angle

LEGS = ("FR", "FL", "RR", "RL")
# Hip joint positions in the trunk frame and the lateral offset of the thigh from the hip (Go1).
HIP_X, HIP_Y, THIGH_OFFSET = 0.1881, 0.04675, 0.08
THIGH_LENGTH = CALF_LENGTH = 0.213
FOOT_RADIUS = 0.022
TRUNK_HALF = (0.1881, 0.04675, 0.057)
STAND_HEIGHT = 0.27  # hip-to-foot height the gait holds (thigh ~0.88 rad, knee ~-1.77 rad)
_SIDE = {"FR": (1, -1), "FL": (1, 1), "RR": (-1, -1), "RL": (-1, 1)}  # (front/rear, left/right) signs

# Joint ranges (rad) and torque limits (N m) of the Go1.
ABDUCTION_RANGE = (-0.863, 0.863)
THIGH_RANGE = (-0.686, 4.501)
KNEE_RANGE = (-2.818, -0.888)
HIP_TORQUE, KNEE_TORQUE = 23.7, 35.55
KP = 150.0  # position-servo stiffness (N m / rad); damping comes from the joints

# Command limits of the action space: vx, vy in m/s, yaw_rate in rad/s. Forward speed is the one the gait has
# to track within 20% for 0.2-0.6 m/s (tests/test_icemaze.py); sideways and turning are slower on a trot of this size.
COMMAND_LOW = np.array([-0.6, -0.3, -1.0])
COMMAND_HIGH = np.array([0.6, 0.3, 1.0])

# Body-frame positions of each hip joint and of each foot in the standing pose, shape (4, 3).
HIP_POS = np.array([[sx * HIP_X, sy * HIP_Y, 0.0] for sx, sy in (_SIDE[leg] for leg in LEGS)])
LATERAL = np.array([_SIDE[leg][1] * THIGH_OFFSET for leg in LEGS])
FOOT_NOMINAL = HIP_POS + np.stack([np.zeros(4), LATERAL, np.full(4, -STAND_HEIGHT)], axis=1)
STAND_QPOS = np.tile([0.0, 0.9, -1.8], 4)
_RAISE = np.array([0.0, 0.0, 1e-3])  # finite-difference step (m) for the joints' sensitivity to foot height
MAX_CORRECTION = np.array([0.25, 0.1, 0.3])  # bound on the gait's integral velocity correction
# The open-loop trot (no correction) walks backwards 0.10-0.18 m/s at any command (measured, 2026-12-16, flat
# floor); the stride adds this much forward speed up front, and the integral correction trims what is left.
DRIFT_FEEDFORWARD = np.array([0.15, 0.0, 0.0])
# Walking at under this fraction of a commanded speed above BLOCKED_MIN_SPEED (m/s) counts as blocked.
BLOCKED_FRACTION, BLOCKED_MIN_SPEED = 0.5, 0.1


def robot_mjcf(name: str = "robot", pos: tuple[float, float, float] = (0.0, 0.0, 0.32)) -> str:
    """MJCF of the robot body tree (a free-floating trunk with four 3-joint legs), for a <worldbody>.

    Robot geoms sit in geom group 1 so the simulated LiDAR (group 0 only) never sees the robot itself, and use
    contype 2 / conaffinity 1 so they touch the world (contype 1 / conaffinity 2) but never each other.
    """
    legs = "\n".join(_leg_mjcf(leg) for leg in LEGS)
    hx, hy, hz = TRUNK_HALF
    cam_x = hx + 0.05  # on a bracket ahead of the hips, so the legs stay out of view
    return f"""
    <body name="{name}" pos="{pos[0]} {pos[1]} {pos[2]}">
      <freejoint name="root"/>
      <geom name="trunk" type="box" size="{hx} {hy} {hz}" mass="5.204" material="robot"
            group="1" contype="2" conaffinity="1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="lidar" pos="0 0 {hz + 0.05}" size="0.01"/>
      <geom name="lidar_can" type="cylinder" pos="0 0 {hz + 0.025}" size="0.04 0.025" mass="0.3"
            material="robot_dark" group="1" contype="0" conaffinity="0"/>
      <!-- Front RGB-D camera: D435 fields of view, 42 deg (RGB) and 58 deg (depth) vertical, tilted 10 deg
           down; the seed mounts it at the front of the body. -->
      <camera name="rgb" pos="{cam_x} 0 0.04" xyaxes="0 -1 0 0.1736 0 0.9848" fovy="42"/>
      <camera name="depth" pos="{cam_x} 0 0.04" xyaxes="0 -1 0 0.1736 0 0.9848" fovy="58"/>
      {legs}
    </body>"""


def _leg_mjcf(leg: str) -> str:
    """One leg: abduction about x at the hip, thigh and knee about y, a foot sphere at the end."""
    sx, sy = _SIDE[leg]
    hip = f"{sx * HIP_X} {sy * HIP_Y} 0"
    lat = sy * THIGH_OFFSET
    vis = 'group="1" contype="0" conaffinity="0"'
    return f"""
      <body name="{leg}_hip" pos="{hip}">
        <joint class="robot_joint" name="{leg}_hip" axis="1 0 0" range="{ABDUCTION_RANGE[0]} {ABDUCTION_RANGE[1]}"/>
        <geom type="cylinder" size="0.045 0.02" euler="1.5708 0 0" mass="0.68" material="robot_dark" {vis}/>
        <body name="{leg}_thigh" pos="0 {lat} 0">
          <joint class="robot_joint" name="{leg}_thigh" axis="0 1 0" range="{THIGH_RANGE[0]} {THIGH_RANGE[1]}"/>
          <geom type="capsule" fromto="0 0 0 0 0 {-THIGH_LENGTH}" size="0.022" mass="1.009"
                material="robot" {vis}/>
          <body name="{leg}_calf" pos="0 0 {-THIGH_LENGTH}">
            <joint class="robot_joint" name="{leg}_calf" axis="0 1 0" range="{KNEE_RANGE[0]} {KNEE_RANGE[1]}"/>
            <geom type="capsule" fromto="0 0 0 0 0 {-CALF_LENGTH + FOOT_RADIUS}" size="0.013" mass="0.166"
                  material="robot_dark" {vis}/>
            <geom name="{leg}_foot" type="sphere" pos="0 0 {-CALF_LENGTH}" size="{FOOT_RADIUS}" mass="0.06"
                  material="robot_dark" group="1" contype="2" conaffinity="1" condim="3" friction="0.8"/>
          </body>
        </body>
      </body>"""


def joint_defaults_mjcf() -> str:
    """<default> class for the robot's joints: damping and armature of a small quadruped's actuators."""
    return '<default class="robot_joint"><joint damping="1.5" armature="0.01" frictionloss="0.1"/></default>'


def actuators_mjcf() -> str:
    """Position servos on the 12 joints, in LEGS order (hip, thigh, calf), with the Go1's torque limits."""
    lines = []
    for leg in LEGS:
        for joint, torque in (("hip", HIP_TORQUE), ("thigh", HIP_TORQUE), ("calf", KNEE_TORQUE)):
            lines.append(
                f'<position name="{leg}_{joint}" joint="{leg}_{joint}" kp="{KP}" kv="1.0" '
                f'forcerange="{-torque} {torque}" ctrlrange="-3 5"/>'
            )
    return "<actuator>\n" + "\n".join(lines) + "\n</actuator>"


def sensors_mjcf() -> str:
    """The IMU of the seed's state: linear acceleration and angular velocity in the trunk frame."""
    return '<sensor><accelerometer name="accel" site="imu"/><gyro name="gyro" site="imu"/></sensor>'


def leg_inverse_kinematics(feet: np.ndarray) -> np.ndarray:
    """Joint angles (..., 12) putting each foot at ``feet`` (..., 4, 3), given in the trunk frame.

    Closed form for the Unitree leg: abduction rotates the leg plane, then a 2-link planar chain (knee bent
    backwards, i.e. negative) reaches the foot. Unreachable targets are clamped to the leg's reach. Any leading
    dims are kept, so a whole control step of gait ticks is solved in one call.
    """
    rel = feet - HIP_POS
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    r = np.sqrt(np.maximum(y**2 + z**2 - LATERAL**2, 1e-6))  # foot distance below the hip in the leg plane
    abduction = np.arctan2(z, y) - np.arctan2(-r, LATERAL)
    abduction = wrap_angle(abduction)
    reach = np.clip(np.hypot(x, r), 0.08, THIGH_LENGTH + CALF_LENGTH - 1e-3)
    cos_knee = (reach**2 - THIGH_LENGTH**2 - CALF_LENGTH**2) / (2 * THIGH_LENGTH * CALF_LENGTH)
    knee = -np.arccos(np.clip(cos_knee, -1.0, 1.0))
    thigh = np.arctan2(-x, r) - np.arctan2(CALF_LENGTH * np.sin(knee), THIGH_LENGTH + CALF_LENGTH * np.cos(knee))
    return np.stack([abduction, thigh, knee], axis=-1).reshape(*feet.shape[:-2], 12)


class TrotGait:
    """Trot gait: turns velocity commands into joint targets, a whole control step of gait ticks at a time.

    State per leg is the foot's horizontal offset from its standing position, so a command that changes
    mid-stride never makes a foot jump: stance feet keep sweeping, swing feet re-aim their landing point.
    The gait clock does not depend on the robot's state, so :meth:`plan` computes every tick of a control step
    in numpy (a handful of array operations per stance or swing phase, not a Python call per tick).
    """

    def __init__(
        self,
        period: float = 0.3,
        duty: float = 0.5,
        step_height: float = 0.07,
        correction_gain: float = 0.5,
    ) -> None:
        self.period = period
        self.duty = duty
        self.step_height = step_height
        self.correction_gain = correction_gain
        # Diagonal pairs move together: FR with RL, FL with RR.
        self.phase_offset = np.array([0.0, 0.5, 0.5, 0.0])
        self._groups = [np.flatnonzero(self.phase_offset == p) for p in np.unique(self.phase_offset)]
        self.reset()

    def reset(self) -> None:
        """Standing pose, all feet under the hips, gait clock at zero."""
        self.time = 0.0
        self.offset = np.zeros((4, 2))
        self.swing_start = np.zeros((4, 2))
        self.was_swing = np.zeros(4, dtype=bool)
        self.correction = np.zeros(3)
        self.height_sensitivity = np.zeros((0, 12))

    def foot_velocity(self, command: np.ndarray) -> np.ndarray:
        """Body-frame ground velocity under each foot for commands [..., vx, vy, yaw_rate], shape (..., 4, 2)."""
        vx, vy, wz = command[..., 0:1], command[..., 1:2], command[..., 2:3]
        return np.stack((vx - wz * FOOT_NOMINAL[:, 1], vy + wz * FOOT_NOMINAL[:, 0]), axis=-1)

    def correct(self, commanded: np.ndarray, measured: np.ndarray) -> None:
        """Integral correction of the stride from a window's mean commanded and measured body velocity.

        An open-loop trot drifts (this one walks backwards ~0.1 m/s when stepping in place), so the stride gets
        an integral correction. It is updated once per control step (a gain per step, below 1 so the delay of the
        odometry window does not make it oscillate), bounded, and its linear part is held while the robot walks
        at under BLOCKED_FRACTION of the commanded speed: against a wall or slipping on ice that error is not
        drift, and integrating it winds the stride up into a sideways push that slides the robot along the wall.
        """
        commanded = np.asarray(commanded, dtype=np.float64)
        measured = np.asarray(measured, dtype=np.float64)
        speed = float(np.hypot(commanded[0], commanded[1]))
        error = commanded - measured
        if speed > BLOCKED_MIN_SPEED and measured[:2] @ commanded[:2] < BLOCKED_FRACTION * speed**2:
            error[:2] = 0.0  # blocked: hold the stride's correction, keep countering the turn a wall pushes into
        self.correction = np.clip(self.correction + self.correction_gain * error, -MAX_CORRECTION, MAX_CORRECTION)

    def plan(self, commands: np.ndarray, dts: np.ndarray) -> np.ndarray:
        """Joint targets (T, 12) for T gait ticks of lengths ``dts`` (T,) under body-velocity commands (T, 3).

        The integral correction is added to every command. Advances the gait state to the end of the ticks. Also
        sets ``height_sensitivity`` (T, 12): each joint's change per metre of its foot's height, with which
        :func:`level_feedback` lengthens or shortens legs tick by tick without solving the IK again.
        """
        commands = np.asarray(commands, dtype=np.float64).reshape(-1, 3) + DRIFT_FEEDFORWARD + self.correction
        dts = np.asarray(dts, dtype=np.float64).reshape(-1)
        times = np.add.accumulate(np.r_[self.time, dts])[1:]  # tick by tick, as a running clock adds them
        phase = (times[:, None] / self.period + self.phase_offset) % 1.0  # (T, 4)
        swing = phase >= self.duty
        s = np.clip((phase - self.duty) / (1.0 - self.duty), 0.0, 1.0)
        sweep = self.foot_velocity(commands)  # (T, 4, 2)
        offsets = np.empty_like(sweep)
        for legs in self._groups:  # legs of a diagonal pair share their phases
            self._plan_legs(legs, swing[:, legs[0]], s[:, legs], sweep[:, legs], dts, offsets)
        self.time = float(times[-1]) if len(times) else self.time
        self.was_swing = swing[-1].copy() if len(times) else self.was_swing
        self.offset = offsets[-1].copy() if len(times) else self.offset
        lift = np.where(swing, self.step_height * np.sin(np.pi * s), 0.0)
        feet = FOOT_NOMINAL + np.concatenate((offsets, lift[..., None]), axis=-1)
        targets = leg_inverse_kinematics(feet)
        self.height_sensitivity = (leg_inverse_kinematics(feet + _RAISE) - targets) / _RAISE[2]
        return targets

    def _plan_legs(
        self,
        legs: np.ndarray,
        swing: np.ndarray,
        s: np.ndarray,
        sweep: np.ndarray,
        dts: np.ndarray,
        out: np.ndarray,
    ) -> None:
        """Foot offsets of legs that share a phase, one stance or swing stretch at a time (closed forms).

        Stance: the foot stays on the ground, so in the body frame it moves back at the body's velocity (a
        cumulative sum). Swing: a smooth move from lift-off to half a stride ahead of the hip (Raibert's neutral
        point), re-aimed at every tick's command.
        """
        offset = self.offset[legs].copy()
        swing_start = self.swing_start[legs].copy()
        was_swing = bool(self.was_swing[legs[0]])
        edges = np.flatnonzero(np.diff(swing)) + 1
        for a, b in zip(np.r_[0, edges], np.r_[edges, len(swing)], strict=True):
            if b <= a:
                continue
            if swing[a]:
                if not was_swing:
                    swing_start = offset
                blend = (0.5 - 0.5 * np.cos(np.pi * s[a:b]))[..., None]  # (n, legs, 1)
                stretch = (1 - blend) * swing_start + blend * sweep[a:b] * (self.duty * self.period / 2)
            else:
                stretch = offset - np.cumsum(sweep[a:b] * dts[a:b, None, None], axis=0)
            out[a:b, legs] = stretch
            offset = stretch[-1]
            was_swing = bool(swing[a])
        self.swing_start[legs] = swing_start


# Trunk-level feedback: lengthen the legs on the side the trunk tilts towards, in proportion to the
# tilt (dimensionless gain on each foot's height error) and its rate (s), up to LEVEL_MAX_DZ per foot.
LEVEL_GAIN, LEVEL_DAMPING, LEVEL_MAX_DZ = 0.5, 0.03, 0.05
# Per joint (LEGS order, 3 joints each), its foot's (x, y) lever arm in the trunk frame; with the gains folded in,
# so that a tick costs two small matrix products (this runs once per gait tick, in Python).
_LEVER = np.repeat(FOOT_NOMINAL[:, :2], 3, axis=0)
_TILT_TO_DZ = LEVEL_GAIN * _LEVER  # (12, 2), from the world vertical's (x, y) in the trunk frame
_RATE_TO_DZ = LEVEL_DAMPING * _LEVER @ np.array([[0.0, -1.0], [1.0, 0.0]])  # (12, 2), from the gyro's (x, y)


def level_feedback(up: np.ndarray, gyro: np.ndarray, sensitivity: np.ndarray) -> np.ndarray:
    """Joint offsets (12,) that push the trunk back towards level.

    ``up`` is the world vertical in the trunk frame (x, y components; (0, 0) when level), ``gyro`` the trunk's
    body-frame angular velocity (x, y), ``sensitivity`` the (12,) joint change per metre of foot height. A foot
    whose side tilts down is already lower by ``up . (x, y)``; lowering it further tilts the trunk back, and the
    gyro term damps the roll and pitch rates (the tilt of ``up`` changes at (-gyro_y, gyro_x)).
    """
    dz = _TILT_TO_DZ @ up + _RATE_TO_DZ @ gyro
    return sensitivity * np.minimum(np.maximum(dz, -LEVEL_MAX_DZ), LEVEL_MAX_DZ)
