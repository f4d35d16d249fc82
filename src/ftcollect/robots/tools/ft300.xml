<!--
  Robotiq FT 300-like wrist force/torque sensor, mounted on the flange.
  75 mm diameter, 37.5 mm high, 0.300 kg with its centre of mass 17 mm along z (vs060/sources.md).
  The housing is the robot side; the measurement frame ft_frame sits on its tool-side face,
  and whatever is mounted there (the tool body) is what the sensor weighs and measures.
  Inertia: solid cylinder of that mass and size.
-->
<mujoco model="ft300">
  <worldbody>
    <body name="ft_sensor">
      <inertial pos="0 0 0.017" mass="0.300" diaginertia="1.406e-04 1.406e-04 2.109e-04"/>
      <geom name="ft_sensor_visual" type="cylinder" size="0.0375 0.01875" pos="0 0 0.01875"
            contype="0" conaffinity="0" group="2" density="0" rgba="0.15 0.15 0.15 1"/>
      <!-- collision: a sphere around the housing (analytic contacts, slightly conservative) -->
      <geom name="ft_sensor_collision" type="sphere" size="0.0375" pos="0 0 0.019"
            contype="1" conaffinity="3" group="3" density="0" rgba="0.9 0.5 0.2 0.4"/>
      <site name="ft_mount" pos="0 0 0.0375"/>
    </body>
  </worldbody>
</mujoco>
