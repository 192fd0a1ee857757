<!--
  Walker2d: a two-legged planar walker (torso, two thigh-leg-foot chains; 6 actuated hinges).

  Source: gymnasium 1.0.0 `envs/mujoco/assets/walker2d.xml` (MIT, (c) OpenAI), the file
  gymnasium's Walker2d-v4 loads (its local-coordinate rewrite of gym's model). Rewritten
  here with uniform layout; every physical parameter is the original's value as a double
  (17-digit literals such as 0.050000000000000003 are written in their shortest exact form;
  0.19999999999999996 stays because it is not the double nearest 0.2). The feet keep the
  original's asymmetric friction (right 0.9, left 1.9).
  Checked (tests/models.rs): model sizes, body masses and inertias, joint ranges, actuator
  gears and control ranges, timestep and integrator, and a 300-step trajectory under the
  same controls, bit for bit against the original.
-->
<mujoco model="walker2d">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.002"/>

  <default>
    <joint armature="0.01" damping="0.1" limited="true"/>
    <geom conaffinity="0" condim="3" contype="1" density="1000" friction="0.7 0.1 0.1" rgba="0.8 0.6 0.4 1"/>
  </default>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.4 0.5 0.6" rgb2="0 0 0" width="100" height="100"/>
    <texture name="texgeom" type="cube" builtin="flat" mark="cross" markrgb="1 1 1" random="0.01"
             rgb1="0.8 0.6 0.4" rgb2="0.8 0.6 0.4" width="127" height="1278"/>
    <texture name="texplane" type="2d" builtin="checker" rgb1="0 0 0" rgb2="0.8 0.8 0.8" width="100" height="100"/>
    <material name="MatPlane" texture="texplane" texrepeat="60 60" reflectance="0.5" shininess="1" specular="1"/>
    <material name="geom" texture="texgeom" texuniform="true"/>
  </asset>

  <worldbody>
    <light directional="true" pos="0 0 1.3" dir="0 0 -1.3" cutoff="100" exponent="1" diffuse="1 1 1"
           specular="0.1 0.1 0.1"/>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40" conaffinity="1" condim="3"
          material="MatPlane" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.25">
      <camera name="track" mode="trackcom" pos="0 -3 -0.25" xyaxes="1 0 0 0 0 1"/>
      <!-- Planar root: slide x, slide z (ref 1.25 so that qpos0 is 0 at the start height), hinge about y. -->
      <joint name="rootx" type="slide" axis="1 0 0" pos="0 0 -1.25" armature="0" damping="0" stiffness="0"
             limited="false"/>
      <joint name="rootz" type="slide" axis="0 0 1" pos="0 0 -1.25" ref="1.25" armature="0" damping="0"
             stiffness="0" limited="false"/>
      <joint name="rooty" type="hinge" axis="0 1 0" pos="0 0 0" armature="0" damping="0" stiffness="0"
             limited="false"/>
      <geom name="torso_geom" type="capsule" size="0.05 0.19999999999999996" friction="0.9"/>

      <!-- Right leg. -->
      <body name="thigh" pos="0 0 -0.19999999999999996">
        <joint name="thigh_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" pos="0 0 -0.2250000000000001" size="0.05 0.22500000000000003"
              friction="0.9"/>
        <body name="leg" pos="0 0 -0.7000000000000001">
          <joint name="leg_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_geom" type="capsule" size="0.04 0.25" friction="0.9"/>
          <body name="foot" pos="0.2 0 -0.35">
            <joint name="foot_joint" type="hinge" axis="0 -1 0" pos="-0.2 0 0.1" range="-45 45"/>
            <geom name="foot_geom" type="capsule" pos="-0.1 0 0.1" quat="0.7071067811865476 0 -0.7071067811865475 0"
                  size="0.06 0.1" friction="0.9"/>
          </body>
        </body>
      </body>

      <!-- Left leg: the right leg's geometry, another colour, and 1.9 friction on the foot. -->
      <body name="thigh_left" pos="0 0 -0.19999999999999996">
        <joint name="thigh_left_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_left_geom" type="capsule" pos="0 0 -0.2250000000000001" size="0.05 0.22500000000000003"
              friction="0.9" rgba="0.7 0.3 0.6 1"/>
        <body name="leg_left" pos="0 0 -0.7000000000000001">
          <joint name="leg_left_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_left_geom" type="capsule" size="0.04 0.25" friction="0.9" rgba="0.7 0.3 0.6 1"/>
          <body name="foot_left" pos="0.2 0 -0.35">
            <joint name="foot_left_joint" type="hinge" axis="0 -1 0" pos="-0.2 0 0.1" range="-45 45"/>
            <geom name="foot_left_geom" type="capsule" pos="-0.1 0 0.1"
                  quat="0.7071067811865476 0 -0.7071067811865475 0" size="0.06 0.1" friction="1.9"
                  rgba="0.7 0.3 0.6 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor joint="thigh_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="leg_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="foot_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="thigh_left_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="leg_left_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="foot_left_joint" gear="100" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
