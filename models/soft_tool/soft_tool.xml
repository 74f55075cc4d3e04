<!--
  Soft surgical tool: a slider base (the paper's M) carrying a flexible end
  effector of length l, modelled as a chain of hinge segments (pseudo-rigid-body),
  with the tissue mass m at the tip. Physical constants live here: the masses in
  the bodies, the geometry in the custom numerics below. This file holds ONE
  segment, the template; vaisdc_mj/plants/mujoco_model.py replicates it N times
  and derives every hinge's stiffness, damping and armature from the numerics
  (see README.md, "How the chain was derived").
-->
<mujoco model="soft_tool">
  <compiler angle="radian" autolimits="true"/>
  <!-- No gravity: in the paper's model the tissue force f(t) plays gravity's role. -->
  <!-- implicitfast takes the hinges' damping implicitly: the chain's stiff internal modes
       are then overdamped and stable at 2 ms with no armature (README.md, item 4). -->
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 0"/>

  <custom>
    <!-- l: length of the flexible part, base pivot to tip (m). -->
    <numeric name="tool_length" data="0.5"/>
    <!-- EI: bending stiffness (N m^2). Euler load pi^2 EI / (4 l^2) = 2.47 N. -->
    <numeric name="bending_stiffness" data="0.25"/>
    <!-- The tool's first-mode damping ratio (base held): the generator gives every hinge
         stiffness-proportional damping c = beta k with beta = 2 zeta / omega_1. -->
    <numeric name="damping_ratio" data="0.05"/>
    <!-- Base hinge stiffness (N m/rad); negative: the clamped value 2 EI / h. 0: free (the paper). -->
    <numeric name="base_stiffness" data="-1"/>
    <!-- Mass of the flexible part, spread over the pieces in proportion to their length (kg). -->
    <numeric name="tool_mass" data="0.001"/>
    <!-- Optional armature of each hinge, k (armature_time)^2: caps every mode at
         1/armature_time (s). 0: none, every bending mode at the beam's frequency. -->
    <numeric name="armature_time" data="0"/>
    <!-- Curvature stations (fibre Bragg gratings) along the tool, each over its k-th of the
         length: the generator writes one fixed tendon and tendonpos sensor per station
         (README.md). 0: none (the three tendons cost about 6% of an N = 10 step). -->
    <numeric name="curvature_stations" data="3"/>
    <!-- Default number of segments when none is asked for. -->
    <numeric name="segments" data="10"/>
  </custom>

  <!-- Reward visualisation, dm_control's convention (Task.visualize_reward blends each
       material from its _default to its _highlight colour as the reward rises): the
       segments are "self", the tip the "effector". A geom shows its material's colour
       only with the default rgba, hence rgba="0.5 0.5 0.5 1" in their classes. -->
  <asset>
    <material name="self" rgba="0.85 0.65 0.2 1"/>
    <material name="self_default" rgba="0.85 0.65 0.2 1"/>
    <material name="self_highlight" rgba="0.35 0.75 0.3 1"/>
    <material name="effector" rgba="0.8 0.2 0.2 1"/>
    <material name="effector_default" rgba="0.8 0.2 0.2 1"/>
    <material name="effector_highlight" rgba="0.2 0.8 0.3 1"/>
  </asset>

  <default>
    <default class="tool">
      <joint type="hinge" axis="0 1 0" springref="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.75 0.78 0.82 1"/>
      <default class="base">
        <geom type="box" size="0.05 0.03 0.02" rgba="0.25 0.3 0.38 1"/>
      </default>
      <default class="segment">
        <geom type="capsule" size="0.006" material="self" rgba="0.5 0.5 0.5 1"/>
      </default>
      <default class="tip">
        <!-- The tip collides with the tissue (contype 1) and nothing else. -->
        <geom type="sphere" size="0.008" contype="1" conaffinity="0" condim="1" material="effector" rgba="0.5 0.5 0.5 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="false"/>
      <geom name="base_geom" class="base" mass="1.0"/>
      <site name="base_pivot" pos="0 0 0" size="0.004"/>
      <!-- Follows the base, so that a run-away base stays in view. -->
      <camera name="side" mode="track" pos="0 -1.25 0.3" xyaxes="1 0 0 0 0 1" fovy="40"/>
      <!-- Template segment: position, length and joint values are set by the generator. -->
      <body name="segment_1" pos="0 0 0" childclass="tool">
        <joint name="hinge_1"/>
        <!-- At the base hinge: the base-moment sensor (a strain gauge's bending moment). Only
             the first segment keeps it; the generator drops it from the copies. -->
        <site name="base_moment_site" size="0.003"/>
        <geom name="segment_1_geom" class="segment" fromto="0 0 0 0 0 0.5"/>
        <body name="tip" pos="0 0 0.5">
          <geom name="tip_geom" class="tip" mass="0.1"/>
          <site name="tip_site" size="0.004"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Base force: gear 10 with control in [-1, 1], i.e. +-10 N (as dm_control's cartpole). -->
    <motor name="motor" joint="slider" gear="10" ctrlrange="-1 1"/>
  </actuator>

  <sensor>
    <jointpos name="slider_pos" joint="slider"/>
    <jointvel name="slider_vel" joint="slider"/>
    <framepos name="tip_pos" objtype="site" objname="tip_site"/>
    <!-- Moment the base exerts on the tool about the hinge axis (site frame: its y entry). -->
    <torque name="base_moment" site="base_moment_site"/>
  </sensor>
</mujoco>
