<!-- A seated adult (male proportions of Assistive Gym) in a wheelchair.

     The torso, legs and left arm are static. The right arm has 10 position-controlled joints
     (pecs x/y/z, shoulder x/y/z, elbow, forearm, wrist x/y) and the head 3 (head x/y/z), all with
     human-like limits. The person faces +x; their right side is -y. Arm and head bodies are
     gravity-compensated (a person holds their own arm), so the position servos only carry the
     motion and the contact loads.

     Collision bits: human 1 (collides with robot 2, chair/floor 2 and food 4); no self-collision.
     Visual geoms are group 2, collision geoms group 3 (Menagerie's habit). -->
<mujoco model="seated_human">
  <default>
    <default class="human">
      <joint damping="2" armature="0.05" limited="true"/>
      <!-- a full action moves a joint ~0.05 rad per 0.1 s step (targets q + 0.05 a) -->
      <position kp="150" kv="8" forcerange="-30 30"/>
      <default class="human_visual">
        <geom contype="0" conaffinity="0" group="2" rgba="0.87 0.72 0.6 1"/>
      </default>
      <default class="human_collision">
        <geom contype="1" conaffinity="6" group="3" condim="3" friction="0.8 0.005 0.0001"
              rgba="0.87 0.72 0.6 1"/>
      </default>
      <default class="head_joint">
        <joint damping="1" armature="0.02"/>
        <position kp="80" kv="4" forcerange="-20 20"/>
      </default>
    </default>
    <default class="chair">
      <default class="chair_visual">
        <geom contype="0" conaffinity="0" group="2" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="chair_collision">
        <geom contype="2" conaffinity="5" group="3" rgba="0.2 0.2 0.22 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- wheelchair -->
    <body name="wheelchair" childclass="chair">
      <geom name="seat" class="chair_collision" type="box" pos="0.02 0 0.42" size="0.24 0.23 0.03"/>
      <geom name="backrest" class="chair_collision" type="box" pos="-0.25 0 0.78" size="0.02 0.23 0.33"/>
      <geom name="armrest_right" class="chair_collision" type="box" pos="0.02 -0.275 0.59" size="0.2 0.04 0.02"/>
      <geom name="armrest_left" class="chair_collision" type="box" pos="0.02 0.275 0.59" size="0.2 0.04 0.02"/>
      <geom class="chair_visual" type="cylinder" pos="-0.08 -0.3 0.3" size="0.3 0.015" euler="1.5708 0 0"/>
      <geom class="chair_visual" type="cylinder" pos="-0.08 0.3 0.3" size="0.3 0.015" euler="1.5708 0 0"/>
      <geom class="chair_visual" type="box" pos="0.4 0 0.06" size="0.06 0.2 0.01"/>
    </body>

    <!-- the person; the torso body is static (welded to the world) -->
    <body name="torso" pos="-0.06 0 0.45" childclass="human">
      <geom name="pelvis" class="human_collision" type="capsule" fromto="0 -0.08 0.1 0 0.08 0.1" size="0.1"/>
      <geom name="abdomen" class="human_collision" type="capsule" fromto="0 0 0.15 0 0 0.3" size="0.11"/>
      <geom name="chest" class="human_collision" type="capsule" fromto="0 -0.07 0.41 0 0.07 0.41" size="0.12"/>
      <geom name="thigh_right" class="human_collision" type="capsule" fromto="0.02 -0.1 0.08 0.44 -0.1 0.08" size="0.07"/>
      <geom name="thigh_left" class="human_collision" type="capsule" fromto="0.02 0.1 0.08 0.44 0.1 0.08" size="0.07"/>
      <geom name="shin_right" class="human_collision" type="capsule" fromto="0.46 -0.1 0.05 0.46 -0.1 -0.3" size="0.05"/>
      <geom name="shin_left" class="human_collision" type="capsule" fromto="0.46 0.1 0.05 0.46 0.1 -0.3" size="0.05"/>
      <geom class="human_visual" type="box" pos="0.52 -0.1 -0.36" size="0.1 0.045 0.025"/>
      <geom class="human_visual" type="box" pos="0.52 0.1 -0.36" size="0.1 0.045 0.025"/>
      <geom name="upper_arm_left" class="human_collision" type="capsule" fromto="0 0.21 0.49 0 0.25 0.22" size="0.043"/>
      <geom name="forearm_left" class="human_collision" type="capsule" fromto="0 0.25 0.21 0.25 0.26 0.21" size="0.033"/>

      <body name="head" pos="0 0 0.55" gravcomp="1">
        <inertial pos="0 0 0.15" mass="4.5" diaginertia="0.025 0.025 0.018"/>
        <joint name="head_x" class="head_joint" axis="1 0 0" range="-0.5 0.5"/>
        <joint name="head_y" class="head_joint" axis="0 1 0" range="-0.5 0.7"/>
        <joint name="head_z" class="head_joint" axis="0 0 1" range="-1.0 1.0"/>
        <geom name="neck" class="human_collision" type="capsule" fromto="0 0 0 0 0 0.08" size="0.05"/>
        <geom name="head" class="human_collision" type="ellipsoid" pos="0.01 0 0.19" size="0.095 0.08 0.11"/>
        <geom class="human_visual" type="sphere" pos="0.09 -0.035 0.21" size="0.012" rgba="0.1 0.1 0.1 1"/>
        <geom class="human_visual" type="sphere" pos="0.09 0.035 0.21" size="0.012" rgba="0.1 0.1 0.1 1"/>
        <site name="mouth" pos="0.105 0 0.15" size="0.01" rgba="0.8 0.2 0.2 1" group="4"/>
        <site name="head_center" pos="0.01 0 0.19" size="0.01" group="4"/>
      </body>

      <body name="right_pecs" pos="0 -0.04 0.49" gravcomp="1">
        <inertial pos="0 -0.08 0" mass="0.5" diaginertia="0.002 0.0005 0.002"/>
        <joint name="right_pecs_x" axis="1 0 0" range="-0.25 0.25"/>
        <joint name="right_pecs_y" axis="0 1 0" range="-0.2 0.2"/>
        <joint name="right_pecs_z" axis="0 0 1" range="-0.3 0.3"/>
        <geom class="human_visual" type="capsule" fromto="0 0 0 0 -0.16 0" size="0.035"/>
        <body name="right_upper_arm" pos="0 -0.17 0" gravcomp="1">
          <inertial pos="0 0 -0.14" mass="2.0" diaginertia="0.014 0.014 0.002"/>
          <joint name="right_shoulder_x" axis="1 0 0" range="-1.6 0.4"/>
          <joint name="right_shoulder_y" axis="0 -1 0" range="-0.8 2.6"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-1.2 1.2"/>
          <geom name="upper_arm_right" class="human_collision" type="capsule" fromto="0 0 0 0 0 -0.279" size="0.043"/>
          <site name="right_shoulder" pos="0 0 0" size="0.01" group="4"/>
          <body name="right_forearm" pos="0 0 -0.279" gravcomp="1">
            <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.007 0.007 0.0008"/>
            <joint name="right_elbow" axis="0 -1 0" range="0 2.5"/>
            <joint name="right_forearm_roll" axis="0 0 1" range="-1.4 1.4"/>
            <geom name="forearm_right" class="human_collision" type="capsule" fromto="0 0 0 0 0 -0.257" size="0.033"/>
            <site name="right_elbow" pos="0 0 0" size="0.01" group="4"/>
            <body name="right_hand" pos="0 0 -0.257" gravcomp="1">
              <inertial pos="0 0 -0.07" mass="0.45" diaginertia="0.001 0.001 0.0004"/>
              <joint name="right_wrist_x" axis="1 0 0" range="-0.6 0.6"/>
              <joint name="right_wrist_y" axis="0 -1 0" range="-1.2 1.2"/>
              <geom name="hand_right" class="human_collision" type="box" pos="0 0 -0.07" size="0.015 0.04 0.05"/>
              <site name="right_wrist" pos="0 0 0" size="0.01" group="4"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="right_pecs_x" class="human" joint="right_pecs_x" ctrlrange="-0.25 0.25"/>
    <position name="right_pecs_y" class="human" joint="right_pecs_y" ctrlrange="-0.2 0.2"/>
    <position name="right_pecs_z" class="human" joint="right_pecs_z" ctrlrange="-0.3 0.3"/>
    <position name="right_shoulder_x" class="human" joint="right_shoulder_x" ctrlrange="-1.6 0.4"/>
    <position name="right_shoulder_y" class="human" joint="right_shoulder_y" ctrlrange="-0.8 2.6"/>
    <position name="right_shoulder_z" class="human" joint="right_shoulder_z" ctrlrange="-1.2 1.2"/>
    <position name="right_elbow" class="human" joint="right_elbow" ctrlrange="0 2.5"/>
    <position name="right_forearm_roll" class="human" joint="right_forearm_roll" ctrlrange="-1.4 1.4"/>
    <position name="right_wrist_x" class="human" joint="right_wrist_x" ctrlrange="-0.6 0.6"/>
    <position name="right_wrist_y" class="human" joint="right_wrist_y" ctrlrange="-1.2 1.2"/>
    <position name="head_x" class="head_joint" joint="head_x" ctrlrange="-0.5 0.5"/>
    <position name="head_y" class="head_joint" joint="head_y" ctrlrange="-0.5 0.7"/>
    <position name="head_z" class="head_joint" joint="head_z" ctrlrange="-1.0 1.0"/>
  </actuator>
</mujoco>
