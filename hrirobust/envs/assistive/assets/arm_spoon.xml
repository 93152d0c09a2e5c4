<!-- A 7-DoF assistive arm (Kinova Jaco-like proportions) mounted on the wheelchair's right side,
     holding a spoon. Joint-position servos; links are gravity-compensated, as the real arm's
     controller is. Collision bits: robot 2 (collides with the human 1 and food 4, not with the
     chair or itself). Visual group 2, collision group 3. -->
<mujoco model="assistive_arm_spoon">
  <default>
    <default class="robot">
      <joint damping="3" armature="0.1" limited="true"/>
      <!-- targets are set from the measured angles each step (q + 0.05 a): kv 10 lets a full
           action move a joint ~0.05 rad per 0.1 s step, and 6 N m bounds what a blocked joint
           pushes with (docs/assistive.md, "Control") -->
      <position kp="300" kv="10" forcerange="-6 6"/>
      <default class="robot_visual">
        <geom contype="0" conaffinity="0" group="2" rgba="0.25 0.25 0.3 1"/>
      </default>
      <default class="robot_collision">
        <geom contype="2" conaffinity="5" group="3" condim="3" rgba="0.25 0.25 0.3 1"/>
      </default>
      <default class="tool">
        <geom contype="2" conaffinity="5" group="3" condim="3" friction="0.6 0.005 0.0001" rgba="0.9 0.9 0.95 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="robot_base" pos="0.45 -0.6 0.55" childclass="robot">
      <geom class="robot_visual" type="cylinder" pos="0 0 -0.27" size="0.05 0.27"/>
      <geom name="robot_base" class="robot_collision" type="cylinder" pos="0 0 0.07" size="0.05 0.07"/>
      <body name="robot_link1" pos="0 0 0.15" gravcomp="1">
        <inertial pos="0 0 0.06" mass="1.0" diaginertia="0.004 0.004 0.002"/>
        <joint name="robot_j1" axis="0 0 1" range="-3.1 3.1"/>
        <geom name="robot_link1" class="robot_collision" type="capsule" fromto="0 0 0 0 0 0.12" size="0.045"/>
        <body name="robot_link2" pos="0 0 0.12" gravcomp="1">
          <inertial pos="0 0 0.15" mass="1.0" diaginertia="0.01 0.01 0.002"/>
          <joint name="robot_j2" axis="0 1 0" range="-2.2 2.2"/>
          <geom name="robot_link2" class="robot_collision" type="capsule" fromto="0 0 0 0 0 0.3" size="0.04"/>
          <body name="robot_link3" pos="0 0 0.3" gravcomp="1">
            <inertial pos="0 0 0.05" mass="0.7" diaginertia="0.002 0.002 0.001"/>
            <joint name="robot_j3" axis="0 0 1" range="-3.1 3.1"/>
            <geom name="robot_link3" class="robot_collision" type="capsule" fromto="0 0 0.02 0 0 0.1" size="0.035"/>
            <body name="robot_link4" pos="0 0 0.1" gravcomp="1">
              <inertial pos="0 0 0.11" mass="0.7" diaginertia="0.004 0.004 0.001"/>
              <joint name="robot_j4" axis="0 1 0" range="-2.5 2.5"/>
              <geom name="robot_link4" class="robot_collision" type="capsule" fromto="0 0 0.02 0 0 0.22" size="0.035"/>
              <body name="robot_link5" pos="0 0 0.22" gravcomp="1">
                <inertial pos="0 0 0.04" mass="0.4" diaginertia="0.001 0.001 0.0005"/>
                <joint name="robot_j5" axis="0 0 1" range="-3.1 3.1"/>
                <geom name="robot_link5" class="robot_collision" type="capsule" fromto="0 0 0.02 0 0 0.08" size="0.03"/>
                <body name="robot_link6" pos="0 0 0.08" gravcomp="1">
                  <inertial pos="0 0 0.04" mass="0.4" diaginertia="0.001 0.001 0.0005"/>
                  <joint name="robot_j6" axis="0 1 0" range="-2.2 2.2"/>
                  <geom name="robot_link6" class="robot_collision" type="capsule" fromto="0 0 0.02 0 0 0.07" size="0.03"/>
                  <body name="robot_link7" pos="0 0 0.08" gravcomp="1">
                    <inertial pos="0 0 0.03" mass="0.3" diaginertia="0.0005 0.0005 0.0003"/>
                    <joint name="robot_j7" axis="0 0 1" range="-3.1 3.1"/>
                    <geom class="robot_visual" type="cylinder" pos="0 0 0.02" size="0.035 0.02"/>
                    <body name="tool" pos="0 0 0.04" gravcomp="1">
                      <inertial pos="0 0 0.08" mass="0.1" diaginertia="0.0002 0.0002 0.00002"/>
                      <geom name="spoon_handle" class="tool" type="capsule" fromto="0 0 0 0 0 0.11" size="0.006"/>
                      <!-- the bowl: a tray in the tool's y-z plane, open towards +x -->
                      <geom name="spoon_bowl" class="tool" type="box" pos="0 0 0.15" size="0.002 0.02 0.03"/>
                      <geom name="spoon_lip_y0" class="tool" type="box" pos="0.006 -0.021 0.15" size="0.006 0.002 0.03"/>
                      <geom name="spoon_lip_y1" class="tool" type="box" pos="0.006 0.021 0.15" size="0.006 0.002 0.03"/>
                      <geom name="spoon_lip_z0" class="tool" type="box" pos="0.006 0 0.119" size="0.006 0.02 0.002"/>
                      <geom name="spoon_lip_z1" class="tool" type="box" pos="0.006 0 0.181" size="0.006 0.02 0.002"/>
                      <site name="tool_tip" pos="0.008 0 0.15" size="0.005" group="4"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="robot_j1" class="robot" joint="robot_j1" ctrlrange="-3.1 3.1"/>
    <position name="robot_j2" class="robot" joint="robot_j2" ctrlrange="-2.2 2.2"/>
    <position name="robot_j3" class="robot" joint="robot_j3" ctrlrange="-3.1 3.1"/>
    <position name="robot_j4" class="robot" joint="robot_j4" ctrlrange="-2.5 2.5"/>
    <position name="robot_j5" class="robot" joint="robot_j5" ctrlrange="-3.1 3.1"/>
    <position name="robot_j6" class="robot" joint="robot_j6" ctrlrange="-2.2 2.2"/>
    <position name="robot_j7" class="robot" joint="robot_j7" ctrlrange="-3.1 3.1"/>
  </actuator>
</mujoco>
