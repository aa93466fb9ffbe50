<!-- Spacecraft of shared/CASES.md: a free rigid body with principal inertia diag(200, 200, 100)
     kg m^2, no gravity, three torque motors about the body axes. The motors act on the free joint's
     rotational dofs, which MuJoCo expresses in the body frame, so the torques are body-frame and
     qvel[3:6] is the body angular velocity (w1, w2, w3). Each motor is limited to [-700, 700];
     the ball ||u|| <= 700 is enforced by the env's action map. -->
<mujoco model="spacecraft">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.025" gravity="0 0 0" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light pos="0 -6 6" dir="0 1 -1" diffuse="0.9 0.9 0.9"/>
    <body name="spacecraft">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="500" diaginertia="200 200 100"/>
      <geom name="bus" type="box" size="0.5 0.5 0.8" rgba="0.8 0.7 0.3 1" contype="0" conaffinity="0"/>
      <geom name="panel_pos" type="box" pos="0 1.6 0" size="0.4 1.0 0.02" rgba="0.1 0.2 0.6 1" contype="0" conaffinity="0"/>
      <geom name="panel_neg" type="box" pos="0 -1.6 0" size="0.4 1.0 0.02" rgba="0.1 0.2 0.6 1" contype="0" conaffinity="0"/>
      <geom name="antenna" type="cylinder" pos="0 0 1.0" size="0.3 0.2" rgba="0.8 0.8 0.8 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="root" gear="0 0 0 1 0 0" ctrllimited="true" ctrlrange="-700 700"/>
    <motor name="tau2" joint="root" gear="0 0 0 0 1 0" ctrllimited="true" ctrlrange="-700 700"/>
    <motor name="tau3" joint="root" gear="0 0 0 0 0 1" ctrllimited="true" ctrlrange="-700 700"/>
  </actuator>
</mujoco>
