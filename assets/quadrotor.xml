<!--
  FARS quadrotor: a 5-inch X-configuration racing quad and 8 mocap gates.
  Parameters and their sources: docs/env.md.
  Body frame: x forward, y left, z up. Motors at (+-a, +-a, 0), a = 0.099 m, so the
  propeller tips (radius 0.0635 m) span 0.325 m x 0.325 m.
  Collision filtering (see shared facts): drone geoms contype=1 conaffinity=0; floor and
  gate frames contype=0 conaffinity=1, so only drone-vs-world pairs are generated.
  Gate frames here are for the 0.60 m opening; fars_jax.env.quadrotor rescales them per
  scenario before the model is handed to MJX.
-->
<mujoco model="fars_quadrotor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="Euler" iterations="1" ls_iterations="4"
          gravity="0 0 -9.81" density="0" viscosity="0"/>

  <default>
    <geom condim="1" contype="0" conaffinity="0"/>
    <default class="drone_col">
      <geom type="capsule" size="0.04" contype="1" conaffinity="0" group="3"
            rgba="0.2 0.8 0.2 0.3"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="prop">
      <geom type="cylinder" size="0.0635 0.003" contype="0" conaffinity="0" group="2"
            rgba="0.6 0.6 0.9 0.4"/>
    </default>
    <default class="gate">
      <geom type="capsule" size="0.025" contype="0" conaffinity="1" group="1"
            rgba="1 0.45 0 1"/>
    </default>
    <default class="motor">
      <!-- force = gainprm * act along the site z axis, reaction torque gear[5] * force;
           act follows ctrl with a first-order lag of dynprm[0] seconds -->
      <general dyntype="filterexact" dynprm="0.03" gaintype="fixed" gainprm="8.0"
               biastype="none" ctrlrange="0 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="0" conaffinity="1"
          rgba="0.8 0.8 0.8 1"/>

    <body name="drone" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.8" diaginertia="0.003 0.003 0.005"/>
      <!-- collision: two capsules along the diagonals; x/y extent 2*(0.1225+0.04) = 0.325 m,
           z extent 2*0.04 = 0.08 m -->
      <geom name="col_diag_a" class="drone_col" fromto="0.1225 0.1225 0 -0.1225 -0.1225 0"/>
      <geom name="col_diag_b" class="drone_col" fromto="0.1225 -0.1225 0 -0.1225 0.1225 0"/>
      <!-- visual only -->
      <geom name="vis_body" class="visual" type="box" size="0.07 0.035 0.02"/>
      <geom name="vis_arm_a" class="visual" type="capsule" size="0.008"
            fromto="0.099 0.099 0 -0.099 -0.099 0"/>
      <geom name="vis_arm_b" class="visual" type="capsule" size="0.008"
            fromto="0.099 -0.099 0 -0.099 0.099 0"/>
      <geom name="vis_prop_fl" class="prop" pos="0.099 0.099 0.02"/>
      <geom name="vis_prop_fr" class="prop" pos="0.099 -0.099 0.02"/>
      <geom name="vis_prop_rl" class="prop" pos="-0.099 0.099 0.02"/>
      <geom name="vis_prop_rr" class="prop" pos="-0.099 -0.099 0.02"/>
      <!-- thrust sites at the motors (in the centre-of-mass plane) -->
      <site name="motor_fl" pos="0.099 0.099 0"/>
      <site name="motor_fr" pos="0.099 -0.099 0"/>
      <site name="motor_rl" pos="-0.099 0.099 0"/>
      <site name="motor_rr" pos="-0.099 -0.099 0"/>
    </body>

    <!-- 8 gates: mocap bodies, frame in the body y-z plane, normal = body +x.
         Square opening 0.60 m: bar centre lines at +-(0.30 + 0.025). Parked below the floor. -->
    <body name="gate0" mocap="true" pos="0 0 -10">
      <geom name="gate0_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate0_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate0_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate0_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate1" mocap="true" pos="0 0 -10">
      <geom name="gate1_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate1_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate1_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate1_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate2" mocap="true" pos="0 0 -10">
      <geom name="gate2_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate2_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate2_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate2_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate3" mocap="true" pos="0 0 -10">
      <geom name="gate3_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate3_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate3_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate3_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate4" mocap="true" pos="0 0 -10">
      <geom name="gate4_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate4_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate4_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate4_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate5" mocap="true" pos="0 0 -10">
      <geom name="gate5_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate5_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate5_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate5_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate6" mocap="true" pos="0 0 -10">
      <geom name="gate6_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate6_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate6_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate6_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
    <body name="gate7" mocap="true" pos="0 0 -10">
      <geom name="gate7_top" class="gate" fromto="0 -0.325 0.325 0 0.325 0.325"/>
      <geom name="gate7_bottom" class="gate" fromto="0 -0.325 -0.325 0 0.325 -0.325"/>
      <geom name="gate7_left" class="gate" fromto="0 0.325 -0.325 0 0.325 0.325"/>
      <geom name="gate7_right" class="gate" fromto="0 -0.325 -0.325 0 -0.325 0.325"/>
    </body>
  </worldbody>

  <actuator>
    <!-- gear = (force dir x, y, z, torque x, y, z) in the site frame. The reaction torque
         of a CW-spinning propeller (seen from above) turns the body CCW (+z): FL and RR
         spin CW, FR and RL spin CCW. kappa = 0.016 N m / N. -->
    <general name="thrust_fl" class="motor" site="motor_fl" gear="0 0 1 0 0 0.016"/>
    <general name="thrust_fr" class="motor" site="motor_fr" gear="0 0 1 0 0 -0.016"/>
    <general name="thrust_rl" class="motor" site="motor_rl" gear="0 0 1 0 0 -0.016"/>
    <general name="thrust_rr" class="motor" site="motor_rr" gear="0 0 1 0 0 0.016"/>
  </actuator>
</mujoco>
