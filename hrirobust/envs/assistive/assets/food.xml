<!-- Eight food particles (spheres of radius 0.005 m) that start in the spoon's bowl.
     Collision bit 4: they collide with each other, the spoon, the person, the chair and the floor. -->
<mujoco model="food">
  <default>
    <default class="food">
      <geom type="sphere" size="0.005" mass="0.002" contype="4" conaffinity="7" condim="3" group="1"
            friction="0.8 0.005 0.0001" rgba="0.85 0.55 0.1 1"/>
    </default>
  </default>
  <worldbody>
    <body name="food0" pos="0.5 0.0 1.0"><freejoint name="food0"/><geom name="food0" class="food"/></body>
    <body name="food1" pos="0.5 0.02 1.0"><freejoint name="food1"/><geom name="food1" class="food"/></body>
    <body name="food2" pos="0.5 0.04 1.0"><freejoint name="food2"/><geom name="food2" class="food"/></body>
    <body name="food3" pos="0.5 0.06 1.0"><freejoint name="food3"/><geom name="food3" class="food"/></body>
    <body name="food4" pos="0.5 0.08 1.0"><freejoint name="food4"/><geom name="food4" class="food"/></body>
    <body name="food5" pos="0.5 0.10 1.0"><freejoint name="food5"/><geom name="food5" class="food"/></body>
    <body name="food6" pos="0.5 0.12 1.0"><freejoint name="food6"/><geom name="food6" class="food"/></body>
    <body name="food7" pos="0.5 0.14 1.0"><freejoint name="food7"/><geom name="food7" class="food"/></body>
  </worldbody>
</mujoco>
