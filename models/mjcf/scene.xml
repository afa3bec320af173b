<!--
  The simulated world: the biped plus the terrain heightfield.

  The hfield below is a flat placeholder: mjx_biped.env writes the terrain tile grid of
  mjx_biped.terrain into it (nrow, ncol, size and elevation data) through mujoco.MjSpec before
  compiling, so this file loads on its own in plain MuJoCo as a robot on flat ground.

  Physics: 1/240 s timestep, 2 substeps per 120 Hz control step (EnvConfig.sim overrides both).
  Newton solver with few iterations and a pyramidal cone: the fast settings for MJX.
  max_contact_points caps the contacts MJX keeps per condim group (the deepest ones, over all
  sole-terrain pairs together, not per pair). A sole sphere on a cell edge or diagonal makes
  2 to 4 contacts, so 8 soles need 32 slots: a lower cap starves some soles, which then sink
  (up to 11 mm with 12). 32 is what MJX would reserve anyway; lower it only for speed studies.
-->
<mujoco model="biped_scene">
  <include file="biped.xml"/>

  <option timestep="0.0041666667" iterations="4" ls_iterations="8" solver="Newton" cone="pyramidal"
          integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <size memory="16M"/>
  <custom>
    <numeric name="max_contact_points" data="32"/>
  </custom>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.45 0.35" rgb2="0.3 0.4 0.3"
             width="256" height="256"/>
    <!-- mjx.ray indexes mat_rgba, so the model needs at least one material -->
    <material name="terrain" texture="grid" texrepeat="8 8" texuniform="true" reflectance="0"/>
    <hfield name="terrain" nrow="2" ncol="2" size="10 10 1 0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="terrain" type="hfield" hfield="terrain" pos="0 0 0" material="terrain"
          contype="0" conaffinity="1" condim="3" friction="1.0 0.01 0.001"/>
  </worldbody>
</mujoco>
