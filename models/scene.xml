<mujoco model="donut scene">
  <!-- One DONUT on a table. Only includes the module and adds the world around it. -->
  <include file="donut.xml"/>

  <statistic center="0 0 0.01" extent="0.08"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-35" offwidth="1280" offheight="960"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.82 0.82 0.78"
             rgb2="0.72 0.72 0.68" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="20 20" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 0.5" dir="0 0 -1" directional="true"/>
    <!-- Floor: touches only the feet (conaffinity bit 2); friction 0.003 = profile friction.table (0.3)
         / numerics.foot_load_factor (100): each foot presses with 100 x its share of the weight, so
         mu x load is the physical Coulomb limit (models/README.md, table contact);
         solref = profile numerics.contact_timeconst_s (2.5 ms). -->
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" contype="0" conaffinity="2"
          condim="3" friction="0.003 0.005 0.0001" solref="0.0025 1" solimp="0.99 0.999 0.0005"/>
    <camera name="top" pos="0 -0.09 0.11" xyaxes="1 0 0 0 0.77 0.64"/>
  </worldbody>
</mujoco>
