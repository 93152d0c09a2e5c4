<mujoco model="itch scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast" cone="pyramidal"/>
  <size memory="8M"/>
  <statistic center="0.1 -0.2 0.8" extent="1.2"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-130" elevation="-20" offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <include file="human.xml"/>
  <include file="arm_scratcher.xml"/>


  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="2" conaffinity="5"/>
  </worldbody>
  <keyframe>
    <key name="home" qpos="0 0 0 0 0 0 -0.15 0.15 0 1.45 0 0 0 0.722 -0.99 1.083 1.92 0.867 1.127 1.221"
         ctrl="0 0 0 -0.15 0.15 0 1.45 0 0 0 0 0 0 0.722 -0.99 1.083 1.92 0.867 1.127 1.221"/>
  </keyframe>
</mujoco>
