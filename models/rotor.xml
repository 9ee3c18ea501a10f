<!--
  One rotor of the Quanser AERO stand model (rotor fidelity), for aero-twin: a propeller spinning on a
  hinge, driven by MuJoCo's DC-motor actuator with the drive voltage as control, plus two actuators
  through which the air acts on it. twin/plants/rotor_model.py attaches one copy at each rotor site of
  models/aero.xml through MjSpec (prefix "main_" at pitch_rotor_site, "tail_" at yaw_rotor_site) and
  writes the parameter set's numbers into it; the numbers below are those of the `real-aero` set.

  Frame: the body's z axis is the rotor's thrust axis (the rotor site's z). The hinge `spin` turns
  about z times the set's `spin` sign (+1 main, -1 tail on the real stand: the propellers' handedness).
  Its coordinate's rate is the shaft speed relative to the beam, omega.

  - `motor` (<dcmotor>): torque k_m (V - k_m omega)/R on the hinge, limited to k_m i_max (the
    amplifier's 2 A peak; `saturation`). No inductance: the current is quasi-static (L/R = 0.14 ms
    against the 1 ms step; docs/stand-model.md measures the error). The torque acts between beam and
    rotor, so its reaction on the beam comes out of MuJoCo's dynamics.
  - `thrust`, `drag` (<motor> on site `air`): force along z and torque about z on the rotor body, from
    the air. Their ctrl is the thrust (N) and drag torque (N m), which the plant sets before every
    physics step from the rotor's speed extrapolated to mid-step (kf omega|omega|, -spin kd omega|omega|).
  - Rotor friction: hinge damping (viscous, b) and frictionloss (Coulomb, c), with the friction solver
    settings the analytic stand model copies (twin.core.rotor_equations.STICK_RATE).

  Inertial: the spin inertia J about z, J/2 across (a thin disc); mass 1e-9 kg (the propeller's mass is
  part of the set's body mass m). The beam's inertial is reduced by the rotors' rigid inertias so that
  body plus locked rotors keep the set's Jp and Jy (models/README.md).
  Geoms are visual only (contype = conaffinity = 0, mass 0), the same hub and blades aero.xml draws on
  the beam for the ideal rotors, so a render shows the propeller turn.
-->
<mujoco model="rotor">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <default>
    <default class="rotor">
      <joint type="hinge" axis="0 0 1" armature="0" damping="3.02e-5" frictionloss="0" limited="false"
             solreffriction="0.01 1" solimpfriction="0.99 0.99 0.001 0.5 2"/>
      <site group="3" size="0.006"/>
      <geom contype="0" conaffinity="0" group="2" mass="0"/>
    </default>
  </default>

  <asset>
    <material name="prop" rgba="0.95 0.45 0.08 1"/>
    <material name="marker" rgba="0.95 0.95 0.95 1"/>
  </asset>

  <worldbody>
    <body name="rotor" childclass="rotor">
      <inertial pos="0 0 0" mass="1e-9" diaginertia="1.88e-5 1.88e-5 3.76e-5"/>
      <joint name="spin"/>
      <site name="air"/>
      <geom name="hub" type="cylinder" size="0.01 0.006" pos="0 0 0.004" material="prop"/>
      <geom name="blade_a" type="box" size="0.058 0.009 0.0015" pos="0 0 0.006" euler="0.2 0 0.4" material="prop"/>
      <geom name="blade_b" type="box" size="0.058 0.009 0.0015" pos="0 0 0.006" euler="-0.2 0 1.97" material="prop"/>
      <!-- a white tip on one blade, so that the turning is visible in a still -->
      <geom name="tip" type="box" size="0.008 0.0095 0.002" pos="0.0461 0.0195 0.006" euler="0.2 0 0.4" material="marker"/>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="motor" joint="spin" motorconst="0.042" resistance="8.4" saturation="0 2 0" ctrlrange="-24 24"/>
    <motor name="thrust" site="air" gear="0 0 1 0 0 0"/>
    <motor name="drag" site="air" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
