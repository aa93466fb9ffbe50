<!-- Cart-pole of shared/CASES.md: cart 1.0 kg on a slider, pole 0.1 kg of half-length 0.5 m on a
     hinge, theta = 0 upright, force motor on the slider in [-20, 20] N. The pole is a uniform rod:
     inertia m (2l)^2 / 12 about its centre, so (4/3) m l^2 about the pivot, as in Florian (2007).
     No contacts, no damping: the Lagrangian is exactly Florian's. envs.mjx overrides the timestep
     (dt / substeps) and, if asked, the masses, half-length, gravity and force bound. -->
<mujoco model="cartpole">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.005" gravity="0 0 -9.8" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light pos="0 -4 4" dir="0 1 -1" diffuse="0.9 0.9 0.9"/>
    <geom name="floor" type="plane" size="8 2 0.1" pos="0 0 -0.3" rgba="0.9 0.9 0.9 1" contype="0" conaffinity="0"/>
    <geom name="rail" type="box" size="6 0.02 0.02" rgba="0.4 0.4 0.4 1" contype="0" conaffinity="0"/>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.2 0.1 0.08" rgba="0.2 0.4 0.8 1" contype="0" conaffinity="0"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.00833333 0.00833333 1e-6"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1" size="0.02" rgba="0.85 0.3 0.2 1" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slider" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
