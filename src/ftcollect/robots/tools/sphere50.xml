<!--
  50 mm 3D-printed sphere on a short stem (the paper's tool for FSDS and HGDS).
  Origin = the F/T sensor's measurement frame. Masses: PLA printed at ~80 % infill
  (sphere 0.065 kg, stem 0.015 kg, estimates); inertia from the geometry.
  tool_tip is the sphere centre; contacts happen at radius 0.025 around it.
-->
<mujoco model="sphere50">
  <worldbody>
    <body name="tool">
      <geom name="tool_stem" type="cylinder" size="0.012 0.02" pos="0 0 0.02" mass="0.015"
            rgba="0.2 0.4 0.8 1"/>
      <geom name="tool_sphere" type="sphere" size="0.025" pos="0 0 0.065" mass="0.065"
            rgba="0.2 0.4 0.8 1"/>
      <site name="tool_tip" pos="0 0 0.065"/>
    </body>
  </worldbody>
</mujoco>
