"""The seed's simple maze and its MJCF: start at the top, goal at the bottom right, two hallways between them.

Seen from above (x to the right, y up, metres)::

    8 +-----------------------------+
      |             S               |   top hall: the robot starts in the middle, facing down
  6.5 |-----+               +-------|
      |  L  |               |   R   |   two hallways, each with a 1-degree two-sided ramp (shaded)
      | /// |    central    |  ///  |   across its whole width; one of them is icy
      | /// |     block     |  ///  |
  1.5 |     +---------------+       |
      |                         G   |   bottom hall: the goal at the bottom right
    0 +-----------------------------+
      0    1.5             4.5      6

The right hallway is the shorter way to the goal, so a planner that does not know about the ice takes it first.
The ramps have the floor's material and there is no light whose direction could shade a 1-degree slope
differently from the floor, so in RGB a ramp is invisible, as the seed's "ramp matching the floor color" asks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.envs.icemaze import robot
from pipeline.envs.rendering import FAST_VISUAL_XML

HALLWAYS = ("left", "right")


@dataclass(frozen=True)
class Box2D:
    """An axis-aligned wall block seen from above: centre and half sizes in metres."""

    x: float
    y: float
    hx: float
    hy: float


@dataclass(frozen=True)
class MazeLayout:
    """Where everything is. Hallways run along y; ``hallway_x`` holds each hallway's centre line."""

    width: float = 6.0
    height: float = 8.0
    hall: float = 1.5  # width of every hall
    start: tuple[float, float, float] = (3.0, 7.25, -math.pi / 2)  # x, y, yaw: top middle, facing down
    goal: tuple[float, float] = (5.25, 0.75)  # bottom right
    ramp_center_y: float = 4.0
    ramp_side_length: float = 1.5  # horizontal length of each slope of the two-sided ramp
    ramp_degrees: float = 1.0  # seed: "a 1 degree two-sided ramp"
    wall_height: float = 1.0
    wall_thickness: float = 0.1

    @property
    def hallway_x(self) -> dict[str, float]:
        return {"left": self.hall / 2, "right": self.width - self.hall / 2}

    @property
    def ramp_height(self) -> float:
        return self.ramp_side_length * math.tan(math.radians(self.ramp_degrees))

    def ramp_span(self) -> tuple[float, float]:
        """y range covered by each ramp (both slopes)."""
        return self.ramp_center_y - self.ramp_side_length, self.ramp_center_y + self.ramp_side_length

    def walls(self) -> list[Box2D]:
        """Outer walls and the central block that separates the two hallways."""
        w, h, t = self.width, self.height, self.wall_thickness
        block = Box2D(w / 2, h / 2, w / 2 - self.hall, h / 2 - self.hall)
        return [
            Box2D(w / 2, -t / 2, w / 2 + t, t / 2),
            Box2D(w / 2, h + t / 2, w / 2 + t, t / 2),
            Box2D(-t / 2, h / 2, t / 2, h / 2),
            Box2D(w + t / 2, h / 2, t / 2, h / 2),
            block,
        ]

    def route(self, hallway: str) -> list[tuple[float, float]]:
        """Waypoints from the start to the goal through ``hallway``: along the top hall, down, then to the goal."""
        x = self.hallway_x[hallway]
        top = self.height - self.hall / 2
        bottom = self.hall / 2
        return [(x, top), (x, bottom), self.goal]

    def hallway_of(self, x: float, y: float) -> str | None:
        """Which hallway a point lies in (between the top and bottom halls), or None."""
        if not self.hall <= y <= self.height - self.hall:
            return None
        if x <= self.hall:
            return "left"
        if x >= self.width - self.hall:
            return "right"
        return None


def ramp_geom_names(hallway: str) -> tuple[str, str]:
    """The two slope geoms of a hallway's ramp: the one rising towards the ridge and the one falling away."""
    return f"ramp_{hallway}_north", f"ramp_{hallway}_south"


def _ramp_mjcf(layout: MazeLayout, hallway: str, friction: float) -> str:
    """Two thin boxes tilted by +-1 degree whose top faces meet at a ridge across the hallway.

    The boxes reach into the side walls so that their ends are hidden, and their lower parts sink below the floor.
    ``priority="1"`` beats the feet's 0, so a contact uses the ramp's friction instead of the larger of the two
    (MuJoCo's default), without which an icy ramp would be as grippy as the feet (docs/ARCHITECTURE.md 6).
    """
    angle = math.radians(layout.ramp_degrees)
    thickness = 0.05
    length = layout.ramp_side_length / math.cos(angle)
    half_x = layout.hall / 2 + layout.wall_thickness / 2
    x = layout.hallway_x[hallway]
    geoms = []
    for name, sign in zip(ramp_geom_names(hallway), (1, -1), strict=True):
        # Centre of the top face is half a slope from the ridge; the box centre lies half a thickness below it.
        top_y = layout.ramp_center_y + sign * layout.ramp_side_length / 2
        top_z = layout.ramp_height / 2
        cy = top_y - sign * math.sin(angle) * thickness / 2
        cz = top_z - math.cos(angle) * thickness / 2
        # The north slope falls towards +y, so its top-face normal (0, sin, cos) is the z axis turned by -angle.
        geoms.append(
            f'<geom name="{name}" type="box" pos="{x} {cy:.6f} {cz:.6f}" '
            f'size="{half_x} {length / 2:.6f} {thickness / 2}" euler="{-sign * angle:.8f} 0 0" '
            f'material="floor" friction="{friction} 0.005 0.0001" priority="1" group="0"/>'
        )
    return "\n".join(geoms)


