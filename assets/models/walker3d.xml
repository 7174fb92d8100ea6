<!--
  Song & Geyer (2013) 3D muscle-reflex walker: 7 segments, 8 internal DOF.
  Segment geometry, masses and principal inertias from the paper's Table I
  (80 kg, 1.80 m). Axes: x forward (AP), y left (ML), z up.
  The trunk is the floating base; its frame origin is the midpoint between the
  hip joints (hips at +-0.10 m, trunk COM 0.35 m above them, trunk 0.80 m long).
  Per leg: hip ab/adduction (AP axis) -> hip flexion (ML axis) -> knee -> ankle.
  Joint signs: + = hip abduction, hip flexion, knee flexion, ankle dorsiflexion.
  All geoms have contype = conaffinity = 0 and no joint is limited: MJX sees no
  contacts and no constraint rows. Ground contact, joint limits and muscles are
  computed in JAX (reflex_mjx.contact / joints / muscle).
  Trunk inertia: Table I gives (4.0, 2.5, 1.0) kg m^2, which violates the
  triangle inequality (4.0 > 2.5 + 1.0) and is rejected by MuJoCo. The yaw
  inertia is raised to 1.5 kg m^2 (the smallest change that makes the tensor
  physical, leaving the roll and pitch inertias of the paper untouched).
  Euler's own implicit damping is disabled: reflex_mjx.sim solves
  (M + dt D) qacc = f itself, with D holding the contact and joint-stop
  damping of the current step.
  Contact sites: heel and ball lumped contacts at the sole (0.08 m below the
  ankle, 0.04 m behind / 0.16 m in front of it), each with two virtual points
  0.05 m (heel) and 0.10 m (ball) apart laterally.
-->
<mujoco model="song_geyer_2013_3d">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0005" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable" eulerdamp="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint limited="false" damping="0" armature="0"/>
    <site group="3"/>
  </default>
  <visual>
    <headlight ambient="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" rgb2="0.7 0.7 0.7" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="200 200 0.1" material="grid"/>
    <body name="trunk" pos="0 0 1.0">
      <freejoint name="root"/>
      <inertial pos="0 0 0.35" mass="53.5" diaginertia="4.0 2.5 1.5"/>
      <geom name="trunk" type="capsule" fromto="0 0 0.05 0 0 0.72" size="0.09" rgba="0.55 0.6 0.8 1"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.05" rgba="0.55 0.6 0.8 1"/>
      <site name="trunk_top" pos="0 0 0.80" size="0.01"/>
      <site name="trunk_com" pos="0 0 0.35" size="0.01"/>
      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_abd_l" type="hinge" axis="1 0 0"/>
        <joint name="hip_flex_l" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 -0.18" mass="8.5" diaginertia="0.15 0.15 0.03"/>
        <geom name="thigh_l" type="capsule" fromto="0 0 0 0 0 -0.46" size="0.06" rgba="0.75 0.55 0.45 1"/>
        <site name="hip_l" pos="0 0 0" size="0.01"/>
        <body name="shank_l" pos="0 0 -0.46">
          <joint name="knee_l" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 -0.18" mass="3.5" diaginertia="0.05 0.05 0.003"/>
          <geom name="shank_l" type="capsule" fromto="0 0 0 0 0 -0.46" size="0.045" rgba="0.75 0.55 0.45 1"/>
          <site name="knee_l" pos="0 0 0" size="0.01"/>
          <body name="foot_l" pos="0 0 -0.46">
            <joint name="ankle_l" type="hinge" axis="0 -1 0"/>
            <inertial pos="0.03 0 -0.02" mass="1.25" diaginertia="0.0007 0.005 0.005"/>
            <geom name="foot_l" type="box" pos="0.06 0 -0.05" size="0.1 0.04 0.03" rgba="0.3 0.3 0.35 1"/>
            <site name="ankle_l" pos="0 0 0" size="0.01"/>
            <site name="heel_l" pos="-0.04 0 -0.08" size="0.012" rgba="0 0.4 1 1"/>
            <site name="heel_in_l" pos="-0.04 -0.0250 -0.08" size="0.006"/>
            <site name="heel_out_l" pos="-0.04 0.0250 -0.08" size="0.006"/>
            <site name="ball_l" pos="0.16 0 -0.08" size="0.012" rgba="0 0.4 1 1"/>
            <site name="ball_in_l" pos="0.16 -0.0500 -0.08" size="0.006"/>
            <site name="ball_out_l" pos="0.16 0.0500 -0.08" size="0.006"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_abd_r" type="hinge" axis="-1 0 0"/>
        <joint name="hip_flex_r" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 -0.18" mass="8.5" diaginertia="0.15 0.15 0.03"/>
        <geom name="thigh_r" type="capsule" fromto="0 0 0 0 0 -0.46" size="0.06" rgba="0.75 0.55 0.45 1"/>
        <site name="hip_r" pos="0 0 0" size="0.01"/>
        <body name="shank_r" pos="0 0 -0.46">
          <joint name="knee_r" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 -0.18" mass="3.5" diaginertia="0.05 0.05 0.003"/>
          <geom name="shank_r" type="capsule" fromto="0 0 0 0 0 -0.46" size="0.045" rgba="0.75 0.55 0.45 1"/>
          <site name="knee_r" pos="0 0 0" size="0.01"/>
          <body name="foot_r" pos="0 0 -0.46">
            <joint name="ankle_r" type="hinge" axis="0 -1 0"/>
            <inertial pos="0.03 0 -0.02" mass="1.25" diaginertia="0.0007 0.005 0.005"/>
            <geom name="foot_r" type="box" pos="0.06 0 -0.05" size="0.1 0.04 0.03" rgba="0.3 0.3 0.35 1"/>
            <site name="ankle_r" pos="0 0 0" size="0.01"/>
            <site name="heel_r" pos="-0.04 0 -0.08" size="0.012" rgba="0 0.4 1 1"/>
            <site name="heel_in_r" pos="-0.04 0.0250 -0.08" size="0.006"/>
            <site name="heel_out_r" pos="-0.04 -0.0250 -0.08" size="0.006"/>
            <site name="ball_r" pos="0.16 0 -0.08" size="0.012" rgba="0 0.4 1 1"/>
            <site name="ball_in_r" pos="0.16 0.0500 -0.08" size="0.006"/>
            <site name="ball_out_r" pos="0.16 -0.0500 -0.08" size="0.006"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
