<!--
  A Leatherback-like 1/10-scale car: a chassis on a free joint, four wheels, the two front
  wheels steered. Loadable on its own (it brings a ground plane) for inspection with
  `python -m mujoco.viewer`; worlds attach the body "car" once per robot (mrdiff/sim/worlds.py).

  Geometry (metres): wheelbase 0.30, track 0.23, wheel radius 0.055. The whole car fits in
  the paper's bounding radius 0.254 m, and two geoms are exactly that circle: the "bumper"
  cylinder is the only part that touches walls, the massless "car_bumper" capsule the only
  part that touches other cars, so a contact in physics means the centres came within the
  same distance the metrics use. Cars meet capsule to capsule, centred on the chassis: two
  bumper cylinders touch at a single point anywhere on their rims, which tipped head-on cars
  up until they rode over or through each other.

  Collision bits: ground and wheels use bit 1; walls (contype 2) touch bumpers (conaffinity
  2, contype 0, so bumpers never touch each other); car_bumpers use bit 3 (4); chassis none.

  Drive: one velocity servo per wheel (4WD, as the Leatherback), ctrlrange +-54.5 rad/s =
  3.0 m/s at the rim, torque capped at 0.3 N m a wheel (22 N in all; measured 2.1 m/s^2 from rest, as the wheel armature adds inertia,
  so a car pushing a wall does not crush into it). Steering: one position servo per front wheel, +-0.6 rad; the two
  targets follow Ackermann geometry from one steering command, whose full deflection is the
  custom numeric max_steer = 0.45 rad (inner wheel 0.54 rad, turning radius 0.62 m); see
  mrdiff/sim/car.py.
  Positive steering turns the car counter-clockwise (its yaw grows).
-->
<mujoco model="car">
  <compiler angle="radian"/>
  <custom>
    <numeric name="max_steer" data="0.45"/>
  </custom>
  <default>
    <default class="car">
      <joint armature="0.005"/>
      <default class="wheel">
        <geom type="cylinder" size="0.055 0.02" euler="1.5707963 0 0" contype="1"
              conaffinity="1" friction="1.0 0.01 0.001" mass="0.2" rgba="0.1 0.1 0.1 1"/>
        <joint axis="0 1 0"/>
      </default>
      <default class="steer">
        <joint axis="0 0 1" range="-0.6 0.6" damping="0.5"/>
      </default>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="5 5 0.1" contype="1" conaffinity="1"/>
    <body name="car" pos="0 0 0.08" childclass="car">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.2 0.09 0.04" mass="2.5" contype="0"
            conaffinity="0" rgba="0.85 0.3 0.1 1"/>
      <geom name="bumper" type="cylinder" size="0.254 0.04" pos="0 0 0.04" mass="0.01"
            contype="0" conaffinity="2" rgba="0.85 0.3 0.1 0.15"/>
      <geom name="car_bumper" type="capsule" size="0.254 0.04" pos="0 0 0" mass="0"
            contype="4" conaffinity="4" rgba="0 0 0 0"/>
      <body name="steer_fl" pos="0.15 0.115 -0.02">
        <joint name="steer_fl" class="steer"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-4 1e-4 1e-4"/>
        <body name="wheel_fl"><joint name="wheel_fl" class="wheel"/><geom class="wheel"/></body>
      </body>
      <body name="steer_fr" pos="0.15 -0.115 -0.02">
        <joint name="steer_fr" class="steer"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-4 1e-4 1e-4"/>
        <body name="wheel_fr"><joint name="wheel_fr" class="wheel"/><geom class="wheel"/></body>
      </body>
      <body name="wheel_rl" pos="-0.15 0.115 -0.02">
        <joint name="wheel_rl" class="wheel"/><geom class="wheel"/>
      </body>
      <body name="wheel_rr" pos="-0.15 -0.115 -0.02">
        <joint name="wheel_rr" class="wheel"/><geom class="wheel"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="steer_fl" joint="steer_fl" kp="20" ctrlrange="-0.6 0.6"/>
    <position name="steer_fr" joint="steer_fr" kp="20" ctrlrange="-0.6 0.6"/>
    <velocity name="drive_fl" joint="wheel_fl" kv="0.3" ctrlrange="-54.5 54.5" forcerange="-0.3 0.3"/>
    <velocity name="drive_fr" joint="wheel_fr" kv="0.3" ctrlrange="-54.5 54.5" forcerange="-0.3 0.3"/>
    <velocity name="drive_rl" joint="wheel_rl" kv="0.3" ctrlrange="-54.5 54.5" forcerange="-0.3 0.3"/>
    <velocity name="drive_rr" joint="wheel_rr" kv="0.3" ctrlrange="-54.5 54.5" forcerange="-0.3 0.3"/>
  </actuator>
</mujoco>
