<!-- Differential-drive robot for shared/CASES.md's 30 x 20 m workspace and |v|, |omega| <= 15.
     Not turtlebot-scale (the paper's input bounds are not): wheel radius r = 0.25 m, track
     b = 0.5 m (wheel centres at y = +-0.25), so the wheel speeds (v -+ omega b / 2) / r stay
     under 75 rad/s. Two driven sphere wheels with velocity servos (kv = 40 N m s, torque <= 25 N m,
     armature 0.2 so the explicit integrator is stable at 5 ms). The chassis moves in the plane
     (slides x, y, a vertical slide z for the wheels' load, and yaw): with a free joint it pitched
     over and tumbled at the input limits (full speed from rest is a = mu g = 14.7 m/s^2 of load
     transfer), which the unicycle it stands for cannot do. Wheel friction mu = 1.5, so
     |acceleration| <= mu g. The wheel-speed map lives in envs/mjx.py and reads r and b from the
     geoms below. -->
<mujoco model="turtlebot">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.005" gravity="0 0 -9.81" integrator="Euler" iterations="4" ls_iterations="6"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <geom contype="1" conaffinity="1" friction="1.5 0.005 0.0001"/>
  </default>
  <worldbody>
    <light pos="0 -3 5" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <geom name="floor" type="plane" size="40 40 0.1" pos="15 10 0" rgba="0.85 0.85 0.8 1"/>
    <body name="chassis" pos="0 0 0.25">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_y" type="slide" axis="0 1 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 -0.15" mass="6.0" diaginertia="0.12 0.3 0.4"/>
      <geom name="chassis" type="box" size="0.45 0.15 0.04" pos="0 0 -0.13" rgba="0.2 0.2 0.25 1" contype="0" conaffinity="0"/>
      <body name="wheel_left" pos="0 0.25 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" armature="0.2"/>
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.0156 0.01"/>
        <geom name="wheel_left" type="sphere" size="0.25" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_right" pos="0 -0.25 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" armature="0.2"/>
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.0156 0.01"/>
        <geom name="wheel_right" type="sphere" size="0.25" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="chassis" body2="wheel_left"/>
    <exclude body1="chassis" body2="wheel_right"/>
    <exclude body1="wheel_left" body2="wheel_right"/>
  </contact>
  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="40" ctrllimited="true" ctrlrange="-80 80" forcelimited="true" forcerange="-25 25"/>
    <velocity name="wheel_right" joint="wheel_right" kv="40" ctrllimited="true" ctrlrange="-80 80" forcelimited="true" forcerange="-25 25"/>
  </actuator>
</mujoco>
