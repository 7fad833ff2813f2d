<!-- The CO3620 rig without its rod: rail, cart, hinge, speed servo and end stops.
     Included by long_rod.xml and short_rod.xml, which define the default classes
     "rod" and "bob" (the rod's geometry and the pendulum weight m_rod at its end).
     Units are SI. See models/README.md for how every number here was chosen. -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>

  <!-- 1 ms physics step, 20 sub-steps per 50 Hz control step. Contacts are off:
       the only mechanical limit is the joint range of cart_slide (the end stops). -->
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <visual>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <default>
    <default class="rig">
      <geom contype="0" conaffinity="0"/>
    </default>
  </default>

  <asset>
    <material name="rail" rgba="0.6 0.6 0.65 1"/>
    <material name="stop" rgba="0.8 0.2 0.2 1"/>
    <material name="cart" rgba="0.2 0.3 0.7 1"/>
    <material name="rod" rgba="0.85 0.85 0.85 1"/>
    <material name="bob" rgba="0.9 0.6 0.1 1"/>
  </asset>

  <worldbody>
    <light pos="0 -1 1.5" dir="0 1 -1"/>
    <geom name="floor" class="rig" type="plane" pos="0 0 -0.45" size="1 1 0.01" rgba="0.9 0.9 0.9 1"/>
    <geom name="rail" class="rig" type="box" size="0.26 0.01 0.01" pos="0 0 -0.03" material="rail"/>
    <!-- End stops just beyond the hard limit x_max = 0.2 m (drawn only; the joint range acts). -->
    <geom name="stop_left" class="rig" type="box" size="0.005 0.03 0.03" pos="-0.245 0 -0.01" material="stop"/>
    <geom name="stop_right" class="rig" type="box" size="0.005 0.03 0.03" pos="0.245 0 -0.01" material="stop"/>

    <body name="cart">
      <!-- m_cart = 0.865 kg. The cart slides along x; its range is the mechanical end stop. -->
      <joint name="cart_slide" type="slide" axis="1 0 0" range="-0.22 0.22" limited="true"/>
      <geom name="cart" class="rig" type="box" size="0.04 0.03 0.02" mass="0.865" material="cart"/>
      <body name="pole">
        <!-- theta = 0 upright. The axis -y makes theta positive when the weight leans
             toward -x, the sense of eq. (model1): a cart acceleration in +x raises theta''.
             Bearing friction: viscous damping [N m s/rad] and Coulomb frictionloss [N m]. -->
        <joint name="pole_hinge" type="hinge" axis="0 -1 0" damping="0.0003" frictionloss="0.002"/>
        <geom name="rod" class="rod"/>
        <geom name="bob" class="bob"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- The rig's tuned speed controller as a stiff PI loop on the cart speed: the
         activation integrates the speed command v* (ctrl, m/s, clipped at v_max = 0.5 m/s)
         into a position reference, and the force is kp (act - x) - kv xdot, i.e. an
         integral gain kp on the speed error plus speed damping kv. forcerange is the
         drive's force (acceleration) limit; actrange bounds the reference (anti-windup
         at the end stops). -->
    <intvelocity name="cart_servo" joint="cart_slide" kp="8000" kv="180"
                 ctrlrange="-0.5 0.5" forcerange="-25 25" actrange="-0.23 0.23"/>
  </actuator>
</mujoco>
