<!-- CO3620 with the weight in its outer position: effective length l = 0.29 m. -->
<mujoco model="co3620_long_rod">
  <include file="co3620_rig.xml"/>
  <default>
    <!-- A (near) weightless rod of length l, and the weight m_rod = 0.3 kg at its end. -->
    <default class="rod">
      <geom type="capsule" fromto="0 0 0 0 0 0.29" size="0.004" mass="0.001" material="rod" contype="0" conaffinity="0"/>
    </default>
    <default class="bob">
      <geom type="sphere" pos="0 0 0.29" size="0.015" mass="0.3" material="bob" contype="0" conaffinity="0"/>
    </default>
  </default>
</mujoco>
