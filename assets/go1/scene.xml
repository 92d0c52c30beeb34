<!-- Go1 on a flat floor, as simulated by mjx_jump (MJX, 500 Hz).

     Solver settings, chosen for MJX speed (see ../shared/design_notes.md; mjx_jump.config.SimConfig can override):
     - timestep 0.002: the paper's 500 Hz control rate, one physics step per control step.
     - Euler integrator with eulerdamp disabled: the cheapest integrator; implicit joint damping is not needed for
       stability at dt 0.002 (dt * damping / armature+link inertia < 1 for every joint).
     - Newton solver, iterations 1, ls_iterations 5 (MuJoCo Playground's Go1 setting): under vmap the solver loop
       runs until the slowest env converges, so a fixed small count bounds the cost; Newton warm-started from the
       previous step's qacc is accurate at dt 0.002. Measured raw throughput for these settings is in BENCHMARKS.md.
     - pyramidal friction cone (cheaper than elliptic in MJX), condim 3 at the feet.
     - jacobian dense: faster on GPU for nv=18.
     - Only four contact pairs (feet vs floor): MJX collision cost scales with the number of pairs. -->
<mujoco model="go1 scene">
  <include file="go1.xml"/>

  <option timestep="0.002" integrator="Euler" solver="Newton" iterations="1" ls_iterations="5" cone="pyramidal"
          jacobian="dense">
    <flag eulerdamp="disable"/>
  </option>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" friction="0.6 0.02 0.01"
          contype="0" conaffinity="0"/>
  </worldbody>

  <contact>
    <!-- friction: the foot's 0.8 (MuJoCo's default rule would take the max of foot 0.8 and floor 0.6). -->
    <pair name="FR_foot_floor" geom1="FR_foot" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="FL_foot_floor" geom1="FL_foot" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="RR_foot_floor" geom1="RR_foot" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="RL_foot_floor" geom1="RL_foot" geom2="floor" condim="3" friction="0.8 0.8"/>
  </contact>

  <keyframe>
    <key name="home" qpos="0 0 0.27 1 0 0 0  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"/>
  </keyframe>
</mujoco>
