<!--
  20 mm aluminium pin on a coupling (the paper's tool for CSDS and PIDS).
  Origin = the F/T sensor's measurement frame. Coupling: aluminium cylinder 40 mm x 30 mm
  (0.102 kg); pin: 20 mm x 60 mm aluminium (2700 kg/m3 -> 0.051 kg). tool_tip is the centre
  of the pin's end face, 90 mm from the sensor frame.
-->
<mujoco model="pin20">
  <worldbody>
    <body name="tool">
      <geom name="tool_coupling" type="cylinder" size="0.02 0.015" pos="0 0 0.015" mass="0.102"
            rgba="0.75 0.75 0.78 1"/>
      <geom name="tool_pin" type="cylinder" size="0.010 0.03" pos="0 0 0.06" mass="0.0509"
            rgba="0.85 0.85 0.88 1"/>
      <site name="tool_tip" pos="0 0 0.09"/>
    </body>
  </worldbody>
</mujoco>