def maze_mjcf(
    layout: MazeLayout,
    timestep: float,
    ground_friction: float,
    offscreen_size: tuple[int, int],
) -> str:
    """The whole scene as one MJCF string: maze, both ramps (dry friction; the env makes one icy), robot.

    ``offscreen_size`` (width, height) must cover the largest image any camera renders.
    Rendering settings follow a measurement here: MuJoCo's default shadows and multisampling make CPU rendering
    ~15x slower, so shadows, multisampling and reflections are off (see also the scene flags in the env).
    """
    # Walls are smooth (friction 0.1, with priority over the robot's geoms): a robot walking into one should stall,
    # as the seed's "stuck at a wall" says, not climb it with its trunk and flip over.
    walls = "\n".join(
        f'<geom name="wall{i}" type="box" pos="{b.x} {b.y} {layout.wall_height / 2}" '
        f'size="{b.hx} {b.hy} {layout.wall_height / 2}" material="wall" friction="0.1" priority="1" group="0"/>'
        for i, b in enumerate(layout.walls())
    )
    ramps = "\n".join(_ramp_mjcf(layout, hallway, ground_friction) for hallway in HALLWAYS)
    sx, sy, syaw = layout.start
    gx, gy = layout.goal
    cx, cy = layout.width / 2, layout.height / 2
    off_w, off_h = offscreen_size
    return f"""
<mujoco model="icemaze">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="implicitfast"/>
  <statistic extent="5" center="{cx} {cy} 0.5"/>
  <visual>
    {FAST_VISUAL_XML}
    <global offwidth="{off_w}" offheight="{off_h}"/>
    <map znear="0.002" zfar="20"/>
    <!-- The headlight only adds ambient light: a light along the view direction would shade the ramps. -->
    <headlight ambient="0.35 0.35 0.35" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <default>
    <geom contype="1" conaffinity="2"/>
    {robot.joint_defaults_mjcf()}
  </default>
  <asset>
    <texture name="wall" type="2d" builtin="checker" rgb1="0.62 0.66 0.72" rgb2="0.40 0.45 0.55"
             width="64" height="64"/>
    <material name="floor" rgba="0.55 0.52 0.47 1" specular="0" shininess="0" reflectance="0"/>
    <material name="wall" texture="wall" texrepeat="4 2" texuniform="true" specular="0" reflectance="0"
              emission="0.6"/>
    <material name="goal" rgba="0.85 0.1 0.1 1" specular="0"/>
    <material name="robot" rgba="0.75 0.75 0.72 1" specular="0.2"/>
    <material name="robot_dark" rgba="0.15 0.15 0.17 1" specular="0.2"/>
  </asset>
  <worldbody>
    <!-- Straight down, and tilted only across the hallways: neither shades a ramp differently from the floor. -->
    <light name="sun" directional="true" dir="0 0 -1" diffuse="0.45 0.45 0.45" specular="0 0 0"
           castshadow="false"/>
    <light name="side" directional="true" dir="0.6 0 -0.8" diffuse="0.25 0.25 0.25" specular="0 0 0"
           castshadow="false"/>
    <geom name="floor" type="plane" size="{layout.width + 2} {layout.height + 2} 0.1" pos="{cx} {cy} 0"
          material="floor" friction="{ground_friction} 0.005 0.0001" group="0"/>
    {walls}
    {ramps}
    <geom name="goal" type="cylinder" pos="{gx} {gy} 0.001" size="0.25 0.001" material="goal"
          contype="0" conaffinity="0" group="2"/>
    <camera name="overview" pos="{cx} {cy} 11.5" xyaxes="1 0 0 0 1 0" fovy="45"/>
    {robot.robot_mjcf(pos=(sx, sy, robot.STAND_HEIGHT + robot.FOOT_RADIUS))}
  </worldbody>
  {robot.actuators_mjcf()}
  {robot.sensors_mjcf()}
</mujoco>
"""


def point_on_route(layout: MazeLayout, hallway: str, ahead: float) -> tuple[float, float, float]:
    """(x, y, yaw) on the route from the start through ``hallway`` to the goal, with the fraction ``ahead`` of
    the route's length still to go (1: the start, 0: the goal), facing along the route."""
    points = [layout.start[:2], *layout.route(hallway)]
    segments = list(zip(points, points[1:], strict=False))
    lengths = [math.dist(a, b) for a, b in segments]
    travelled = (1.0 - ahead) * sum(lengths)
    for (a, b), length in zip(segments, lengths, strict=True):
        if travelled <= length or (a, b) == segments[-1]:
            t = min(travelled / length, 1.0) if length > 0 else 0.0
            return a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), math.atan2(b[1] - a[1], b[0] - a[0])
        travelled -= length
    raise AssertionError("unreachable: the loop returns on the last segment")
