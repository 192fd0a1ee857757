<!--
  Hopper: a one-legged planar robot (torso, thigh, leg, foot; 3 actuated hinges).

  Source: gymnasium 1.0.0 `envs/mujoco/assets/hopper.xml` (MIT, (c) OpenAI), the file
  gymnasium's Hopper-v4 loads (its local-coordinate rewrite of gym's model). Rewritten
  here with uniform layout; every physical parameter is the original's value as a double.
  Lengths such as 0.19999999999999996 stay: they are not the double nearest 0.2, and
  rounding them would change the trajectories.
  Checked (tests/models.rs): model sizes, body masses and inertias, joint ranges, actuator
  gears and control ranges, timestep and integrator, and a 300-step trajectory under the
  same controls, bit for bit against the original.
-->
<mujoco model="hopper">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.002"/>

  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="1" condim="1" contype="1" margin="0.001" material="geom" rgba="0.8 0.6 0.4 1"
          solimp="0.8 0.8 0.01" solref="0.02 1"/>
    <motor ctrllimited="true" ctrlrange="-0.4 0.4"/>
  </default>

  <visual>
    <map znear="0.02"/>
  </visual>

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
    <geom name="floor" type="plane" pos="0 0 0" size="20 20 0.125" conaffinity="1" condim="3"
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

      <body name="thigh" pos="0 0 -0.19999999999999996">
        <joint name="thigh_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" pos="0 0 -0.2250000000000001" size="0.05 0.22500000000000003"
              friction="0.9"/>

        <body name="leg" pos="0 0 -0.7000000000000001">
          <joint name="leg_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_geom" type="capsule" size="0.04 0.25" friction="0.9"/>

          <body name="foot" pos="0.13 0 -0.35">
            <joint name="foot_joint" type="hinge" axis="0 -1 0" pos="-0.13 0 0.1" range="-45 45"/>
            <geom name="foot_geom" type="capsule" pos="-0.065 0 0.1" quat="0.7071067811865476 0 -0.7071067811865475 0"
                  size="0.06 0.195" friction="2.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor joint="thigh_joint" gear="200" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="leg_joint" gear="200" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="foot_joint" gear="200" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
